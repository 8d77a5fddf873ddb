"""Replay speed and controller compute time for the default scenario with full logging.

Prints simulated seconds per wall second (median of --repeats replays, each including the
MCAP writer's start and finish) and the controller side's compute time per cycle (receive,
decode, checks, control, encode, send, log hand-off) p50 / p99 / max over all cycles.

    .venv/bin/python benchmarks/replay_speed.py [--repeats 3] [--set key=value ...]
"""
import argparse
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from rig.config import RigSetup, parse_overrides  # noqa: E402
from rig.replay import replay  # noqa: E402


def bare_bus_speed(cycles, sensor_frames=3, command_frames=2):
    """Real-time factor of the CAN traffic alone: per 1 ms cycle, the plant sends
    `sensor_frames` plain can.Message frames and the loop sends `command_frames` over
    python-can's virtual bus, each side draining its queue as the replay does."""
    import can
    a = can.Bus(interface="virtual", channel="bench-bare", preserve_timestamps=True)
    b = can.Bus(interface="virtual", channel="bench-bare", preserve_timestamps=True)
    data = bytes(8)
    t0 = time.perf_counter()
    for k in range(cycles):
        t = k * 1e-3
        for i in range(sensor_frames):
            b.send(can.Message(arbitration_id=0x110 + i, data=data, is_extended_id=False,
                               timestamp=t))
        while a.recv(0.0) is not None:
            pass
        for i in range(command_frames):
            a.send(can.Message(arbitration_id=0x200 + i, data=data, is_extended_id=False,
                               timestamp=t))
        while b.recv(0.0) is not None:
            pass
    wall = time.perf_counter() - t0
    a.shutdown()
    b.shutdown()
    return cycles * 1e-3 / wall


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--bench", default=str(ROOT / "config/closed_centre_ehps/bench.toml"))
    ap.add_argument("--scenario", default=str(ROOT / "config/closed_centre_ehps/scenarios/sine_25deg.toml"))
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--set", dest="overrides", action="append", default=[])
    args = ap.parse_args(argv)
    setup = RigSetup(args.bench, args.scenario, parse_overrides(args.overrides))
    sim_s = setup.scenario.duration_s
    speeds, computes, bare = [], [], []
    startup = []
    tiny = RigSetup(args.bench, args.scenario,
                    parse_overrides(args.overrides + ["scenario.duration_s=0.01"]))
    with tempfile.TemporaryDirectory() as tmp:
        replay(setup, Path(tmp) / "warmup.mcap")           # numba cache load, imports
        for i in range(args.repeats):
            t0 = time.perf_counter()
            replay(tiny, Path(tmp) / f"tiny{i}.mcap")
            startup.append(time.perf_counter() - t0)
        for i in range(args.repeats):
            t0 = time.perf_counter()
            r = replay(setup, Path(tmp) / f"run{i}.mcap", keep_compute_times=True)
            wall = time.perf_counter() - t0
            speeds.append(sim_s / wall)
            computes.extend(r.compute_s)
            bare.append(bare_bus_speed(r.cycles))
    c = np.array(computes) * 1e6
    print(f"scenario {setup.scenario.name}: {sim_s:g} s simulated at "
          f"{setup.bench.loop.rate_hz:g} Hz, {args.repeats} replays with full MCAP logging")
    print(f"replay speed: median {statistics.median(speeds):.1f}x real time "
          f"(runs: {', '.join(f'{s:.1f}' for s in speeds)})")
    st = statistics.median(startup)
    walls = [sim_s / v for v in speeds]
    print(f"of which start-up and finish (log writer process, set-up): median {st:.2f} s per "
          f"replay; without it {sim_s / (statistics.median(walls) - st):.1f}x real time")
    print(f"bare virtual-bus traffic of the same frames (no codec, control, plant or log): "
          f"median {statistics.median(bare):.1f}x real time; the replay runs at "
          f"{statistics.median(speeds) / statistics.median(bare):.2f} of it")
    print(f"controller compute per cycle: p50 {np.percentile(c, 50):.1f} us, "
          f"p99 {np.percentile(c, 99):.1f} us, max {c.max():.0f} us over {len(c)} cycles")


if __name__ == "__main__":
    main()
