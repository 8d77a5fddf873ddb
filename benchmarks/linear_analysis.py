"""The closed-centre rig's linear analysis (eq 15-35), timed beside a baseline commit.

For this tree and (with --baseline COMMIT) a checkout of that commit, in a process of each
tree's own a round (--rounds), the interpreter warm (python-control imported, the setup
read), it prints the median over the rounds' --repeats each of:
- the plan's check: the run's configuration at every torque level (the `linear_verdict`
  and `linear_min_margin_db` measures of a bench-test plan, `_run_analysis`);
- the paper's table: `margin_table` of the four paper cases (`rig analyze`'s table);
and whether the two trees give the same numbers, to the bit (every field of every row).
The trees' rounds are taken in turn, so that a slow phase weighs on each alike.

    .venv/bin/python benchmarks/linear_analysis.py [--repeats 5] [--baseline COMMIT]
"""
import argparse
import contextlib
import json
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from replay_speed import baseline_and_this, child_env  # noqa: E402

CHILD = r"""
import json, sys, time
sys.path.insert(0, ".")
from rig.config import RigSetup, parse_overrides
from rig_controllers.closed_centre_ehps.linear import (
    SteeringLoopModel, _run_analysis, margin_table)
repeats = int(sys.argv[1])
setup = RigSetup("config/closed_centre_ehps/bench.toml",
                 "config/closed_centre_ehps/scenarios/sine_25deg.toml", parse_overrides([]))
plan, table = [], []
for _ in range(repeats):
    t0 = time.perf_counter()
    verdict = _run_analysis(setup)
    plan.append(time.perf_counter() - t0)
    t0 = time.perf_counter()
    rows = margin_table(SteeringLoopModel(setup))
    table.append(time.perf_counter() - t0)
print(json.dumps({"plan_s": plan, "table_s": table,
                  "numbers": repr((verdict, [sorted(r.items()) for r in rows]))}))
"""


def run_tree(tree, repeats):
    r = subprocess.run([sys.executable, "-c", CHILD, str(repeats)], cwd=tree,
                       env=child_env(tree), capture_output=True, text=True, check=True)
    return json.loads(r.stdout)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--rounds", type=int, default=2)
    ap.add_argument("--baseline", help="a commit to measure beside this tree (a git worktree)")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory(prefix="rig-linear-") as tmp, \
            contextlib.ExitStack() as stack:
        trees = baseline_and_this(stack, args.baseline, Path(tmp) / "baseline")
        got = {name: {"plan_s": [], "table_s": [], "numbers": set()} for name in trees}
        for i in range(args.rounds):
            for name, tree in trees.items():
                print(f"round {i + 1}/{args.rounds}: {name}", file=sys.stderr, flush=True)
                r = run_tree(tree, args.repeats)
                got[name]["plan_s"] += r["plan_s"]
                got[name]["table_s"] += r["table_s"]
                got[name]["numbers"].add(r["numbers"])
    print(f"{'tree':<22} {'plan check (s)':>15} {'paper table (s)':>16}")
    for name, g in got.items():
        print(f"{name:<22} {statistics.median(g['plan_s']):15.3f} "
              f"{statistics.median(g['table_s']):16.3f}")
    if args.baseline:
        (b, bg), (_, h) = list(got.items())
        print(f"{'ratio (baseline/this)':<22} "
              f"{statistics.median(bg['plan_s']) / statistics.median(h['plan_s']):15.2f} "
              f"{statistics.median(bg['table_s']) / statistics.median(h['table_s']):16.2f}")
        same = len(bg["numbers"] | h["numbers"]) == 1
        print(f"the same numbers in both trees, every field of every row: "
              f"{'yes' if same else 'NO'}")


if __name__ == "__main__":
    main()
