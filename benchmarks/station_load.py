"""Does the loop notice the station? The daemon as on a bench (`rig run` with the bench's
[realtime] set-up: SCHED_FIFO, its CPU, memory locked) against `rig plant` over
udp_multicast, in a network namespace made here with loopback alone; per round the daemon
alone, with `rig station` polling its status (5 Hz), and with the station and a headless
browser watching its bench page live, in alternating rounds of equal length. The figures
are the loop's own (its log's /rig/loop_timing) over a window that leaves out the first
seconds (the daemon's, the station's and the browser's start-up): skipped deadlines,
lateness p99 and compute p99. One table: medians over the rounds and the ratios to alone,
in one run.

    apt-get install chromium chromium-driver     # Debian's; pip browser downloads do not work
    .venv/bin/python benchmarks/station_load.py [--seconds 25] [--rounds 3]

As root (the real-time set-up; the namespace). On this 2-core machine the station and the
browser share the other CPU with the log writer and the plant: an upper bound of what a
bench PC would see. No pass/fail: these machines stall at random.
"""
import argparse
import os
import re
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
RIG = [sys.executable, "-m", "rig.cli"]
SUMMARY = re.compile(r"(\d+) cycles, (\d+) overruns \(skipped\), lateness p50 (\d+) us p99 "
                     r"(\d+) us max (\d+) us, compute p50 (\d+) us p99 (\d+) us")
PASSWORD = "bench-load-pw"


CHANNEL = "239.74.163.9"
BENCH = ROOT / "config/closed_centre_ehps/bench.toml"
RELAXED = ["limits.sensor_timeout_s=0.5", "limits.watchdog_s=1.0", "bench_io.timeout_s=0.5"]
WARM_S = 8.0                 # left out of the window: every start-up
BUS = ["--interface", "udp_multicast", "--channel", CHANNEL]


def daemon(folder, seconds):
    (folder / "daemon").mkdir(mode=0o700, exist_ok=True)
    return subprocess.Popen(RIG + ["run", "--config", str(BENCH), *BUS, "--log-dir",
                                   str(folder / "daemon"), "--duration", str(seconds)]
                            + sum((["--set", o] for o in RELAXED), []),
                            cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)


def figures(proc, folder, seconds):
    """The loop's figures over the window [WARM_S, seconds - 1] of its run, from its log."""
    import numpy as np

    from rig.logs.reader import read_log
    out, err = proc.communicate(timeout=600)
    logs = sorted((folder / "daemon").glob("rig-*.mcap"))
    if proc.returncode != 0 or not logs:
        raise SystemExit(f"the daemon failed: {out[-500:]} {err[-500:]}")
    t = read_log(logs[0]).topic("/rig/loop_timing")
    ts = (np.array(t.times_ns) - t.times_ns[0]) * 1e-9
    keep = (ts >= WARM_S) & (ts <= seconds - 1.0)
    rows = [p for p, k in zip(t.payloads, keep) if k]
    compute = np.array([p["compute_s"] for p in rows])
    late = np.array([p["lateness_s"] for p in rows])
    skipped = rows[-1]["overruns"] - rows[0]["overruns"]
    return {"cycles": len(rows), "skipped": skipped,
            "lateness_p99_us": round(1e6 * float(np.percentile(late, 99)), 1),
            "compute_p99_us": round(1e6 * float(np.percentile(compute, 99)), 1)}


def station_file(folder):
    from rig.station.users import add_user
    add_user(folder / "users.toml", "bench", "viewer", PASSWORD)
    path = folder / "station.toml"
    path.write_text('[web]\nusers = "users.toml"\nport = 0\n[[benches]]\nname = "cc"\n'
                    'control_dir = "daemon"\nplans = ["closed_centre_ehps/conformity"]\n'
                    'sim = true\n')
    return path


