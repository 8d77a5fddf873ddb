"""How much of a run a kill loses: `rig run --sim-plant` killed with SIGKILL, the daemon
alone (its writer finishes the file) or the whole process group (a power cut), and the time
from the kill to the last record in the log.

    .venv/bin/python benchmarks/kill_loss.py [--rounds 5]

The design bounds the loss by the writer's flush interval ([log] flush_interval_s, 0.5 s)
plus what waits in the pipe; how close a run comes to it depends on how the machine
schedules the writer, so it is a figure here and not a test (tests/test_daemon_process.py
checks that what is left is readable and gap-free). Prints the median and the worst per
kind of kill.
"""
import argparse
import os
import signal
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
RIG = str(Path(sys.executable).with_name("rig"))
RELAXED = ["--set", "limits.sensor_timeout_s=0.5", "--set", "limits.watchdog_s=1.0",
           "--set", "bench_io.timeout_s=0.5"]


def open_by_anyone(path):
    """Whether any process still has the file open (from /proc)."""
    target = str(path.resolve())
    for pid in filter(str.isdigit, os.listdir("/proc")):
        try:
            if any(os.path.realpath(f"/proc/{pid}/fd/{fd}") == target
                   for fd in os.listdir(f"/proc/{pid}/fd")):
                return True
        except OSError:
            continue
    return False


def one_kill(folder, group):
    from rig.logs.reader import read_log
    proc = subprocess.Popen([RIG, "run", "--sim-plant", "--log-dir", str(folder), *RELAXED],
                            cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                            start_new_session=True)
    deadline = time.monotonic() + 60
    path = None
    while time.monotonic() < deadline:
        logs = list(Path(folder).glob("rig-*.mcap"))
        if logs and logs[0].stat().st_size >= 400_000:
            path = logs[0]
            break
        time.sleep(0.01)
    if path is None:
        proc.kill()
        raise SystemExit("kill_loss: the daemon's log did not grow")
    t_kill = time.monotonic()
    if group:
        os.killpg(proc.pid, signal.SIGKILL)
    else:
        proc.send_signal(signal.SIGKILL)
    proc.wait()
    end = time.monotonic() + 30
    while time.monotonic() < end:         # the orphaned writer finishing the file
        if not open_by_anyone(path):
            break
        time.sleep(0.01)
    return t_kill - read_log(path).end_ns * 1e-9       # CLOCK_MONOTONIC, shared


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rounds", type=int, default=5)
    args = ap.parse_args(argv)
    res = {"daemon killed (writer finishes)": [], "process group killed (power cut)": []}
    with tempfile.TemporaryDirectory() as tmp:
        for r in range(args.rounds):
            for i, name in enumerate(res):
                folder = Path(tmp) / f"{r}-{i}"
                folder.mkdir()
                res[name].append(one_kill(folder, group=bool(i)))
                print(f"round {r + 1}/{args.rounds}: {name} done", file=sys.stderr)
    print(f"time from the kill to the log's last record, {args.rounds} kills each")
    for name, xs in res.items():
        print(f"{name:<36} median {statistics.median(xs):.3f} s, worst {max(xs):.3f} s")


if __name__ == "__main__":
    main()
