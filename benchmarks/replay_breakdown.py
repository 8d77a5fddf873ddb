"""Where a replay's time goes: its start-up phases and the parts of one period.

    .venv/bin/python benchmarks/replay_breakdown.py [--seconds 6] [--rounds 3]

Start-up, in a fresh process per round (as `rig replay` starts, its log writer started
first): the imports a replay needs, the set-up (configuration, DBC, validation), the plant
node and the controller, the log opened, a 10-cycle run, the log closed (last batch,
summary, fsync, the writer's exit).

Per period, in-process on the default scenario with the real log writer: the plant node
publishing its sensor frames, the loop's cycle (receive, checks, controller, commands, log
records), the plant node taking the command frames, the plant's period, and the log's
record and hand-off; medians and means over the run, and the writer's CPU per period.
With --sweep-mode, the periods of the sweep mode (rig.sim.sweep_mode): the plant node's
frames handed over, the loop's cycle on them, the node taking the loop's commands, the
plant, the log.
"""
import argparse
import json
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
BENCH = "config/closed_centre_ehps/bench.toml"
SCENARIO = "config/closed_centre_ehps/scenarios/sine_25deg.toml"

STARTUP = r"""
import json, sys, time
t0 = time.perf_counter()
sys.modules["asammdf"] = None            # as `rig replay` keeps it out
from rig.logs.writer import start_writer
start_writer()
import can, numpy
from rig.logs import channels as ch
from rig.config import RigSetup, parse_overrides
from rig.sim.replay import replay
import rig.kernels
t1 = time.perf_counter()
setup = RigSetup(sys.argv[1], sys.argv[2], parse_overrides(["scenario.duration_s=0.01"]))
t2 = time.perf_counter()
from rig.logs.writer import McapLog
marks = {}
open_ = McapLog.__init__
close_ = McapLog.close
def opened(self, *a, **k):
    marks["before_open"] = time.perf_counter(); open_(self, *a, **k)
    marks["opened"] = time.perf_counter()
def closed(self):
    marks["run"] = time.perf_counter(); close_(self); marks["closed"] = time.perf_counter()
McapLog.__init__, McapLog.close = opened, closed
replay(setup, sys.argv[3])
print(json.dumps({"imports_s": t1 - t0, "setup_s": t2 - t1,
                  "plant_controller_s": marks["before_open"] - t2,
                  "log_open_s": marks["opened"] - marks["before_open"],
                  "run_10_cycles_s": marks["run"] - marks["opened"],
                  "log_close_s": marks["closed"] - marks["run"]}))
"""


def startup(rounds, tmp):
    rows = []
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    env.pop("PYTHONDONTWRITEBYTECODE", None)
    for i in range(rounds + 1):                      # the first fills the bytecode cache
        out = Path(tmp) / f"s{i}.mcap"
        r = subprocess.run([sys.executable, "-c", STARTUP, BENCH, SCENARIO, str(out)],
                           cwd=ROOT, env=env, check=True, capture_output=True, text=True)
        if i:
            rows.append(json.loads(r.stdout.strip().splitlines()[-1]))
    return {k: statistics.median(r[k] for r in rows) for k in rows[0]}


def periods(seconds, tmp, rnd, sweep=False):
    import can

    from rig.config import RigSetup, parse_overrides
    from rig.logs import channels as ch
    from rig.logs.writer import McapLog
    from rig.loop.cycle import ControlLoop
    from rig.sim.plant_node import PlantNode
    from rig.sim.sweep_mode import NodeFrames, SweepSender, take_commands
    setup = RigSetup(ROOT / BENCH, ROOT / SCENARIO,
                     parse_overrides([f"scenario.duration_s={seconds}"]))
    ctrl_bus = can.Bus(interface="lockstep", channel=f"breakdown-{rnd}")
    plant_bus = can.Bus(interface="lockstep", channel=f"breakdown-{rnd}")
    node = PlantNode(setup, plant_bus, transport_delay_s=setup.transport_delay_s)
    log = McapLog(Path(tmp) / f"p{rnd}.mcap", ch.channels_for(setup, node.truth_names),
                  ch.run_metadata(setup, "replay", scenario=setup.scenario.name))
    loop = ControlLoop(setup, ctrl_bus, setup.make_controller(), log, auto_enable=True,
                       **({"sender_class": SweepSender} if sweep else {}))
    node_frames = NodeFrames(node)
    dt, n = setup.period_s, node.plant.cycles
    pc = time.perf_counter_ns
    parts = [[], [], [], [], []]
    c0 = resource.getrusage(resource.RUSAGE_CHILDREN)
    import gc
    gc.freeze()
    gc.disable()
    try:
        for k in range(n):
            t = k * dt
            a = pc()
            if sweep:
                frames = node_frames(t)
                b = pc()
                loop.cycle_checked(t, frames)
                c = pc()
                take_commands(node, loop.sender, t)
            else:
                node.publish(t)
                b = pc()
                loop.cycle(t)
                c = pc()
                node.receive(t)
            d = pc()
            y = node.advance(k)
            e = pc()
            log.record(ch.I_PLANT, int(round((t + dt) * 1e9)), y)
            log.poll()
            f = pc()
            for part, v in zip(parts, (b - a, c - b, d - c, e - d, f - e)):
                part.append(v)
    finally:
        gc.enable()
        gc.unfreeze()
    log.close()
    c1 = resource.getrusage(resource.RUSAGE_CHILDREN)
    ctrl_bus.shutdown()
    plant_bus.shutdown()
    writer = (c1.ru_utime + c1.ru_stime - c0.ru_utime - c0.ru_stime) / n
    return parts, writer


NAMES = ("plant node: publish sensor frames", "loop cycle", "plant node: take commands",
         "plant period (kernel calls)", "log record + hand-off")
SWEEP_NAMES = ("plant node: its frames handed over", "loop cycle on them",
               "plant node: take the commands") + NAMES[3:]


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=6.0)
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--sweep-mode", action="store_true", help="the sweep mode's periods")
    args = ap.parse_args(argv)
    sys.path.insert(0, str(ROOT))
    with tempfile.TemporaryDirectory() as tmp:
        s = startup(args.rounds, tmp)
        print(f"start-up phases (median of {args.rounds} fresh processes):")
        for k, v in s.items():
            print(f"  {k:<22} {1e3 * v:7.1f} ms")
        print(f"  {'total':<22} {1e3 * sum(s.values()):7.1f} ms")
        med = [[] for _ in NAMES]
        mean = [[] for _ in NAMES]
        writers = []
        for rnd in range(args.rounds):
            parts, writer = periods(args.seconds, tmp, rnd, args.sweep_mode)
            writers.append(writer)
            for i, p in enumerate(parts):
                med[i].append(statistics.median(p) / 1e3)
                mean[i].append(statistics.fmean(p) / 1e3)
        print(f"per period, {args.seconds:g} s default replay"
              f"{', sweep mode' if args.sweep_mode else ''} (median over {args.rounds} "
              f"rounds of each round's median / mean):")
        for name, m, a in zip(SWEEP_NAMES if args.sweep_mode else NAMES, med, mean):
            print(f"  {name:<36} {statistics.median(m):6.1f} / {statistics.median(a):6.1f} us")
        print(f"  {'sum':<36} {sum(statistics.median(m) for m in med):6.1f} / "
              f"{sum(statistics.median(a) for a in mean):6.1f} us")
        print(f"  {'log writer CPU (its start included)':<36} "
              f"{1e6 * statistics.median(writers):6.1f} us")


if __name__ == "__main__":
    main()
