"""The results store's rates, on SQLite and on a throwaway PostgreSQL server: 10,000 runs
added one transaction each (as `rig test` adds its run), then the queries of `rig results`
over them.

    .venv/bin/python benchmarks/results_store.py [--runs 10000] [--repeats 5] [--no-postgresql]

Each run is a record of the conformity plan's shape (4 steps, 6 measurements, 6 files), a
unit of its own (one in ten retested), over 30 days of 4 stations. Prints, per engine:
- add: runs per second, one transaction per run (the record validated beforehand, as
  `rig results import` does before it writes);
- the queries, median of --repeats: a unit's runs (`list --dut`), one run whole (`show`),
  a day of one station (`list --station --since --until`), yield over every run (`yield`:
  the rows and the figures), a measure's trend over every run (`trend`);
- `rig results yield` as a user meets it: the whole process, its start included.
"""
import argparse
import copy
import datetime
import statistics
import subprocess
import sys
import tempfile
import time
import uuid
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

STEP_MEASURES = [
    [],
    [("linear_verdict", "stable", {"equals": "stable"}, "== 'stable'")],
    [("load_pressure_at_torque_bar_2nm_rising", 13.0, {"ref": 13.0, "tol": 3.0}, "13 ± 3"),
     ("load_pressure_at_torque_bar_3nm_rising", 35.0, {"ref": 36.0, "tol": 3.6}, "36 ± 3.6"),
     ("fault_events", 0, {"max": 0.0}, "<= 0")],
    [("oscillation_envelope_bar", 0.3, {"max": 1.0}, "<= 1"),
     ("final_state", "running", {"equals": "running"}, "== 'running'")],
]
KINDS = ["tare", "scenario", "scenario", "scenario"]


def template():
    loop = {"cycles": 2500, "skipped": 0, "skipped_percent": 0.0, "lateness_p99_s": 5e-7,
            "compute_p99_s": 8e-5, "faults_by_kind": {}, "lost_frames": 0}
    steps = []
    for i, (kind, ms) in enumerate(zip(KINDS, STEP_MEASURES)):
        steps.append({"name": f"step {i + 1}", "kind": kind, "outcome": "pass", "reason": "",
                      "start_utc": None, "end_utc": None, "final_state": "running",
                      "log": f"0{i + 1}-step.mcap", "loop": loop,
                      "measures": [{"name": n, "measure": n.split("_bar_")[0] + "_bar"
                                    if "_bar_" in n else n, "value": v, "limit": lim,
                                    "limit_text": t, "outcome": "pass", "reason": None}
                                   for n, v, lim, t in ms]})
    return {"record": "ehps-rig bench test", "plan": {"name": "conformity", "sha256": "a" * 64},
            "mode": "bench", "article": "closed_centre_ehps", "operator": "op",
            "software": {"commit": "b" * 40, "dirty": False, "ehps_rig": "0.3.0"},
            "overrides": [], "deviation": None, "rework": None,
            "artifacts": {s["log"]: {"sha256": "c" * 64, "bytes": 1_000_000} for s in steps}
            | {"calibration.toml": {"sha256": "d" * 64, "bytes": 900}},
            "aborted": False, "openhtf": {"outcome": "PASS"}, "steps": steps, "verdict": "pass"}


def records(n, seed=39):
    import numpy as np
    rng = np.random.default_rng(seed)
    base = template()
    t0 = datetime.datetime(2026, 11, 1, 6, 0, tzinfo=datetime.UTC)
    out = []
    for k in range(n):
        rec = copy.deepcopy(base)
        retest = k % 10 == 9
        rec["run_id"] = str(uuid.UUID(int=int(rng.integers(0, 2**63)) << 64 | k))
        rec["dut"] = f"SN-{k - 1 if retest else k:06d}"
        rec["station"] = f"hil-{k % 4 + 1}"
        start = t0 + datetime.timedelta(seconds=k * 30 * 86400 / n)
        rec["start_utc"] = start.isoformat()
        rec["end_utc"] = (start + datetime.timedelta(seconds=40)).isoformat()
        v = float(13.0 + rng.normal(0.0, 1.2))
        m = rec["steps"][2]["measures"][0]
        m["value"], m["outcome"] = v, "pass" if abs(v - 13.0) <= 3.0 else "fail"
        if m["outcome"] == "fail":
            rec["steps"][2]["outcome"] = rec["verdict"] = "fail"
        out.append(rec)
    return out


def median_s(fn, repeats):
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return statistics.median(times)


def bench(url, recs, repeats):
    from rig.results.record_in import check_record
    from rig.results.stats import trend, yields
    from rig.results.store import Filters, ResultsStore
    store = ResultsStore.open(url, "benchmark")
    checked = [check_record(r, "benchmark") for r in recs]
    arts = [{"path": p, "sha256": a["sha256"], "bytes": a["bytes"]}
            for p, a in recs[0]["artifacts"].items()]
    t = time.perf_counter()
    for i, rec in enumerate(checked):
        store.add_records([(rec, f"{i:064x}", arts, Path("/runs") / rec.run_id, "benchmark")])
        if (i + 1) % 2000 == 0:
            print(f"  ... {i + 1} runs added", file=sys.stderr, flush=True)
    add_s = time.perf_counter() - t
    mid = recs[len(recs) // 2]
    day = datetime.datetime.fromisoformat(mid["start_utc"]).replace(tzinfo=None)
    day = day.replace(hour=0, minute=0, second=0, microsecond=0)
    q = {
        "list --dut": lambda: store.runs(Filters(dut=mid["dut"])),
        "show": lambda: store.run(store.find(mid["run_id"][:8])),
        "list --station, one day": lambda: store.runs(Filters(
            station="hil-2", since=day, until=day + datetime.timedelta(days=1)), limit=0),
        "yield (all runs)": lambda: yields(store.yield_rows()),
        "trend (all runs)": lambda: trend(store.trend_rows(
            "load_pressure_at_torque_bar_2nm_rising")),
    }
    figures = {"runs": store.count(), "add_runs_per_s": len(recs) / add_s,
               "query_ms": {k: 1e3 * median_s(f, repeats) for k, f in q.items()}}
    store.close()
    r_times = []
    for _ in range(repeats):
        t = time.perf_counter()
        r = subprocess.run([sys.executable, "-m", "rig.cli", "results", "yield", "--results",
                            url], cwd=ROOT, capture_output=True, text=True)
        r_times.append(time.perf_counter() - t)
        assert r.returncode == 0, r.stderr
    figures["rig_results_yield_process_s"] = statistics.median(r_times)
    return figures


def show(name, f):
    print(f"{name}: {f['runs']} runs")
    print(f"  add, one transaction a run: {f['add_runs_per_s']:.0f} runs/s")
    for k, v in f["query_ms"].items():
        print(f"  {k:<26} {v:8.1f} ms")
    print(f"  `rig results yield`, whole process: {f['rig_results_yield_process_s']:.2f} s")


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=10_000)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--no-postgresql", action="store_true")
    a = ap.parse_args()
    recs = records(a.runs)
    with tempfile.TemporaryDirectory() as tmp:
        show("SQLite", bench(f"sqlite:///{tmp}/bench.sqlite", recs, a.repeats))
    if not a.no_postgresql:
        from tools.throwaway_postgres import ThrowawayPostgres, postgres_bin
        if postgres_bin() is None:
            print("PostgreSQL: not installed (apt-get install postgresql); left out")
            return
        with ThrowawayPostgres(fsync=True) as pg:      # durable, as a lab's server is
            show("PostgreSQL", bench(pg.url("bench"), recs, a.repeats))


if __name__ == "__main__":
    main()
