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
    from rig.canio import open_bus
    from rig.config import RigSetup, parse_overrides
    from rig.daemon import BenchDaemon
    from rig.plant_runner import PacedPlantClock, PlantRunner
    setup = RigSetup(bench, CONFIG / "scenarios/sine_25deg.toml",
                     parse_overrides([f'can.channel="{channel}"']))
    runner = PlantRunner(setup, open_bus(setup.bench.can))
    clock = PacedPlantClock(runner, setup.period_s)
    d = BenchDaemon(setup, path, clock=clock, duration_s=seconds, install_signals=False)
    try:
        s = d.run()
    finally:
        runner.node.bus.shutdown()
    return {"rate": setup.bench.loop.rate_hz, "cycles": s.cycles, "overruns": s.overruns,
            "c50": s.compute.percentile(50), "c99": s.compute.percentile(99),
            "l50": s.lateness.percentile(50), "l99": s.lateness.percentile(99),
            "load": 100 * setup.bus_load}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=5.0)
    ap.add_argument("--rounds", type=int, default=3)
    args = ap.parse_args(argv)
    configs = (("1 kHz classic (bench.toml)", CONFIG / "bench.toml"),
               ("5 kHz CAN FD (bench_fd.toml)", CONFIG / "bench_fd.toml"))
    res = {name: [] for name, _ in configs}
    with tempfile.TemporaryDirectory() as tmp:
        for r in range(args.rounds):
            for i, (name, bench) in enumerate(configs):
                res[name].append(one_run(bench, Path(tmp) / f"{r}-{i}.mcap", args.seconds,
                                         f"fd-rate-{r}-{i}"))
                print(f"round {r + 1}/{args.rounds}: {name} done", file=sys.stderr)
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
