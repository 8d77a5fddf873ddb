"""The bench loop beside this machine's real-time floor, in one run: cyclictest, a bare
Python loop on rig.loop.clock, and the daemon against the plant process, each with normal
scheduling and with the real-time settings of [realtime], in alternating rounds; then the
daemon with each setting left out in turn (what each one is worth), and the 5 kHz CAN FD
bench.

    apt-get install rt-tests            # cyclictest (Debian's rt-tests); as root, or with
                                        # CAP_SYS_NICE and CAP_IPC_LOCK, for the settings
    .venv/bin/python benchmarks/rt_floor.py [--seconds 10] [--rounds 3]

The daemon talks to `rig plant` over udp_multicast inside a network namespace made here
with loopback alone (unshare -n), so no frame leaves the machine. The settings are those
of config/closed_centre_ehps/bench.toml's [realtime] (for the bare loop and cyclictest:
the same priority, CPU and memory lock). Lateness is each wake-up's delay past its deadline
on the absolute grid; skipped is the deadlines the loop woke too late for. One table:
medians over the rounds, and the ratio of each p99 to the floor's (cyclictest with the
settings). No pass/fail: these machines stall at random.
"""
import argparse
import json
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
CONFIG = ROOT / "config/closed_centre_ehps"
RELAXED = ["limits.sensor_timeout_s=0.5", "limits.watchdog_s=1.0", "bench_io.timeout_s=0.5"]
OFF = ["realtime.priority=0", "realtime.cpu=-1", "realtime.lock_memory=false",
       "realtime.timer_slack_ns=0", "realtime.spin_us=0"]
# the daemon with one setting left out (the bench's value back to "leave as is")
WITHOUT = {"priority": "realtime.priority=0", "cpu": "realtime.cpu=-1",
           "lock_memory": "realtime.lock_memory=false", "timer_slack_ns": "realtime.timer_slack_ns=0",
           "spin_us": "realtime.spin_us=0"}


def bench_realtime(bench):
    from rig.config import RigSetup
    return RigSetup(bench, None).bench.realtime


def relaxed(bench):
    """The timeouts widened (a stall of this machine must not end a run), for the tables
    the bench has."""
    from rig.config import RigSetup
    has_io = RigSetup(bench, None).bench.bench_io is not None
    return [o for o in RELAXED if has_io or not o.startswith("bench_io.")]


