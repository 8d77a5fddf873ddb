"""Loop timing of the bench daemon at 1 kHz against the plant node, beside a naive
time.sleep(period) loop, in one run.

    .venv/bin/python benchmarks/loop_jitter.py [--seconds 60]

Daemon and plant are two processes talking udp_multicast inside a network namespace made
here with loopback alone (unshare -n), so no frame leaves the machine; where the namespace
cannot be made, the plant runs in-process on the virtual bus instead (said in the output).
Both loops run the same daemon code; the naive one sleeps a fixed period after each cycle
instead of sleeping to absolute deadlines, so its wake-ups drift off the 1 kHz grid.
Lateness is measured against the grid; overruns are grid deadlines skipped. No pass/fail:
these machines stall at random.
"""
import argparse
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

RELAXED = ["limits.sensor_timeout_s=0.5", "limits.watchdog_s=1.0", "bench_io.timeout_s=0.5"]


class NaiveSleepClock:
    """time.sleep(period) after each cycle, whatever the cycle took."""

    def __init__(self, period_s):
        self.period_s = period_s
        self.first = True

    def now(self):
        return time.monotonic()

    def sleep_until(self, deadline_s):
        if self.first:                       # start on the grid like the daemon
            self.first = False
            d = deadline_s - time.monotonic()
            if d > 0:
                time.sleep(d)
            return
        time.sleep(self.period_s)


def run_inside(args):
    from rig.bench.daemon import BenchDaemon
    from rig.canbus.canio import open_bus
    from rig.config import RigSetup, parse_overrides
    from rig.loop.clock import MonotonicClock
    iface = args.interface
    over = RELAXED + [f'can.interface="{iface}"', f'can.channel="{args.channel}"']
    setup = RigSetup(ROOT / "config/closed_centre_ehps/bench.toml",
                     ROOT / "config/closed_centre_ehps/scenarios/sine_25deg.toml",
                     parse_overrides(over))
    rig = str(Path(sys.executable).with_name("rig"))
    plant = None
    thread_runner = None
    if iface == "udp_multicast":
        plant = subprocess.Popen([rig, "plant", "--interface", iface, "--channel", args.channel,
                                  "--duration", str(2 * args.seconds + 20)] +
                                 sum((["--set", o] for o in RELAXED), []), cwd=ROOT,
                                 stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    else:
        import threading

        from rig.sim.plant_runner import PlantRunner
        thread_runner = PlantRunner(setup, open_bus(setup.bench.can))
        threading.Thread(target=thread_runner.run, daemon=True).start()
    results = []
    with tempfile.TemporaryDirectory() as tmp:
        for name, clock in (("daemon (absolute deadlines)", MonotonicClock()),
                            ("naive time.sleep(period)", NaiveSleepClock(setup.period_s))):
            d = BenchDaemon(setup, Path(tmp) / f"{len(results)}.mcap", clock=clock,
                            duration_s=args.seconds, install_signals=False,
                            auto_enable=True)       # the running loop is what is measured
            s = d.run()
            results.append((name, s))
    if plant:
        plant.terminate()
        plant.wait()
    if thread_runner:
        thread_runner.stop.set()
    print(f"{args.seconds:g} s at {setup.bench.loop.rate_hz:g} Hz each, plant over {iface}"
          f"{' in its own process' if plant else ' in-process (no network namespace)'}")
    print(f"{'loop':<30} {'cycles':>7} {'overruns':>9} {'lateness p50':>13} {'p99':>9} "
          f"{'max':>9} {'compute p50':>12} {'p99':>9}")
    for name, s in results:
        L, C = s.lateness, s.compute
        print(f"{name:<30} {s.cycles:>7} {s.overruns:>9} {1e6 * L.percentile(50):>10.0f} us "
              f"{1e6 * L.percentile(99):>6.0f} us {1e6 * L.max:>6.0f} us "
              f"{1e6 * C.percentile(50):>9.0f} us {1e6 * C.percentile(99):>6.0f} us")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=60.0)
    ap.add_argument("--inside", action="store_true", help=argparse.SUPPRESS)
    ap.add_argument("--interface", default="udp_multicast", help=argparse.SUPPRESS)
    ap.add_argument("--channel", default="239.74.163.2", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.inside:
        return run_inside(args)
    from benchmarks.sim_daemon import reexec_in_network_namespace
    code = reexec_in_network_namespace(Path(__file__).resolve(), ["--seconds", str(args.seconds)])
    if code is not None:
        sys.exit(code)
    print("no network namespace here: plant in-process on the virtual bus", file=sys.stderr)
    args.interface, args.channel = "virtual", "jitter"
    run_inside(args)


if __name__ == "__main__":
    main()
