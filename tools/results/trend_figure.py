"""The results store page's trend figure (docs/results-trend.png): 120 units of the
conformity plan's shape in a fresh SQLite store, the 2 Nm boost point drifting slowly, its
band tightened after unit 80 (a plan revision: 13 ± 3 bar to 13.5 ± 2 bar), then
`rig results trend --png` as a user runs it.

    .venv/bin/python tools/results/trend_figure.py [--out docs/results-trend.png]
"""
import argparse
import importlib.util
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))
MEASURE = "load_pressure_at_torque_bar_2nm_rising"


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=str(ROOT / "docs" / "results-trend.png"))
    a = ap.parse_args()
    spec = importlib.util.spec_from_file_location("bench_results",
                                                  ROOT / "benchmarks" / "results_store.py")
    bench = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(bench)
    from rig.results.record_in import check_record
    from rig.results.store import ResultsStore
    recs = bench.records(120, seed=5)
    for k, rec in enumerate(recs):
        m = rec["steps"][2]["measures"][0]
        m["value"] = m["value"] * 0.5 + 6.5 + 0.012 * k          # sigma 0.6 bar, a drift
        if k >= 80:
            m["limit"], m["limit_text"] = {"ref": 13.5, "tol": 2.0}, "13.5 ± 2"
        ok = abs(m["value"] - m["limit"]["ref"]) <= m["limit"]["tol"]
        m["outcome"] = "pass" if ok else "fail"
        rec["steps"][2]["outcome"] = rec["verdict"] = "pass" if ok else "fail"
    with tempfile.TemporaryDirectory() as tmp:
        url = f"sqlite:///{tmp}/figure.sqlite"
        with ResultsStore.open(url, "figure") as store:
            store.add_records([(check_record(rec, "figure"), f"{i:064x}", [],
                                Path("/runs") / rec["run_id"], "figure")
                               for i, rec in enumerate(recs)])
        r = subprocess.run([sys.executable, "-m", "rig.cli", "results", "trend", MEASURE,
                            "--png", a.out, "--results", url], cwd=ROOT)
    return r.returncode


if __name__ == "__main__":
    sys.exit(main())