def watch(url, seconds):
    """A headless browser on the bench page, logged in, for `seconds`; how many live
    updates it drew (the points its plots got)."""
    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service
    from selenium.webdriver.common.by import By
    from selenium.webdriver.common.keys import Keys
    o = webdriver.ChromeOptions()
    for a in ("--headless=new", "--no-sandbox", "--disable-gpu", "--no-first-run",
              "--disable-background-networking", "--disable-component-update",
              "--disable-sync", "--disable-dev-shm-usage", "--window-size=1400,1000"):
        o.add_argument(a)
    o.binary_location = shutil.which("chromium")
    d = webdriver.Chrome(options=o, service=Service(shutil.which("chromedriver")))
    try:
        d.get(url + "/login")
        d.find_element(By.ID, "user").send_keys("bench")
        d.find_element(By.ID, "password").send_keys(PASSWORD, Keys.ENTER)
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            time.sleep(0.5)                 # a person looking: the page lives on its own
        return d.execute_script("return document.querySelectorAll('.plot canvas').length")
    finally:
        d.quit()


CONDITIONS = ("alone", "station polling", "station + browser")


def round_(seconds, condition):
    folder = Path(tempfile.mkdtemp(prefix="rig-station-load-"))
    try:
        proc = daemon(folder, seconds)
        proc.stdout.readline()                          # up: its log and socket
        if condition == "alone":
            return figures(proc, folder, seconds)
        st = subprocess.Popen(RIG + ["station", "--station-file", str(station_file(folder))],
                              cwd=folder, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                              text=True)
        try:
            url = st.stdout.readline().split()[3].rstrip("/")
            plots = watch(url, seconds - 2.0) if condition == "station + browser" else None
            out = figures(proc, folder, seconds)
            if plots is not None:
                out["plots"] = plots
            return out
        finally:
            st.terminate()
            st.communicate(timeout=60)
    finally:
        shutil.rmtree(folder, ignore_errors=True)


def inside(a):
    plant = subprocess.Popen(RIG + ["plant", "--config", str(BENCH), *BUS, "--duration",
                                    str(a.rounds * len(CONDITIONS) * (a.seconds + 20) + 60)]
                             + sum((["--set", o] for o in RELAXED), []), cwd=ROOT,
                             stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    rows = {c: [] for c in CONDITIONS}
    try:
        for r in range(a.rounds):
            for c in CONDITIONS:
                f = round_(a.seconds, c)
                rows[c].append(f)
                print(f"round {r + 1}: {c:<18} {f}", flush=True)
    finally:
        plant.terminate()
        plant.wait()
    print(f"\nmedians over {a.rounds} rounds, a window of {a.seconds - WARM_S - 1:g} s of "
          f"each {a.seconds:g} s run (rig run with [realtime] against rig plant, 1 kHz, "
          f"{os.cpu_count()} CPUs):")
    print(f"{'':<20}{'skipped':>9}{'skipped %':>11}{'lateness p99 us':>17}"
          f"{'compute p99 us':>16}{'ratio p99 late':>16}{'ratio p99 compute':>19}")
    med = {c: {k: statistics.median(x[k] for x in rows[c])
               for k in ("cycles", "skipped", "lateness_p99_us", "compute_p99_us")}
           for c in CONDITIONS}
    base = med["alone"]
    for c in CONDITIONS:
        m = med[c]
        pct = 100.0 * m["skipped"] / (m["cycles"] + m["skipped"])
        print(f"{c:<20}{m['skipped']:>9g}{pct:>11.3f}{m['lateness_p99_us']:>17g}"
              f"{m['compute_p99_us']:>16g}{m['lateness_p99_us'] / base['lateness_p99_us']:>16.2f}"
              f"{m['compute_p99_us'] / base['compute_p99_us']:>19.2f}")


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seconds", type=float, default=25.0)
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--inside", action="store_true", help=argparse.SUPPRESS)
    a = ap.parse_args()
    if a.seconds < WARM_S + 5:
        raise SystemExit(f"--seconds: at least {WARM_S + 5:g} (the first {WARM_S:g} s are "
                         f"left out)")
    if a.inside:
        return inside(a)
    if not (shutil.which("chromium") and shutil.which("chromedriver")):
        raise SystemExit("needs Debian's chromium and chromium-driver")
    from benchmarks.sim_daemon import reexec_in_network_namespace
    code = reexec_in_network_namespace(Path(__file__).resolve(),
                                       ["--seconds", str(a.seconds), "--rounds", str(a.rounds)])
    if code is None:
        raise SystemExit("no network namespace can be made here (unshare -n): the daemon "
                         "needs one for the plant process")
    sys.exit(code)


if __name__ == "__main__":
    main()
