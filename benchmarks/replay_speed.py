"""Replay speed, measured as a user meets it, beside a baseline commit in the same run.

For this tree and (with --baseline COMMIT) a checkout of that commit, it prints:
- whole process: simulated seconds per wall second of `python -m rig.cli replay` for the
  default scenario at its 6 s and at 30 s (`--set scenario.duration_s=30`), median of
  --repeats runs, the process's start and exit included;
- the fixed start-up and finish cost: the whole process for a 0.01 s replay;
- in-process: `replay()` alone, the interpreter warm (imports, numba cache loaded);
- the log writer process's CPU per cycle (its user + system time over the cycles);
- the controller side's compute per cycle (receive, decode, checks, control, encode, send,
  log hand-off): p50 and p99.

    .venv/bin/python benchmarks/replay_speed.py [--repeats 5] [--baseline COMMIT]

The processes it starts write and use Python's bytecode cache, as a user's do, even where
PYTHONDONTWRITEBYTECODE is set (compiling every module from source each time costs about
0.07 s of start-up); the warm-up run fills it.
"""
import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SCENARIO = "config/closed_centre_ehps/scenarios/sine_25deg.toml"

IN_PROCESS = r"""
import json, resource, sys, time
import numpy as np
sys.path.insert(0, ".")
from rig.config import RigSetup, parse_overrides
try:
    from rig.sim.replay import replay
except ImportError:                 # a baseline from before rig/ had subpackages
    from rig.replay import replay
bench, scenario, out, repeats = sys.argv[1], sys.argv[2], sys.argv[3], int(sys.argv[4])
setup = RigSetup(bench, scenario, parse_overrides([]))
replay(setup, out + ".warm.mcap")
rates, writer, compute = [], [], []
for i in range(repeats):
    c0 = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    r = replay(setup, out + f".{i}.mcap", keep_compute_times=True)
    wall = time.perf_counter() - t0
    c1 = resource.getrusage(resource.RUSAGE_CHILDREN)
    rates.append(r.cycles * setup.period_s / wall)
    writer.append((c1.ru_utime + c1.ru_stime - c0.ru_utime - c0.ru_stime) / r.cycles)
    compute.extend(r.compute_s)
c = np.array(compute) * 1e6
print(json.dumps({"in_process_x": float(np.median(rates)),
                  "writer_cpu_us_per_cycle": float(np.median(writer)) * 1e6,
                  "compute_p50_us": float(np.percentile(c, 50)),
                  "compute_p99_us": float(np.percentile(c, 99))}))
"""


def child_env(tree):
    env = dict(os.environ, PYTHONPATH=str(tree))
    env.pop("PYTHONDONTWRITEBYTECODE", None)
    return env


def whole_process(tree, scenario, out, sets, repeats):
    """Median wall time (s) of the CLI replay of `scenario` in `tree`."""
    argv = [sys.executable, "-m", "rig.cli", "replay", scenario, "--out", str(out),
            "--no-progress"]
    for s in sets:
        argv += ["--set", s]
    env = child_env(tree)
    walls = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        subprocess.run(argv, cwd=tree, env=env, check=True, stdout=subprocess.DEVNULL)
        walls.append(time.perf_counter() - t0)
    return statistics.median(walls)


def measure(tree, tmp, repeats, label):
    tree = Path(tree)
    bench = "config/closed_centre_ehps/bench.toml" if (tree / "config/closed_centre_ehps").is_dir() \
        else "config/bench.toml"
    scen = SCENARIO if (tree / SCENARIO).is_file() else "config/scenarios/sine_25deg.toml"
    print(f"[{label}] warming up (numba cache, imports)", file=sys.stderr)
    whole_process(tree, scen, tmp / f"{label}-warm.mcap", ["scenario.duration_s=1"], 1)
    print(f"[{label}] whole-process replays", file=sys.stderr)
    w6 = whole_process(tree, scen, tmp / f"{label}-6.mcap", [], repeats)
    w30 = whole_process(tree, scen, tmp / f"{label}-30.mcap", ["scenario.duration_s=30"], repeats)
    fixed = whole_process(tree, scen, tmp / f"{label}-tiny.mcap", ["scenario.duration_s=0.01"],
                          repeats)
    print(f"[{label}] in-process replays", file=sys.stderr)
    r = subprocess.run([sys.executable, "-c", IN_PROCESS, bench, scen,
                        str(tmp / f"{label}-in"), str(repeats)], cwd=tree,
                       env=child_env(tree), check=True,
                       capture_output=True, text=True)
    figures = json.loads(r.stdout.strip().splitlines()[-1])
    return {"whole_6s_x": 6.0 / w6, "whole_30s_x": 30.0 / w30, "startup_finish_s": fixed,
            **figures}


ROWS = [("whole process, 6 s replay", "whole_6s_x", "{:.1f}x", "10x"),
        ("whole process, 30 s replay", "whole_30s_x", "{:.1f}x", "20x"),
        ("start-up + finish (0.01 s replay)", "startup_finish_s", "{:.2f} s", "0.5 s"),
        ("in-process (warm)", "in_process_x", "{:.1f}x", ""),
        ("log writer CPU per cycle", "writer_cpu_us_per_cycle", "{:.0f} us", ""),
        ("controller compute p50", "compute_p50_us", "{:.1f} us", "25 us"),
        ("controller compute p99", "compute_p99_us", "{:.1f} us", "100 us")]


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--baseline", help="a commit to measure beside this tree (git worktree)")
    args = ap.parse_args(argv)
    results = {}
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        if args.baseline:
            base = tmp / "baseline"
            subprocess.run(["git", "worktree", "add", "--detach", str(base), args.baseline],
                           cwd=ROOT, check=True, capture_output=True)
            try:
                results["baseline " + args.baseline[:8]] = measure(base, tmp, args.repeats,
                                                                   "baseline")
            finally:
                subprocess.run(["git", "worktree", "remove", "--force", str(base)], cwd=ROOT,
                               capture_output=True)
        results["this tree"] = measure(ROOT, tmp, args.repeats, "this tree")
    names = list(results)
    print(f"{'figure (median of ' + str(args.repeats) + ')':<36}" +
          "".join(f"{n:>20}" for n in names) + f"{'target':>10}")
    for label, key, fmt, target in ROWS:
        print(f"{label:<36}" + "".join(f"{fmt.format(results[n][key]):>20}" for n in names)
              + f"{target:>10}")


if __name__ == "__main__":
    main()
