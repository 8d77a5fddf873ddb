"""Memory over a long lockstep run: RSS after the first simulated minute and at the end.

    .venv/bin/python benchmarks/memory_soak.py [--minutes 10]

The default scenario's sine is replayed for the whole duration with full MCAP logging; RSS
is read from /proc/self/statm every simulated second.
"""
import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from rig.config import RigSetup, parse_overrides  # noqa: E402
from rig.sim.replay import replay  # noqa: E402

PAGE = os.sysconf("SC_PAGE_SIZE")


def rss_bytes():
    with open("/proc/self/statm") as fh:
        return int(fh.read().split()[1]) * PAGE


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--minutes", type=float, default=10.0)
    args = ap.parse_args(argv)
    seconds = 60.0 * args.minutes
    setup = RigSetup(ROOT / "config/closed_centre_ehps/bench.toml",
                     ROOT / "config/closed_centre_ehps/scenarios/sine_25deg.toml",
                     parse_overrides([f"scenario.duration_s={seconds}"]))
    samples = []
    t0 = time.perf_counter()

    def sample(cycles):
        samples.append((cycles / 1000.0, rss_bytes()))
        if cycles % 60000 == 0:
            print(f"  {cycles / 1000:6.0f} s simulated, RSS {rss_bytes() / 2**20:7.1f} MiB, "
                  f"{time.perf_counter() - t0:6.0f} s wall", file=sys.stderr, flush=True)
    with tempfile.TemporaryDirectory() as tmp:
        replay(setup, Path(tmp) / "soak.mcap", every_1000_cycles=sample)
        size = (Path(tmp) / "soak.mcap").stat().st_size
    after_first = next(r for s, r in samples if s >= 60.0)
    end = samples[-1][1]
    peak = max(r for _, r in samples)
    print(f"{seconds:.0f} s simulated in {time.perf_counter() - t0:.0f} s wall, log "
          f"{size / 2**20:.0f} MiB: RSS after 1 min {after_first / 2**20:.1f} MiB, at the end "
          f"{end / 2**20:.1f} MiB ({100 * (end - after_first) / after_first:+.1f} %), peak "
          f"{peak / 2**20:.1f} MiB")


if __name__ == "__main__":
    main()
