"""A bench test against the simulated plant (`rig test PLAN --sim`), timed as its user meets
it, beside a baseline commit in the same run.

For each shipped plan named (default: the closed-centre rig's two), in this tree and (with
--baseline COMMIT) a checkout of that commit, it prints the median wall time of --repeats
whole `rig test --sim` processes (start, every step's daemon and simulated plant, the
measures, the report), the trees taking turns so that a slow phase weighs on each alike,
the ratio, and whether the two trees' records give the same verdict and measured values.
(A baseline whose kernels differ from this tree's builds its compiled library on its first
run, into the user's kernel cache, and that run's time counts: give it --repeats 3 or more.)

    .venv/bin/python benchmarks/bench_test_sim.py [--repeats 3] [--baseline COMMIT]
        [--plan config/closed_centre_ehps/plans/vehicle.toml ...]
"""
import argparse
import contextlib
import json
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from replay_speed import baseline_and_this, child_env  # noqa: E402

PLANS = ["config/closed_centre_ehps/plans/conformity.toml",
         "config/closed_centre_ehps/plans/vehicle.toml"]


def run_once(tree, plan, out):
    """Wall seconds of one `rig test --sim` in `tree`, and its record's verdict and values
    (its results store one of its own beside the output, not the user's)."""
    env = dict(child_env(tree), XDG_DATA_HOME=str(out.parent / f"{out.name}-data"))
    argv = [sys.executable, "-m", "rig.cli", "test", plan, "--dut", "SN-BENCH", "--operator",
            "bench", "--station", "bench", "--sim", "--no-progress", "--out", str(out)]
    t0 = time.perf_counter()
    subprocess.run(argv, cwd=tree, env=env, check=True, capture_output=True)
    wall = time.perf_counter() - t0
    record = json.loads((out / "record.json").read_text())
    values = [[(m.get("name"), m.get("value"), m.get("outcome")) for m in s.get("measures", [])]
              for s in record["steps"]]
    return wall, repr((record["verdict"], values))


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--baseline", help="a commit to measure beside this tree (a git worktree)")
    ap.add_argument("--plan", action="append", help="a plan, relative to the tree")
    args = ap.parse_args()
    plans = args.plan or PLANS
    with tempfile.TemporaryDirectory(prefix="rig-bench-test-") as tmp, \
            contextlib.ExitStack() as stack:
        trees = baseline_and_this(stack, args.baseline, Path(tmp) / "baseline")
        walls = {(t, p): [] for t in trees for p in plans}
        records = {(t, p): set() for t in trees for p in plans}
        n = 0
        for i in range(args.repeats):
            for plan in plans:
                for name, tree in trees.items():
                    print(f"round {i + 1}/{args.repeats}: {name}: {plan}", file=sys.stderr,
                          flush=True)
                    n += 1
                    wall, rec = run_once(tree, plan, Path(tmp) / f"out-{n}")
                    walls[name, plan].append(wall)
                    records[name, plan].add(rec)
    names = list(trees)
    print(f"{'plan':<48} " + " ".join(f"{n:>20}" for n in names)
          + ("   ratio  same verdict and values" if args.baseline else ""))
    for plan in plans:
        med = [statistics.median(walls[n, plan]) for n in names]
        line = f"{plan:<48} " + " ".join(f"{m:19.2f}s" for m in med)
        if args.baseline:
            same = len(records[names[0], plan] | records[names[1], plan]) == 1
            line += f"  {med[0] / med[1]:6.2f}  {'yes' if same else 'NO'}"
        print(line)


if __name__ == "__main__":
    main()
