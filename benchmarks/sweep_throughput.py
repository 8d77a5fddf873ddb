"""Sweep throughput: runs per minute of the smoke-sized sweep on a local Dask cluster of 1 and
2 worker processes, beside the same runs done one after another in one process (a replay in
a loop), all in one run of this script. Goal on 2 cores: 2 workers >= 1.8x one.

    .venv/bin/python benchmarks/sweep_throughput.py [--runs 16] [--duration-s 1.0]
"""
import argparse
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from rig.studies.sweep import run_case, run_sweep  # noqa: E402


def sweep_file(tmp, runs, duration_s):
    values = ", ".join(f"{20.0 + 2.0 * i}" for i in range(runs))
    path = Path(tmp) / "throughput.toml"
    path.write_text(f'name = "throughput"\nbench = "{ROOT}/config/closed_centre_ehps/bench.toml"\n'
                    f'scenarios = ["{ROOT}/config/closed_centre_ehps/scenarios/sine_25deg.toml"]\n'
                    f'keep_logs = "none"\n'
                    f'set = ["scenario.duration_s={duration_s}", "controller.prefilter=\\"lowpass\\""]\n'
                    f'measures = ["oscillation_envelope_bar", "final_state"]\n'
                    f'[grid]\n"controller.prefilter_break_hz" = [{values}]\n')
    return path


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=16)
    ap.add_argument("--duration-s", type=float, default=1.0)
    args = ap.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        sw = sweep_file(tmp, args.runs, args.duration_s)
        from rig.studies.sweep_file import load_sweep
        _, plan = load_sweep(sw)
        run_case(plan[0], tmp)                       # warm this process (numba cache, imports)
        t0 = time.perf_counter()
        for spec in plan:
            run_case(spec, tmp)
        loop = args.runs / (time.perf_counter() - t0) * 60
        rates = {}
        for n in (1, 2):
            t0 = time.perf_counter()
            run_sweep(sw, Path(tmp) / f"out{n}", workers=n, progress=False)
            rates[n] = args.runs / (time.perf_counter() - t0) * 60
    print(f"{args.runs} replays of {args.duration_s:g} s (sine_25deg), runs per minute, cluster "
          f"start and worker warm-up included:")
    print(f"  one process, replays in a loop: {loop:6.1f}")
    for n, r in rates.items():
        print(f"  local cluster, {n} worker{'s' if n > 1 else ''}:      {r:6.1f}  "
              f"({r / loop:.2f}x the loop)")
    print(f"  2 workers / 1 worker: {rates[2] / rates[1]:.2f}x")


if __name__ == "__main__":
    main()
