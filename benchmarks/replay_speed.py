"""Replay speed, measured as a user meets it, beside a baseline commit in the same run.

For this tree and (with --baseline COMMIT) a checkout of that commit, it prints:
- whole process: simulated seconds per wall second of `python -m rig.cli replay` for the
  default scenario at its 6 s and at 30 s (`--set scenario.duration_s=30`), median of
  --repeats runs, the process's start and exit included;
- the fixed start-up and finish cost: the whole process for a 0.01 s replay;
- in-process: `replay()` alone, the interpreter warm (imports, numba cache loaded);
- the log writer process's CPU per cycle (its user + system time over the cycles), and the
  replay's own process's (plant, loop, log hand-off): of the two processes, on two cores,
  the one with the more is the replay's wall;
- the controller side's compute per cycle (receive, decode, checks, control, encode, send,
  log hand-off): p50 and p99;
- the same replays in the sweep mode (`rig replay --sweep-mode`, rig.sim.sweep_mode: the
  frames handed over without the bus, the log payload-identical), for a tree that has it
  ("-" for one without); their last columns give this tree's sweep mode over each
  baseline's lockstep replay, the comparison a sweep's user makes. (The sweep mode's
  compute is its cycle's: the frames handed over, not received and checked.)

    .venv/bin/python benchmarks/replay_speed.py [--repeats 5] [--baseline COMMIT ...]

The trees' runs are taken in turn (each baseline, then this tree, and again), so that a
slow phase of the machine weighs on every tree alike: the whole-process ones, and the
in-process ones a process a round and tree (one warm replay each; their figures the median
over the rounds of each round's p50 and p99); the last columns give this tree's figure over
each baseline's.

The processes it starts write and use Python's bytecode cache, as a user's do, even where
PYTHONDONTWRITEBYTECODE is set (compiling every module from source each time costs about
0.07 s of start-up); the warm-up run fills it.
"""
import argparse
import atexit
import contextlib
import json
import os
import shutil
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
mode = {"sweep_mode": True} if sys.argv[5:] == ["sweep"] else {}
setup = RigSetup(bench, scenario, parse_overrides([]))
replay(setup, out + ".warm.mcap", **mode)
rates, writer, loop, compute = [], [], [], []
for i in range(repeats):
    c0 = resource.getrusage(resource.RUSAGE_CHILDREN)
    s0 = resource.getrusage(resource.RUSAGE_SELF)
    t0 = time.perf_counter()
    r = replay(setup, out + f".{i}.mcap", keep_compute_times=True, **mode)
    wall = time.perf_counter() - t0
    c1 = resource.getrusage(resource.RUSAGE_CHILDREN)
    s1 = resource.getrusage(resource.RUSAGE_SELF)
    rates.append(r.cycles * setup.period_s / wall)
    writer.append((c1.ru_utime + c1.ru_stime - c0.ru_utime - c0.ru_stime) / r.cycles)
    loop.append((s1.ru_utime + s1.ru_stime - s0.ru_utime - s0.ru_stime) / r.cycles)
    compute.extend(r.compute_s)
c = np.array(compute) * 1e6
print(json.dumps({"in_process_x": float(np.median(rates)),
                  "writer_cpu_us_per_cycle": float(np.median(writer)) * 1e6,
                  "loop_cpu_us_per_cycle": float(np.median(loop)) * 1e6,
                  "compute_p50_us": float(np.percentile(c, 50)),
                  "compute_p99_us": float(np.percentile(c, 99))}))
