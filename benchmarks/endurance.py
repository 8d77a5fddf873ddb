"""A soak: the bench daemon for a long run, as a durability test runs it, in two set-ups.

    .venv/bin/python benchmarks/endurance.py [--hours 1] [--encoding json|cdr] [--split-s 600]
                                             [--only lockstep|two-process]

1. **lockstep**: the daemon against the simulated plant in lockstep (rig test --sim's path:
   LockstepClock, the plant repeating the paper's sine; on python-can's virtual bus, as
   when the figures in docs/bench-tests.md were measured, where `rig test --sim` now uses
   the lockstep bus) for H hours of simulated time, as
   fast as it goes;
2. **two processes**: `rig run` against `rig plant` over udp_multicast, in a network
   namespace of its own, for H hours of real time (skipped where no namespace can be made).

Each prints, per simulated (1) or real (2) hour: the log's size (its split files summed),
the daemon's RSS at the start and at the end (VmRSS; VmHWM, the peak), the log writer's
CPU time per cycle (its utime + stime over the cycles run), and skipped deadlines; and the
extrapolation to a day. No pass/fail: these are the figures for the README.
"""
import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

TICK = os.sysconf("SC_CLK_TCK")
RIG = str(Path(sys.executable).with_name("rig"))


def proc_status(pid, key):
    """VmRSS / VmHWM of a process, in bytes (0 when it is gone)."""
    try:
        with open(f"/proc/{pid}/status") as fh:
            for line in fh:
                if line.startswith(key + ":"):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    return 0


def cpu_s(pid):
    """utime + stime of a process, in seconds."""
    with open(f"/proc/{pid}/stat") as fh:
        fields = fh.read().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / TICK


def children(pid):
    out = []
    for task in os.listdir(f"/proc/{pid}/task"):
        try:
            with open(f"/proc/{pid}/task/{task}/children") as fh:
                out += [int(c) for c in fh.read().split()]
        except OSError:
            pass
    return out


def log_bytes(folder):
    return sum(p.stat().st_size for p in Path(folder).glob("*.mcap"))


def lockstep(hours, encoding, split_s, tmp):
    import can

    from rig.bench.daemon import BenchDaemon
    from rig.canbus.canio import open_bus
    from rig.config import RigSetup, parse_overrides
    from rig.sim.plant_runner import LockstepClock, PlantRunner
    seconds = 3600.0 * hours
    setup = RigSetup(ROOT / "config/closed_centre_ehps/bench.toml",
                     ROOT / "config/closed_centre_ehps/scenarios/sine_25deg.toml",
                     parse_overrides([f'log.encoding="{encoding}"',
                                      f"log.split_every_s={split_s}", "log.min_free_s=0",
                                      "can.channel=\"soak\""]))
    plant_bus = can.Bus(interface="virtual", channel="soak", preserve_timestamps=True)
    runner = PlantRunner(setup, plant_bus)
    clock = LockstepClock(runner, setup.period_s)
    runner.node.publish(0.0)
    samples = []
    writer = []

    def hook(t):
        k = round(t * 1000)
        if k == 1 or k % 60000 == 0:           # at the start, then every simulated minute
            samples.append((t, proc_status(os.getpid(), "VmRSS")))
            if k % 600000 == 0:
                print(f"lockstep: {t / 60:.0f} of {seconds / 60:.0f} min", file=sys.stderr)
    clock.hooks.append(hook)
    daemon = BenchDaemon(setup, Path(tmp) / "soak.mcap", clock=clock, duration_s=seconds,
                         install_signals=False, auto_enable=True,
                         bus_factory=lambda: open_bus(setup.bench.can,
                                                      {f.frame_id for f in setup.rig_rx_frames}))
    w0 = time.perf_counter()
    cpu_writer = {}

    def sampler(loop, now):      # the writer's CPU, read every simulated second
        if round(now * 1000) % 1000 == 0:
            if not writer:
                writer.extend(children(os.getpid()))
            try:
                cpu_writer["s"] = sum(cpu_s(p) for p in writer)
            except OSError:
                pass
    daemon.sampler = sampler
    summary = daemon.run()
    wall = time.perf_counter() - w0
    plant_bus.shutdown()
    return {"trips": trips(Path(tmp) / "soak.mcap"), "setup": "lockstep", "hours": hours,
            "encoding": encoding, "wall_s": wall,
            "cycles": summary.cycles, "overruns": summary.overruns,
            "log_bytes": log_bytes(tmp), "files": len(list(Path(tmp).glob("*.mcap"))),
            "rss_start": samples[1][1] if len(samples) > 1 else samples[0][1],
            "rss_end": samples[-1][1], "rss_peak": proc_status(os.getpid(), "VmHWM"),
            "writer_cpu_s": cpu_writer.get("s", 0.0), "final_state": summary.state_at_end}