# --- cyclictest ------------------------------------------------------------------------------
def cyclictest(rt, cycles, interval_us):
    cmd = ["cyclictest", "-q", "-i", str(interval_us), "-l", str(cycles), "-h", "20000"]
    if rt is not None:
        cmd += ["-p", str(rt.priority)] if rt.priority else []
        cmd += ["-a", str(rt.cpu)] if rt.cpu >= 0 else []
        cmd += ["-m"] if rt.lock_memory else []
    out = subprocess.run(cmd, capture_output=True, text=True, check=True).stdout
    hist = []
    for line in out.splitlines():
        if line[:1].isdigit():
            us, count = line.split()[:2]
            hist += [int(us)] * int(count)
    hist.sort()
    n = len(hist)
    return {"cycles": n, "skipped": sum(h >= interval_us for h in hist),
            "l50": hist[n // 2] * 1e-6, "l99": hist[int(0.99 * n)] * 1e-6, "c99": None}


# --- the bare Python loop (child process: the settings change the process) ---------------
def bare_child(args):
    from rig.config import RealtimeSection
    from rig.loop.clock import CycleScheduler, MonotonicClock
    from rig.loop.realtime import apply_realtime
    rt = RealtimeSection(**json.loads(args.realtime))
    apply_realtime(rt)
    period = 1.0 / args.rate
    clock = MonotonicClock(rt.spin_us * 1e-6)
    sched = CycleScheduler(period, clock.now())
    late = []
    for _ in range(args.cycles):
        clock.sleep_until(sched.deadline_s)
        lateness, _ = sched.wake(clock.now())
        late.append(lateness)
    late.sort()
    n = len(late)
    print(json.dumps({"cycles": n, "skipped": sched.overruns, "l50": late[n // 2],
                      "l99": late[int(0.99 * n)], "c99": None}))


def bare(rt, cycles, rate):
    from rig.config import RealtimeSection
    rt = rt or RealtimeSection()
    out = subprocess.run([sys.executable, __file__, "--bare-child", "--realtime",
                          rt.model_dump_json(), "--cycles", str(cycles), "--rate", str(rate)],
                         capture_output=True, text=True, check=True).stdout
    return json.loads(out)


# --- the daemon against the plant process ------------------------------------------------
def daemon_child(args):
    from rig.bench.daemon import BenchDaemon
    from rig.config import RigSetup, parse_overrides
    over = relaxed(Path(args.bench)) + json.loads(args.overrides) + [
        'can.interface="udp_multicast"', f'can.channel="{args.channel}"']
    setup = RigSetup(Path(args.bench), CONFIG / "scenarios/sine_25deg.toml",
                     parse_overrides(over))
    with tempfile.TemporaryDirectory() as tmp:
        s = BenchDaemon(setup, Path(tmp) / "d.mcap", duration_s=args.seconds,
                        install_signals=False, auto_enable=True, realtime=True).run()
    print(json.dumps({"cycles": s.cycles, "skipped": s.overruns,
                      "l50": s.lateness.percentile(50), "l99": s.lateness.percentile(99),
                      "c99": s.compute.percentile(99), "warnings": s.warnings}))


def daemon(bench, overrides, seconds, channel):
    out = subprocess.run([sys.executable, __file__, "--daemon-child", "--bench", str(bench),
                          "--overrides", json.dumps(overrides), "--seconds", str(seconds),
                          "--channel", channel], capture_output=True, text=True)
    if out.returncode != 0:
        raise SystemExit(f"rt_floor: the daemon failed: {out.stderr.strip()[-2000:]}")
    return json.loads(out.stdout)


def start_plant(bench, channel, seconds):
    rig = str(Path(sys.executable).with_name("rig"))
    return subprocess.Popen([rig, "plant", "--config", str(bench), "--interface",
                             "udp_multicast", "--channel", channel, "--duration", str(seconds)]
                            + sum((["--set", o] for o in relaxed(bench)), []), cwd=ROOT,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)


def run_inside(args):
    from benchmarks.sim_daemon import alternate
    bench1, bench5 = CONFIG / "bench.toml", CONFIG / "bench_fd.toml"
    rt1 = bench_realtime(bench1)
    n1 = int(args.seconds * 1000)
    ch1, ch5 = "239.74.163.3", "239.74.163.4"
    variants = {
        "cyclictest, normal": lambda: cyclictest(None, n1, 1000),
        "cyclictest, settings (the floor)": lambda: cyclictest(rt1, n1, 1000),
        "bare Python loop, normal": lambda: bare(None, n1, 1000.0),
        "bare Python loop, settings": lambda: bare(rt1, n1, 1000.0),
        "daemon 1 kHz, normal": lambda: daemon(bench1, OFF, args.seconds, ch1),
        "daemon 1 kHz, settings": lambda: daemon(bench1, [], args.seconds, ch1),
    }
    for key, over in WITHOUT.items():
        if getattr(rt1, key):
            variants[f"daemon 1 kHz, settings less {key}"] = (
                lambda over=over: daemon(bench1, [over], args.seconds, ch1))
    variants["daemon 5 kHz FD, normal"] = lambda: daemon(bench5, OFF, args.seconds, ch5)
    variants["daemon 5 kHz FD, settings"] = lambda: daemon(bench5, [], args.seconds, ch5)
    total = 2 * args.rounds * len(variants) * args.seconds + 60
    plants = [start_plant(bench1, ch1, total), start_plant(bench5, ch5, total)]
    try:
        res = alternate(list(variants), args.rounds, lambda name, r, i: variants[name]())
    finally:
        for p in plants:
            p.terminate()
            p.wait()
    floor = statistics.median(x["l99"] for x in res["cyclictest, settings (the floor)"])
    bare_rt = statistics.median(x["l99"] for x in res["bare Python loop, settings"])
    print(f"{args.seconds:g} s x {args.rounds} rounds each (medians); settings: "
          f"{rt1.model_dump()}; {os.cpu_count()} CPUs")
    print(f"{'loop':<36} {'cycles':>7} {'skipped':>8} {'late p50':>9} {'p99':>8} "
          f"{'p99/floor':>9} {'p99/bare':>8} {'compute p99':>11}")
    for name, runs in res.items():
        m = {k: statistics.median(x[k] for x in runs) for k in ("cycles", "skipped", "l50", "l99")}
        c99 = runs[0]["c99"]
        c99 = "" if c99 is None else f"{1e6 * statistics.median(x['c99'] for x in runs):.0f} us"
        pct = 100.0 * m["skipped"] / max(m["cycles"] + m["skipped"], 1)
        print(f"{name:<36} {m['cycles']:>7.0f} {pct:>7.2f}% {1e6 * m['l50']:>6.0f} us "
              f"{1e6 * m['l99']:>5.0f} us {m['l99'] / floor:>9.2f} {m['l99'] / bare_rt:>8.2f} "
              f"{c99:>11}")
    warned = {w for runs in res.values() for x in runs for w in x.get("warnings", [])}
    for w in sorted(warned):
        print(f"warning: {w}")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=10.0)
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--inside", action="store_true", help=argparse.SUPPRESS)
    ap.add_argument("--bare-child", action="store_true", help=argparse.SUPPRESS)
    ap.add_argument("--daemon-child", action="store_true", help=argparse.SUPPRESS)
    for name in ("--realtime", "--bench", "--overrides", "--channel"):
        ap.add_argument(name, help=argparse.SUPPRESS)
    ap.add_argument("--cycles", type=int, help=argparse.SUPPRESS)
    ap.add_argument("--rate", type=float, help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.bare_child:
        return bare_child(args)
    if args.daemon_child:
        return daemon_child(args)
    if args.inside:
        return run_inside(args)
    if shutil.which("cyclictest") is None:
        sys.exit("rt_floor: cyclictest not found: apt-get install rt-tests")
    from benchmarks.sim_daemon import reexec_in_network_namespace
    code = reexec_in_network_namespace(Path(__file__).resolve(),
                                       ["--seconds", str(args.seconds), "--rounds",
                                        str(args.rounds)])
    if code is None:
        sys.exit("rt_floor: no network namespace can be made here (unshare -n): the daemon "
                 "needs one for the plant process")
    sys.exit(code)


if __name__ == "__main__":
    main()