"""


# the package names the repository's folders install under (pyproject.toml's package-dir)
INSTALLED_AS = {"rig_controllers": "controllers", "rig_plant_models": "plant_models",
                "rig_config": "config"}


def package_shim(tree):
    """A folder of links that makes the tree's own article packages importable under their
    installed names, ahead of the editable install of the checkout running this script
    (whose finder would give a baseline this tree's plants and controllers)."""
    shim = Path(tempfile.mkdtemp(prefix="rig-packages-"))
    atexit.register(shutil.rmtree, shim, True)
    for name, folder in INSTALLED_AS.items():
        if (Path(tree) / folder).is_dir():
            (shim / name).symlink_to(Path(tree).resolve() / folder)
    return shim


@contextlib.contextmanager
def worktree(commit, folder):
    """A detached git worktree of `commit` at `folder` (a baseline's tree), removed after."""
    subprocess.run(["git", "worktree", "add", "--detach", str(folder), commit], cwd=ROOT,
                   check=True, capture_output=True)
    try:
        yield Path(folder)
    finally:
        subprocess.run(["git", "worktree", "remove", "--force", str(folder)], cwd=ROOT,
                       capture_output=True)


def baseline_and_this(stack, commit, folder):
    """{"baseline COMMIT": its worktree (entered on the ExitStack), "this tree": ROOT}; this
    tree alone without a commit."""
    trees = {}
    if commit:
        trees["baseline " + commit[:8]] = stack.enter_context(worktree(commit, folder))
    trees["this tree"] = ROOT
    return trees


_SHIMS: dict = {}


def child_env(tree):
    tree = Path(tree)
    if tree not in _SHIMS:
        _SHIMS[tree] = package_shim(tree)
    shim = _SHIMS[tree]
    env = dict(os.environ, PYTHONPATH=f"{tree}{os.pathsep}{shim}")
    env.pop("PYTHONDONTWRITEBYTECODE", None)
    return env


def whole_process_once(tree, scenario, out, sets, options=()):
    """Wall time (s) of one CLI replay of `scenario` in `tree`."""
    argv = [sys.executable, "-m", "rig.cli", "replay", scenario, "--out", str(out),
            "--no-progress", *options]
    for s in sets:
        argv += ["--set", s]
    env = child_env(tree)
    t0 = time.perf_counter()
    subprocess.run(argv, cwd=tree, env=env, check=True, stdout=subprocess.DEVNULL)
    return time.perf_counter() - t0


def tree_files(tree):
    tree = Path(tree)
    bench = "config/closed_centre_ehps/bench.toml" if (tree / "config/closed_centre_ehps").is_dir() \
        else "config/bench.toml"
    scen = SCENARIO if (tree / SCENARIO).is_file() else "config/scenarios/sine_25deg.toml"
    return bench, scen


WHOLE = (("whole_6s_x", [], 6.0), ("whole_30s_x", ["scenario.duration_s=30"], 30.0),
         ("startup_finish_s", ["scenario.duration_s=0.01"], None))
SWEEP = "--sweep-mode"
# (key, its lockstep key): the sweep mode's figures, and what they are compared with
SWEEP_KEYS = {"sweep_6s_x": "whole_6s_x", "sweep_30s_x": "whole_30s_x",
              "sweep_in_process_x": "in_process_x",
              "sweep_loop_cpu_us_per_cycle": "loop_cpu_us_per_cycle",
              "sweep_compute_p50_us": "compute_p50_us"}


def has_sweep_mode(tree):
    cli = Path(tree) / "rig" / "cli" / "sim.py"
    return cli.is_file() and SWEEP in cli.read_text(encoding="utf-8")


def measure(trees, tmp, repeats):
    """{label: figures} of every tree, their runs taken in turn (tree A, tree B, A, B, ...)
    so that a slow phase of the machine weighs on each alike."""
    for label, tree in trees.items():
        print(f"[{label}] warming up (numba cache, imports)", file=sys.stderr)
        whole_process_once(tree, tree_files(tree)[1], tmp / "warm.mcap", ["scenario.duration_s=1"])
    whole = WHOLE + tuple((f"sweep_{key[len('whole_'):]}", sets, seconds)
                          for key, sets, seconds in WHOLE if seconds)
    walls = {label: {key: [] for key, _, _ in whole} for label in trees}
    for i in range(repeats):
        print(f"whole-process replays, round {i + 1} of {repeats}", file=sys.stderr)
        for key, sets, _ in whole:
            for label, tree in trees.items():
                sweep = key.startswith("sweep_")
                if sweep and not has_sweep_mode(tree):
                    continue
                walls[label][key].append(whole_process_once(
                    tree, tree_files(tree)[1], tmp / f"{key}.mcap", sets,
                    (SWEEP,) if sweep else ()))
    # the in-process replays in turn too, a process of one warm replay a round and tree:
    # run tree after tree, a slow phase of the machine fell on one of them (a tree's figure
    # moved by a third from one run of this script to the next)
    rounds = {label: [] for label in trees}
    sweep_rounds = {label: [] for label in trees}
    for i in range(repeats):
        print(f"in-process replays, round {i + 1} of {repeats}", file=sys.stderr)
        for label, tree in trees.items():
            bench, scen = tree_files(tree)
            modes = [(rounds, [])] + ([(sweep_rounds, ["sweep"])] if has_sweep_mode(tree)
                                      else [])
            for into, extra in modes:
                r = subprocess.run([sys.executable, "-c", IN_PROCESS, bench, scen,
                                    str(tmp / "in"), "1", *extra], cwd=tree,
                                   env=child_env(tree), check=True, capture_output=True,
                                   text=True)
                into[label].append(json.loads(r.stdout.strip().splitlines()[-1]))
    results = {}
    for label in trees:
        figures = {key: statistics.median(f[key] for f in rounds[label])
                   for key in rounds[label][0]}
        if sweep_rounds[label]:
            for key in ("in_process_x", "loop_cpu_us_per_cycle", "compute_p50_us"):
                figures["sweep_" + key] = statistics.median(f[key] for f in
                                                            sweep_rounds[label])
        figures.update({key: (seconds / statistics.median(walls[label][key]) if seconds
                              else statistics.median(walls[label][key]))
                        for key, _, seconds in whole if walls[label][key]})
        results[label] = figures
    return results


ROWS = [("whole process, 6 s replay", "whole_6s_x", "{:.1f}x", "10x"),
        ("whole process, 30 s replay", "whole_30s_x", "{:.1f}x", "20x"),
        ("start-up + finish (0.01 s replay)", "startup_finish_s", "{:.2f} s", "0.5 s"),
        ("in-process (warm)", "in_process_x", "{:.1f}x", ""),
        ("log writer CPU per cycle", "writer_cpu_us_per_cycle", "{:.0f} us", ""),
        ("loop process CPU per cycle", "loop_cpu_us_per_cycle", "{:.0f} us", ""),
        ("controller compute p50", "compute_p50_us", "{:.1f} us", "25 us"),
        ("controller compute p99", "compute_p99_us", "{:.1f} us", "100 us"),
        ("sweep mode: whole process, 6 s", "sweep_6s_x", "{:.1f}x", "10x"),
        ("sweep mode: whole process, 30 s", "sweep_30s_x", "{:.1f}x", "20x"),
        ("sweep mode: in-process (warm)", "sweep_in_process_x", "{:.1f}x", ""),
        ("sweep mode: loop process CPU", "sweep_loop_cpu_us_per_cycle", "{:.0f} us", ""),
        ("sweep mode: controller compute p50", "sweep_compute_p50_us", "{:.1f} us", "")]


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--baseline", action="append", default=[],
                    help="a commit to measure beside this tree (a git worktree); may be "
                         "given more than once")
    args = ap.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        trees = {}
        try:
            for i, commit in enumerate(args.baseline):
                base = tmp / f"baseline-{i}"
                subprocess.run(["git", "worktree", "add", "--detach", str(base), commit],
                               cwd=ROOT, check=True, capture_output=True)
                trees["baseline " + commit[:8]] = base
            trees["this tree"] = ROOT
            results = measure(trees, tmp, args.repeats)
        finally:
            for tree in trees.values():
                if tree != ROOT:
                    subprocess.run(["git", "worktree", "remove", "--force", str(tree)],
                                   cwd=ROOT, capture_output=True)
    names = list(results)
    ratio = len(names) > 1
    print(f"{'figure (median of ' + str(args.repeats) + ')':<36}" +
          "".join(f"{n:>20}" for n in names) + f"{'target':>10}" +
          "".join(f"{'vs ' + n.split()[-1]:>14}" for n in names[:-1]))
    for label, key, fmt, target in ROWS:
        row = f"{label:<36}" + "".join(f"{fmt.format(results[n][key]) if key in results[n] else '-':>20}"
                                       for n in names) + f"{target:>10}"
        if ratio and key in results[names[-1]]:
            # the sweep mode's rows: this tree's sweep mode over each baseline's lockstep
            base_key = SWEEP_KEYS.get(key, key)
            row += "".join(f"{results[names[-1]][key] / results[n][base_key]:>13.2f}x"
                           for n in names[:-1])
        print(row)


if __name__ == "__main__":
    main()