def two_process(hours, encoding, split_s, tmp):
    seconds = 3600.0 * hours
    relaxed = ["--set", "limits.sensor_timeout_s=0.5", "--set", "limits.watchdog_s=1.0",
               "--set", "bench_io.timeout_s=0.5"]
    common = ["--interface", "udp_multicast", "--channel", "239.74.163.9", *relaxed]
    plant = subprocess.Popen([*plant_realtime(), RIG, "plant", *common,
                              "--duration", str(seconds + 30)],
                             stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    run = subprocess.Popen([RIG, "run", *common, "--set", "operator.auto_enable=true",
                            "--enable", "--duration", str(seconds), "--log-dir", tmp,
                            "--set", f'log.encoding="{encoding}"',
                            "--set", f"log.split_every_s={split_s}"],
                           stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    t0 = time.monotonic()
    rss = []
    writer_cpu = 0.0
    while run.poll() is None:
        time.sleep(5.0)                 # a benchmark's sampling period, not a test's wait
        rss.append(proc_status(run.pid, "VmRSS"))
        try:
            # the last reading before the writer ends (after it, no child is left)
            writer_cpu = sum(cpu_s(p) for p in children(run.pid)) or writer_cpu
        except OSError:
            pass                        # the writer ended between the listing and the read
        if int(time.monotonic() - t0) % 600 < 5:
            print(f"two processes: {(time.monotonic() - t0) / 60:.0f} of {seconds / 60:.0f} "
                  f"min", file=sys.stderr)
    out = run.stdout.read()
    plant.terminate()
    plant.wait()
    line = next((ln for ln in out.splitlines() if " cycles, " in ln), "")
    words = line.split()
    cycles = int(words[2]) if len(words) > 4 else 0
    overruns = int(words[4]) if len(words) > 4 else 0
    rss = [r for r in rss if r] or [0]
    log_path = line.rsplit("log ", 1)[-1].strip() if "log " in line else ""
    return {"trips": trips(log_path) if log_path else {}, "setup": "two processes",
            "hours": hours, "encoding": encoding,
            "wall_s": time.monotonic() - t0, "cycles": cycles, "overruns": overruns,
            "log_bytes": log_bytes(tmp), "files": len(list(Path(tmp).glob("*.mcap"))),
            "rss_start": rss[min(1, len(rss) - 1)], "rss_end": rss[-1], "rss_peak": max(rss),
            "writer_cpu_s": writer_cpu, "summary": line}


def plant_realtime():
    """The command prefix that runs the simulated plant as the bench's hardware runs: on
    time. SCHED_FIFO 70 (under the loop's 80), pinned to a CPU the loop does not use. Without
    it, on a loaded 2-core machine, the plant process's periods stretch to 5-30 ms; its
    command timeout then opens the valves to tank, and the rig trips on the pressure the
    controller builds back (a 30-minute soak beside mutation runs: one pressure_limit).
    Empty where chrt is missing or not permitted."""
    import shutil

    from rig.config import RigSetup
    cpu = RigSetup(ROOT / "config/closed_centre_ehps/bench.toml", None, {}).bench.realtime.cpu
    others = sorted(os.sched_getaffinity(0) - {cpu})
    if not others or shutil.which("chrt") is None or shutil.which("taskset") is None:
        return []
    prefix = ["chrt", "-f", "70", "taskset", "-c", str(others[0])]
    if subprocess.run([*prefix, "true"], capture_output=True).returncode != 0:
        return []
    print(f"  plant: SCHED_FIFO 70 on CPU {others[0]}", file=sys.stderr)
    return prefix


def trips(log_path):
    """{why the rig went safe: how often} from a run's events (every file of a split log)."""
    import collections

    from rig.logs.reader import read_log
    try:
        log = read_log(log_path, decode={"/rig/events"})
    except Exception as exc:         # a benchmark reports what it could not read
        return {"unreadable": str(exc)}
    times, events = log.rows("/rig/events")
    safe = [(t, e["detail"]) for t, e in zip(times, events)
            if e.get("kind") == "state" and e.get("detail", "").startswith("safe:")]
    counts = dict(collections.Counter(d for _, d in safe))
    if safe:
        # when, in seconds into the run, the rig first went safe for each cause
        first = {}
        for t, d in safe:
            first.setdefault(d, round((t - times[0]) * 1e-9, 3))
        counts["first_s"] = first
    return counts


def keep(tmp, folder, name):
    """The run's log files copied to folder/name (nothing when folder is None)."""
    if folder is None:
        return
    import shutil
    dest = Path(folder) / name
    dest.mkdir(exist_ok=True)
    for f in sorted(Path(tmp).rglob("*.mcap")):
        shutil.copy2(f, dest / f.name)
    print(f"  log files kept in {dest}", file=sys.stderr)


def report(r):
    per_hour = 1.0 / r["hours"]
    cycles = max(r["cycles"], 1)
    print(f"{r['setup']} ({r['encoding']}, {r['hours'] * 60:g} min, wall {r['wall_s']:.0f} s): "
          f"{r['cycles']} cycles, {r['overruns']} skipped deadlines "
          f"({100 * r['overruns'] / max(cycles + r['overruns'], 1):.3f} %), "
          f"{r['files']} files")
    print(f"  log {r['log_bytes'] * per_hour / 1e9:.2f} GB per hour, "
          f"{r['log_bytes'] * per_hour * 24 / 1e9:.1f} GB per day")
    print(f"  RSS {r['rss_start'] / 1e6:.1f} MB after a minute, {r['rss_end'] / 1e6:.1f} MB at "
          f"the end (peak {r['rss_peak'] / 1e6:.1f} MB): "
          f"{(r['rss_end'] - r['rss_start']) * per_hour / 1e6:+.1f} MB per hour")
    print(f"  writer CPU {1e6 * r['writer_cpu_s'] / cycles:.1f} us per cycle; skipped deadlines "
          f"{r['overruns'] * per_hour:.0f} per hour")
    first = r["trips"].get("first_s", {})
    print("  went safe: " + (", ".join(f"{k} x{v}" + (f" (first at {first[k]:.3f} s)"
                                                       if k in first else "")
                                       for k, v in r["trips"].items() if k != "first_s")
                             or "never before the end"))


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--hours", type=float, default=1.0)
    ap.add_argument("--encoding", choices=("json", "cdr"), default="cdr")
    ap.add_argument("--split-s", type=float, default=600.0)
    ap.add_argument("--only", choices=("lockstep", "two-process"),
                    help="run one of the two set-ups (default: both, one after the other)")
    ap.add_argument("--inside", action="store_true", help=argparse.SUPPRESS)
    ap.add_argument("--json", action="store_true", help="the figures as JSON")
    ap.add_argument("--keep", metavar="DIR",
                    help="copy each run's log files into DIR/lockstep or DIR/two-process "
                         "(to look into a trip afterwards)")
    args = ap.parse_args()
    if args.keep is not None and not Path(args.keep).is_dir():
        print(f"rig: --keep: {args.keep} is not an existing folder", file=sys.stderr)
        sys.exit(2)
    from benchmarks.sim_daemon import reexec_in_network_namespace
    results = []
    if not args.inside:
        if args.only != "two-process":
            with tempfile.TemporaryDirectory() as tmp:
                results.append(lockstep(args.hours, args.encoding, args.split_s, tmp))
                keep(tmp, args.keep, "lockstep")
            report(results[-1])
        if args.only == "lockstep":
            return
        argv = [a for a in sys.argv[1:]]
        code = reexec_in_network_namespace(Path(__file__), argv)
        if code is None:
            print("two processes: skipped (no network namespace here)")
        return
    with tempfile.TemporaryDirectory() as tmp:
        results.append(two_process(args.hours, args.encoding, args.split_s, tmp))
        keep(tmp, args.keep, "two-process")
    report(results[-1])
    if args.json:
        print(json.dumps(results))


if __name__ == "__main__":
    main()
