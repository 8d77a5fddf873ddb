"""The bench daemon at the CAN FD rate against the simulated plant, beside 1 kHz classic,
in one run: `rig run --sim-plant` with config/closed_centre_ehps/bench.toml (1 kHz, five
classic frames) and bench_fd.toml (5 kHz, two CAN FD frames), alternating.

    .venv/bin/python benchmarks/fd_rate.py [--seconds 5] [--rounds 3]

Prints per configuration (medians over the rounds): cycles, overruns (grid deadlines
skipped), compute p50/p99 and lateness p50/p99. No pass/fail: this machine's two cores run
the loop, the plant and the log writer.
"""
import argparse
import statistics
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
CONFIG = ROOT / "config/closed_centre_ehps"


def one_run(bench, path, seconds, channel):
    from benchmarks.sim_daemon import run_daemon
    from rig.config import RigSetup, parse_overrides
    setup = RigSetup(bench, CONFIG / "scenarios/sine_25deg.toml",
                     parse_overrides([f'can.channel="{channel}"']))
    s = run_daemon(setup, path, seconds)
    return {"rate": setup.bench.loop.rate_hz, "cycles": s.cycles, "overruns": s.overruns,
            "c50": s.compute.percentile(50), "c99": s.compute.percentile(99),
            "l50": s.lateness.percentile(50), "l99": s.lateness.percentile(99),
            "load": 100 * setup.bus_load}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=5.0)
    ap.add_argument("--rounds", type=int, default=3)
    args = ap.parse_args(argv)
    from benchmarks.sim_daemon import alternate
    configs = {"1 kHz classic (bench.toml)": CONFIG / "bench.toml",
               "5 kHz CAN FD (bench_fd.toml)": CONFIG / "bench_fd.toml"}
    with tempfile.TemporaryDirectory() as tmp:
        res = alternate(list(configs), args.rounds, lambda name, r, i: one_run(
            configs[name], Path(tmp) / f"{r}-{i}.mcap", args.seconds, f"fd-rate-{r}-{i}"))
    print(f"daemon against the simulated plant, {args.seconds:g} s x {args.rounds} rounds "
          f"per configuration (medians)")
    print(f"{'configuration':<30} {'bus load':>8} {'cycles':>7} {'overruns':>9} "
          f"{'compute p50':>12} {'p99':>9} {'lateness p50':>13} {'p99':>9}")
    for name, runs in res.items():
        m = {k: statistics.median(x[k] for x in runs) for k in runs[0]}
        print(f"{name:<30} {m['load']:>7.1f}% {m['cycles']:>7.0f} {m['overruns']:>9.0f} "
              f"{1e6 * m['c50']:>9.1f} us {1e6 * m['c99']:>6.1f} us {1e6 * m['l50']:>10.1f} us "
              f"{1e6 * m['l99']:>6.1f} us")


if __name__ == "__main__":
    main()
