"""What it costs to open long logs: wall time and peak memory of each reader's job, against
the log's length, in one run.

    .venv/bin/python benchmarks/long_logs.py [--minutes 1 10 60] [--encodings cdr json]
                                             [--work DIR] [--json]

Makes (or, with --work, reuses) lockstep replays of the closed-centre default scenario
(the paper's sine) of each length in each encoding, then runs each job as its own process,
as a user would, and reads its wall time and peak RSS (the child's rusage):

- `inspect`: `rig inspect LOG --json`, the summary;
- `plot`: `rig inspect LOG --plot sensors.load_pressure_bar` (one signal, decimated);
- `csv`: `rig inspect LOG --csv sensors -o FILE` (one topic, every row);
- `parquet`: `rig export LOG FILE.parquet` (every topic);
- `oscillation`: `rig inspect LOG --oscillation sensors.load_pressure_bar --json` (an
  analysis that needs the whole signal at once: 8 bytes a sample in memory);
- `signal`: one field of /rig/sensors read into an array through the indexes;
- `scan`: the damage-tolerant walk over every record of the file with nothing decoded
  (what a file without a summary costs to read at all, and the reference for the goal that
  one signal of a 60-minute log takes under 5 % of a full scan).

Prints a table per encoding (time and RSS per length, the ratio time / log size between
the shortest and longest, and a day extrapolated from the longest by its size), the
signal / scan ratio, and each log's size beside its Parquet export's. No pass/fail: the
times are as noisy as the machine; the memory is not.
"""
import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PY = sys.executable
RIG = [PY, "-m", "rig.cli"]
SIGNAL = "sensors.load_pressure_bar"

JOBS = {
    "inspect": lambda log, out: RIG + ["inspect", str(log), "--json"],
    "plot": lambda log, out: RIG + ["inspect", str(log), "--plot", SIGNAL, "-o",
                                    str(out / "plot.png")],
    "csv": lambda log, out: RIG + ["inspect", str(log), "--csv", "sensors", "-o",
                                   str(out / "sensors.csv")],
    "parquet": lambda log, out: RIG + ["export", str(log), str(out / "run.parquet"),
                                       "--no-progress"],
    "oscillation": lambda log, out: RIG + ["inspect", str(log), "--oscillation", SIGNAL,
                                           "--json"],
    "signal": lambda log, out: [PY, "-c", "import sys; from rig.logs.columns import open_log; "
                                          "b = open_log(sys.argv[1]).read('/rig/sensors', "
                                          "('load_pressure_pa',)); print(len(b))", str(log)],
    "scan": lambda log, out: [PY, "-c", "import sys; from rig.logs.reader import read_log; "
                                        "print(read_log(sys.argv[1], decode=set())"
                                        ".message_count)", str(log)],
}


def make_log(path, minutes, encoding):
    """A lockstep replay of `minutes` of the default scenario (progress on stderr)."""
    if path.exists():
        return
    print(f"  replaying {minutes} min ({encoding}) ...", file=sys.stderr, flush=True)
    tmp = path.with_name(path.stem + ".partial.mcap")
    subprocess.run(RIG + ["replay", "closed_centre_ehps", "--out", str(tmp), "--no-progress",
                          "--set", f"scenario.duration_s={60 * minutes}",
                          "--set", f'log.encoding="{encoding}"'], cwd=ROOT, check=True,
                   stdout=subprocess.DEVNULL)
    os.replace(tmp, path)


def measure(argv):
    """(wall s, peak RSS MB) of a child process; its failure raises with its stderr."""
    t0 = time.perf_counter()
    p = subprocess.Popen(argv, cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                         env={**os.environ, "MPLBACKEND": "Agg"})
    _, status, usage = os.wait4(p.pid, 0)
    wall = time.perf_counter() - t0
    err = p.stderr.read().decode()
    p.stderr.close()
    p.returncode = os.waitstatus_to_exitcode(status)
    if p.returncode != 0:
        raise RuntimeError(f"{' '.join(argv[:6])}: exit {p.returncode}: {err.strip()}")
    return wall, usage.ru_maxrss / 1024.0


def run(minutes, encodings, work):
    rows = []
    for enc in encodings:
        for m in minutes:
            log = work / f"{enc}-{m}min.mcap"
            make_log(log, m, enc)
            out = work / f"out-{enc}-{m}"
            shutil.rmtree(out, ignore_errors=True)
            out.mkdir()
            row = {"encoding": enc, "minutes": m, "log_bytes": log.stat().st_size, "jobs": {}}
            for name, argv in JOBS.items():
                print(f"  {enc} {m} min: {name} ...", file=sys.stderr, flush=True)
                wall, rss = measure(argv(log, out))
                row["jobs"][name] = {"wall_s": round(wall, 3), "peak_rss_mb": round(rss, 1)}
            row["parquet_bytes"] = sum(f.stat().st_size for f in (out / "run.parquet").iterdir())
            shutil.rmtree(out, ignore_errors=True)
            rows.append(row)
    return rows


def report(rows):
    for enc in dict.fromkeys(r["encoding"] for r in rows):
        mine = [r for r in rows if r["encoding"] == enc]
        first, last = mine[0], mine[-1]
        print(f"\n{enc.upper()} logs: " + ", ".join(
            f"{r['minutes']} min {r['log_bytes'] / 1e6:.0f} MB (Parquet "
            f"{r['parquet_bytes'] / 1e6:.0f} MB, {r['parquet_bytes'] / r['log_bytes']:.2f})"
            for r in mine))
        head = "".join(f"{str(r['minutes']) + ' min':>18}" for r in mine)
        print(f"  {'job':<12}{head}   time/size {first['minutes']}->{last['minutes']} min"
              f"   a day (by size)")
        day = 24 * 60 / last["minutes"]
        for job in JOBS:
            cells = "".join(f"{r['jobs'][job]['wall_s']:8.2f} s {r['jobs'][job]['peak_rss_mb']:5.0f} MB"
                            for r in mine)
            per = [r["jobs"][job]["wall_s"] / r["log_bytes"] for r in (first, last)]
            print(f"  {job:<12}{cells}   {per[1] / per[0]:9.2f}x"
                  f"   {last['jobs'][job]['wall_s'] * day / 60:8.1f} min")
        ratio = last["jobs"]["signal"]["wall_s"] / last["jobs"]["scan"]["wall_s"]
        print(f"  one signal of the {last['minutes']}-min log: {100 * ratio:.1f} % of the "
              f"time of a full scan ({last['jobs']['signal']['wall_s']:.2f} s against "
              f"{last['jobs']['scan']['wall_s']:.2f} s)")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--minutes", type=int, nargs="+", default=[1, 10, 60])
    ap.add_argument("--encodings", nargs="+", choices=("cdr", "json"), default=["cdr", "json"])
    ap.add_argument("--work", type=Path, help="keep the logs here (reused by the next run)")
    ap.add_argument("--json", action="store_true", help="the figures as JSON")
    args = ap.parse_args(argv)
    if any(m <= 0 for m in args.minutes):
        ap.error("--minutes: whole minutes above 0")
    minutes = sorted(set(args.minutes))
    if args.work:
        args.work.mkdir(parents=True, exist_ok=True)
        rows = run(minutes, args.encodings, args.work)
    else:
        with tempfile.TemporaryDirectory() as tmp:
            rows = run(minutes, args.encodings, Path(tmp))
    if args.json:
        print(json.dumps(rows, indent=2))
    else:
        report(rows)


if __name__ == "__main__":
    main()
