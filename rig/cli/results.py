"""`rig results`: the lab's results store (rig.results): list, show, yield, trend, export,
import.
"""
import argparse
import datetime
import re
import sys

from rig.cli.args import print_json, whole_number
from rig.errors import RigInputError, one_line

VERDICTS = ("pass", "fail", "error", "aborted")


# rig.results.store (and its database drivers) is imported by the commands that use it,
# not by every `rig` command's start (a replay's among them)
def _jsonable(obj):
    from rig.results.store import jsonable
    return jsonable(obj)


def iso(when):
    from rig.results.store import iso as store_iso
    return store_iso(when)


def utc_time(text):
    """An argparse type: a UTC time or day (2026-12-01, 2026-12-01T08:00, with a zone or
    taken as UTC), or a time back from now (7d, 12h, 30m), as a naive UTC datetime."""
    m = re.fullmatch(r"(\d{1,5})([dhm])", text or "")
    if m:
        n, what = int(m.group(1)), m.group(2)
        delta = {"d": datetime.timedelta(days=n), "h": datetime.timedelta(hours=n),
                 "m": datetime.timedelta(minutes=n)}[what]
        return datetime.datetime.now(datetime.UTC).replace(tzinfo=None) - delta
    try:
        t = datetime.datetime.fromisoformat(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a UTC time (2026-12-01, "
                                         f"2026-12-01T08:00Z) or a time back (7d, 12h)") \
            from None
    if t.tzinfo is not None:
        t = t.astimezone(datetime.UTC).replace(tzinfo=None)
    return t


utc_time.__name__ = "time"




def _printed_plainly(args, rows, none, store):
    """--json, or the line of no rows: True when that was all there is to print."""
    if args.json:
        print_json([_jsonable(r) for r in rows])
        return True
    if not rows:
        print(f"{none} in {store.where}")
        return True
    return False


def open_store(args, create=True):
    from rig.config.station import read_station, results_url
    from rig.results.store import ResultsStore
    url, source = results_url(read_station(args.station_file), args.results)
    return ResultsStore.open(url, source, create=create)


def plan_name(spec):
    """--plan as a plan's name: its file's `name` where it names a plan file (ARTICLE/NAME
    as `rig test` takes it, or a path to one), else the name itself."""
    if spec is None:
        return None
    from rig.config.articles import resolve_plan
    from rig.config.files import read_toml
    try:
        path = resolve_plan(spec, "--plan")
    except RigInputError:
        return spec
    if not (path.suffix == ".toml" and path.is_file()):
        return spec
    name = read_toml(path, "--plan").get("name")
    if not isinstance(name, str):
        raise RigInputError("--plan", f"{path}: has no name")
    return name


def _filters(args):
    from rig.results.store import Filters
    if args.since and args.until and args.until <= args.since:
        raise RigInputError("--until", "is not after --since")
    return Filters(mode=None if args.mode == "all" else args.mode,
                   dut=getattr(args, "dut", None), plan=plan_name(args.plan),
                   station=args.station,
                   verdict=getattr(args, "verdict", None), since=args.since,
                   until=args.until)


def cmd_list(args):
    with open_store(args, create=False) as store:
        rows = store.runs(_filters(args), limit=args.limit + 1)
    more = len(rows) > args.limit
    rows = rows[:args.limit]
    if _printed_plainly(args, rows, "no runs match", store):
        return 0
    print(f"{'start (UTC)':<20} {'run':<8}  {'unit':<16} {'plan':<40} {'station':<12} "
          f"{'mode':<5} {'verdict':<8} attempt  notes")
    for r in rows:
        note = ("deviation " if r["deviation"] else "") + \
            (f"rework: {r['rework']}" if r["rework"] else "")
        print(one_line(f"{r['start_utc']:%Y-%m-%d %H:%M:%S}  {r['run_id'][:8]}  "
                       f"{r['dut']:<16} {r['plan_name'][:40]:<40} {r['station'][:12]:<12} "
                       f"{r['mode']:<5} {r['verdict'].upper():<8} {r['attempt']:<7} {note}"))
    if more:
        print(f"(the newest {args.limit}; --limit N for more)")
    return 0


def cmd_show(args):
    with open_store(args, create=False) as store:
        run = store.run(store.find(args.run))
    if args.json:
        print_json(_jsonable(run))
        return 0
    print(one_line(f"run {run['run_id']}: unit {run['dut']}, plan {run['plan_name']} "
                   f"({run['plan_sha256'][:12]}), {run['mode']}"))
    print(one_line(f"  {iso(run['start_utc'])} to {iso(run['end_utc'])} on station "
                   f"{run['station']}, operator {run['operator']}, "
                   f"ehps-rig {run['software_version']}"
                   + (f" ({run['software_commit'][:10]}{', dirty' if run['software_dirty'] else ''})"
                      if run['software_commit'] else "")))
    print(f"  verdict {run['verdict'].upper()}"
          + (one_line(f" with deviation: {run['deviation']}") if run["deviation"] else ""))
    if run["rework"]:
        print(one_line(f"  rework: {run['rework']}"))
    for s in run["steps"]:
        said = [s["reason"]] if s["reason"] else []
        if s["cycles"] is not None:
            said.append(f"loop: {s['cycles']} cycles, {s['skipped']} deadlines skipped, "
                        f"{s['lost_frames']} frames lost")
        print(one_line(f"  {s['step'] + 1:2d}. {s['name']:<40} {s['outcome'].upper():<8} "
                       + "; ".join(said)))
        for m in s["measures"]:
            v = m["value"] if m["value"] is not None else m["value_text"]
            shown = f"{v:.6g}" if isinstance(v, float) else str(v)
            print(one_line(f"        {m['name']:<44} {shown:>12} {m['unit'] or '':<4} "
                           f"{m['limit_text']:<16} {m['outcome'].upper()}"))
    print(f"  folder {run['folder']}")
    if len(run["history"]) > 1:
        print(f"  unit {run['dut']}'s runs:")
        for h in run["history"]:
            here = "  <- this run" if h["run_id"] == run["run_id"] else ""
            print(one_line(f"    {h['start_utc']:%Y-%m-%d %H:%M}  {h['run_id'][:8]}  "
                           f"{h['plan_name'][:40]:<40} {h['station'][:12]:<12} "
                           f"{h['verdict'].upper():<8}"
                           + (f" rework: {h['rework']}" if h["rework"] else "") + here))
    return 0


def _percent(x):
    return "   n/a" if x is None else f"{100.0 * x:5.1f}%"


def cmd_yield(args):
    from rig.results.stats import yields
    from rig.results.store import Filters
    if args.since and args.until and args.until <= args.since:
        raise RigInputError("--until", "is not after --since")
    with open_store(args, create=False) as store:
        rows = store.yield_rows(Filters(plan=plan_name(args.plan),
                                        mode=None if args.mode == "all" else args.mode))
    groups = yields(rows, station=args.station, since=args.since, until=args.until)
    if args.json:
        print_json(groups)
        return 0
    if not groups:
        print(f"no units match in {store.where}")
        return 0
    print(f"{'day (UTC)':<10}  {'plan':<40} {'station':<12} {'mode':<5} {'units':>6} "
          f"{'first pass':>11} {'final':>7} {'first run':>10} {'retested':>8}")
    for g in groups:
        print(one_line(f"{g['day']:<10}  {g['plan'][:40]:<40} {g['station'][:12]:<12} "
                       f"{g['mode']:<5} {g['units']:6d} {_percent(g['first_pass_yield']):>11} "
                       f"{_percent(g['final_yield']):>7} {_percent(g['first_run_yield']):>10} "
                       f"{g['retested']:8d}"
                       + (f"  ({g['not_judged']} units not judged: error or aborted only)"
                          if g["not_judged"] else "")
                       + (f"  ({g['runs_not_judged']} runs not judged)"
                          if g["runs_not_judged"] else "")
                       + (f"  ({g['with_deviation']} with deviation)"
                          if g["with_deviation"] else "")))
    return 0


def _fmt(v, spec=".4g"):
    return "n/a" if v is None else format(v, spec)


def cmd_trend(args):
    from rig.results.stats import trend
    with open_store(args, create=False) as store:
        rows = store.trend_rows(args.measure, _filters(args), step=args.step)
        names = store.measurement_names() if not rows else []
    if not rows:
        import difflib
        near = difflib.get_close_matches(args.measure, names, n=3, cutoff=0.4) or names[:3]
        raise RigInputError(args.measure, "no judged value of this measurement in the runs "
                                          "asked for" + (f" (did you mean "
                                          f"{', '.join(near)}?)" if near else ""))
    if all(r["value"] is None for r in rows) and any(r["value_text"] for r in rows):
        raise RigInputError(args.measure, "a text measurement: it has no trend")
    tr = trend(rows, args.per_unit)
    unit = next((r["unit"] for r in rows if r["unit"]), None)
    if args.png:
        from rig.outputs import save_figure
        from rig.results.plots import trend_figure
        save_figure(trend_figure(tr, args.measure, unit), args.png, "--png", dpi=110)
    if args.json:
        print_json(_jsonable(dict(tr, measure=args.measure, unit=unit)))
        return 0
    print(one_line(f"{args.measure} ({unit or 'no unit'}): {tr['n']} values, mean "
                   f"{_fmt(tr['mean'])}, sigma {_fmt(tr['sigma'])}"
                   + (f"; {tr['missing']} runs without a value" if tr["missing"] else "")))
    for s in tr["segments"]:
        lo, hi = s["lo"], s["hi"]
        print(f"  runs {s['first'] + 1}-{s['last'] + 1}: limits [{_fmt(lo)}, {_fmt(hi)}], "
              f"n {s['n']}, mean {_fmt(s['mean'])}, sigma {_fmt(s['sigma'])}, "
              f"Cpk {_fmt(s['cpk'], '.3f')}, Ppk {_fmt(s['ppk'], '.3f')}"
              + (" (no spread: every value the same)" if s["sigma"] == 0.0 else
                 " (under 25 values: a rough estimate)" if s["few"] and s["ppk"] is not None
                 else ""))
    if args.png:
        print(f"wrote {args.png}")
    return 0


def _cell(v):
    """A CSV cell a spreadsheet shows as text: free text that starts as a formula would
    (=, +, -, @) gets a leading apostrophe (an operator's name is no formula to run)."""
    if isinstance(v, str) and v[:1] in ("=", "+", "-", "@", "\t", "\r"):
        return "'" + v
    return v


EXPORT_COLUMNS = ("run_id", "start_utc", "end_utc", "dut", "plan_name", "plan_sha256",
                  "station", "operator", "mode", "verdict", "deviation", "rework", "step",
                  "step_outcome", "measurement", "value", "value_text", "unit", "limit_lo",
                  "limit_hi", "limit_equals", "measurement_outcome")


def cmd_export(args):
    import csv

    from rig.outputs import check_output_path, write_text_output
    from rig.strict_json import dumps
    suffix = str(args.out).lower().rsplit(".", 1)[-1] if "." in str(args.out) else ""
    if args.format is None and suffix not in ("csv", "json"):
        raise RigInputError("--out", f"{args.out}: .csv or .json, or --format csv|json")
    fmt = args.format or suffix
    check_output_path(args.out, "--out")
    with open_store(args, create=False) as store:
        rows = [_jsonable(r) for r in store.export_rows(_filters(args))]

    def write(fh):
        if fmt == "json":
            fh.write(dumps(rows, indent=1) + "\n")
        else:
            w = csv.DictWriter(fh, EXPORT_COLUMNS, lineterminator="\n")
            w.writeheader()
            w.writerows({k: _cell(v) for k, v in r.items()} for r in rows)
    write_text_output(args.out, "--out", write)
    print(f"wrote {args.out}: {len(rows)} rows ({fmt})")
    return 0


def cmd_import(args):
    from pathlib import Path

    from rig.config.station import read_station
    from rig.results.record_in import read_run_folder
    from rig.results.store import read_sweep_folder
    from rig.studies.sweep_results import IDENTITY
    # every folder is read and checked before anything is written: one bad folder is
    # refused with nothing imported
    station = args.station or read_station(args.station_file).name
    if station is None:
        from rig.bench.plan import default_station
        station = default_station()
    checked, sweeps, bad = [], [], []
    for d in args.folders:
        try:
            if (Path(d) / IDENTITY).is_file():        # a sweep's folder (rig sweep)
                sweeps.append((Path(d).absolute(), read_sweep_folder(d, station)))
            else:
                checked.append((Path(d).absolute(), read_run_folder(d)))
        except RigInputError as exc:
            bad.append(exc)
    for refused in bad:
        print(one_line(f"rig: {refused}"), file=sys.stderr)
    if bad:
        print(one_line(f"rig results import: {len(bad)} of {len(args.folders)} folders "
                       f"refused: nothing imported"), file=sys.stderr)
        return 2
    with open_store(args) as store:
        # one transaction: every folder or none (a changed record refuses them all)
        news, sweep_rows = store.add_records(
            [(rec, sha, arts, folder, str(folder / "record.json"))
             for folder, (rec, sha, arts) in checked], [s for _, s in sweeps])
        if not args.quiet:
            for (folder, (rec, _, _)), new in zip(checked, news):
                print(one_line(f"{'added' if new else 'in the store already'}: "
                               f"{rec.run_id[:8]} unit {rec.dut}, {rec.plan.name}, "
                               f"{rec.verdict.upper()} ({folder})"))
        for (folder, s), n in zip(sweeps, sweep_rows):
            print(one_line(f"sweep {s[0]['name']} ({s[0]['sweep_id'][:8]}): {n} of "
                           f"{len(s[1])} runs added ({folder})"))
        print(one_line(f"rig results import: {sum(news)} added, {len(news) - sum(news)} in "
                       f"the store already; {store.where}"))
    return 0


def cmd_sweeps(args):
    with open_store(args, create=False) as store:
        if args.sweep is None:
            rows = store.sweeps()
        else:
            sweep_id = next((x["sweep_id"] for x in store.sweeps()
                             if x["sweep_id"].startswith(args.sweep.lower())), None)
            if sweep_id is None:
                raise RigInputError(args.sweep, f"no such sweep in {store.where}")
            rows = store.sweep_rows(sweep_id)
    if _printed_plainly(args, rows, "no sweeps", store):
        return 0
    if args.sweep is None:
        for r in rows:
            n = r["runs"]
            print(one_line(f"{r['start_utc']:%Y-%m-%d %H:%M}  {r['sweep_id'][:8]}  "
                           f"{r['name']:<24} {r['station'][:12]:<12} {n['passed']} passed, "
                           f"{n['failed']} failed, {n['error']} errors  {r['folder']}"))
        return 0
    for r in rows:
        ms = ", ".join(f"{k} {v['value']:.4g}" if isinstance(v["value"], float)
                       else f"{k} {v['value']}" for k, v in r["measures"].items())
        what = r["case"] if r["case"] not in ("", "-") else r["grid"]
        print(one_line(f"{r['run_index']:4d} {r['status']:<7} {what}  {ms}"))
    return 0


def add_store_args(p):
    p.add_argument("--results", metavar="URL",
                   help="the results store: sqlite:///PATH, a file path, or "
                        "postgresql://USER@HOST/DATABASE (default: the station file's "
                        "[results] url, else the user's own SQLite store)")
    p.add_argument("--station-file", metavar="FILE",
                   help="the station's file ([station] name, [results] url; default "
                        "$RIG_STATION_FILE)")


def _filter_args(p, verdict=True, dut=True):
    if dut:
        p.add_argument("--dut", help="one unit's serial")
    p.add_argument("--plan", help="a plan: ARTICLE/NAME or its file, as rig test takes it, "
                                  "or its name (its file's `name`)")
    p.add_argument("--station", help="one station")
    p.add_argument("--since", type=utc_time, help="runs that started at or after this UTC "
                                                  "time or day, or this long ago (7d, 12h)")
    p.add_argument("--until", type=utc_time, help="runs that started before this")
    if verdict:
        p.add_argument("--verdict", choices=VERDICTS)
    p.add_argument("--mode", choices=("bench", "sim", "all"), default="all",
                   help="runs on the bench or on the simulated plant (default: all; yield "
                        "counts them apart)")


def add_parsers(sub):
    from rig.cli.args import RigArgumentParser
    top = sub.add_parser("results", help="the results store: every test run's record as "
                                         "rows (list, show, yield, trend, export, import)")
    rs = top.add_subparsers(dest="results_command", required=True,
                            parser_class=RigArgumentParser)
    p = rs.add_parser("list", help="runs, newest first")
    _filter_args(p)
    p.add_argument("--limit", type=whole_number("whole number", 1, 10_000_000), default=50)
    p.add_argument("--json", action="store_true")
    add_store_args(p)
    p.set_defaults(func=cmd_list)
    p = rs.add_parser("show", help="one run: steps, measurements, files, its unit's runs")
    p.add_argument("run", metavar="RUN", help="the run's UUID or its first 8+ characters")
    p.add_argument("--json", action="store_true")
    add_store_args(p)
    p.set_defaults(func=cmd_show)
    p = rs.add_parser("yield", help="first-pass and final yield per plan, station and day")
    _filter_args(p, verdict=False, dut=False)
    p.add_argument("--json", action="store_true")
    add_store_args(p)
    p.set_defaults(func=cmd_yield)
    p = rs.add_parser("trend", help="a measurement over the runs, against its limits: "
                                    "mean, sigma, Cpk, Ppk")
    p.add_argument("measure", metavar="MEASURE", help="the measurement's name in the record")
    _filter_args(p, verdict=False)
    p.add_argument("--step", help="only the measurement of this step (by name)")
    p.add_argument("--per-unit", choices=("first", "last"),
                   help="one value per unit: its first test, or its last (after any retest); "
                        "default: every run's")
    p.add_argument("--png", metavar="FILE", help="the trend's figure")
    p.add_argument("--json", action="store_true")
    add_store_args(p)
    p.set_defaults(func=cmd_trend)
    p = rs.add_parser("export", help="one row per measurement, as CSV or JSON")
    _filter_args(p)
    p.add_argument("--out", "-o", required=True, metavar="FILE")
    p.add_argument("--format", choices=("csv", "json"),
                   help="default: from the file's suffix (.csv, .json)")
    add_store_args(p)
    p.set_defaults(func=cmd_export)
    p = rs.add_parser("sweeps", help="the sweeps in the store, or one sweep's runs")
    p.add_argument("sweep", nargs="?", metavar="SWEEP", help="a sweep's UUID or its start")
    p.add_argument("--json", action="store_true")
    add_store_args(p)
    p.set_defaults(func=cmd_sweeps)
    p = rs.add_parser("import", help="add test runs' and sweeps' folders (what the store "
                                     "has is left as it is)")
    p.add_argument("folders", nargs="+", metavar="DIR")
    p.add_argument("--station", help="the station of a sweep's rows (default: the station "
                                     "file's, else the host name)")
    p.add_argument("--quiet", "-q", action="store_true", help="only the summary line")
    add_store_args(p)
    p.set_defaults(func=cmd_import)
