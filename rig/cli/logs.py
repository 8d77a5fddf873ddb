"""The log commands: `rig inspect`, `rig export`.
"""
import sys
from pathlib import Path

from rig.cli.args import SCHEDULER, WORKERS, format_ms, number, print_json, progress_wanted
from rig.errors import RigInputError


def cmd_inspect(args):
    from rig.cli.args import with_project
    from rig.logs import inspect as ins
    with_project()                  # a log of the working directory's own article
    from rig.outputs import check_output_path
    detailed = args.csv or args.plot or args.oscillation or args.step or args.boost_curve \
        or args.compare
    if args.output and not (args.csv or args.plot):
        raise RigInputError("-o", "goes with --csv or --plot")
    plot_out = None
    if args.plot:
        plot_out = check_output_path(args.output or ("compare.png" if args.compare
                                                     else "plot.png"), "-o")
    elif args.csv and args.output:
        check_output_path(args.output, "-o")
    if args.boost_curve:
        check_output_path(args.boost_curve, "--boost-curve")
    if Path(args.log).is_dir():
        if detailed:
            raise RigInputError(args.log, "a folder of logs is summarised; analyses take one log")
        from rig.studies.sweep import inspect_folder
        rows = inspect_folder(args.log, scheduler=args.scheduler, workers=args.workers)
        if args.json:
            print_json(rows)
        else:
            # the log's path within the folder, whole: the column as wide as the longest
            names = [str(Path(r["file"]).relative_to(args.log)) if Path(r["file"]).is_relative_to(
                args.log) else r["file"] for r in rows]
            wn = max([3] + [len(n) for n in names])
            print(f"{'log':<{wn}} {'finished':>8} {'duration/s':>10} {'messages':>9} "
                  f"{'faults':>6}  final state / problem")
            for name, r in zip(names, rows):
                print(f"{name:<{wn}} {str(r.get('finished', '-')):>8} "
                      f"{r.get('duration_s', 0):10.3f} {r.get('messages', 0):9d} "
                      f"{r.get('faults', 0):6d}  {r.get('final', r.get('problem', ''))}")
        return 0
    log = ins.load_for(args.log, bool(detailed))
    try:
        return _inspect_one(args, log, plot_out, detailed)
    finally:          # what a read found damaged (a chunk is checked when it is read)
        _warn_damage(log)


def _inspect_one(args, log, plot_out, detailed):
    from rig.logs import inspect as ins
    from rig.outputs import write_text_output
    lo = ins.time_arg(log, args.time_from, "--from")
    hi = ins.time_arg(log, args.time_to, "--to")
    if lo is not None and hi is not None and hi < lo:
        raise RigInputError("--to", f"{args.time_to} is before --from {args.time_from}")
    if args.topics and detailed:
        raise RigInputError("--topics", "chooses the summary's topics; --csv and --plot "
                                        "name their own")
    if args.compare and (lo is not None or hi is not None):
        raise RigInputError("--compare", "compares whole runs; --from / --to go without it")
    if args.compare:
        other = ins.load_for(args.compare, everything=True)
        if args.plot:
            ins.plot_compare(log, other, args.plot, plot_out)
            print(f"plot written to {plot_out}")
        elif args.json:
            print_json(ins.compare_table(log, other))
        else:
            ins.compare(log, other)
        _warn_damage(other)
        return 0
    if args.oscillation:
        rep = ins.oscillation_report(log, args.oscillation, args.threshold, lo, hi)
        if args.json:
            print_json(rep)
            return 0
        print(f"{rep['signal']}: oscillation episodes (envelope RMS above {rep['threshold']:.4g}"
              f"; high-pass 15 Hz, 0.1 s windows): {len(rep['events'])}")
        for e in rep["events"]:
            print(f"  {e['onset_s']:8.3f} - {e['end_s']:8.3f} s  {e['frequency_hz']:6.1f} Hz  "
                  f"amplitude {e['amplitude']:.4g}  envelope {e['envelope_rms']:.4g} "
                  f"[{rep['label']}]")
        return 0
    if args.step:
        rep = ins.step_report(log, args.step, args.step_start, lo, hi)
        if args.json:
            print_json(rep)
            return 0
        print(f"{rep['signal']} [{rep['label']}]: step at {rep['step_start_s']:.3f} s from "
              f"{rep['initial']:.4g} to {rep['final']:.4g}: rise time (10-90 %) "
              f"{format_ms(rep['rise_time_s'])}, overshoot {rep['overshoot_percent']:.1f} %, "
              f"settling (2 %) {format_ms(rep['settling_time_s'])}")
        return 0
    if args.boost_curve:
        ins.article_plot(log, "boost-curve", args.boost_curve)
        print(f"boost-curve plot written to {args.boost_curve}")
        return 0
    if args.csv:
        topic = log.topic(args.csv)          # refused here, before any output is opened
        if args.output:
            write_text_output(args.output, "-o",
                              lambda fh: ins.write_csv(log, topic.topic, fh, lo, hi))
        else:
            ins.write_csv(log, topic.topic, sys.stdout, lo, hi)
        return 0
    if args.plot:
        ins.plot(log, args.plot, plot_out, start_ns=lo, end_ns=hi)
        print(f"plot written to {plot_out}")
        return 0
    summary = ins.summarize(log, lo, hi, args.topics)
    if args.json:
        print_json(summary)
    else:
        ins.print_summary(summary)
    return 0


def _warn_damage(log):
    for d in log.damage:
        if "missing" in d:
            print(f"rig: {log.path}: warning: {d['problem']}", file=sys.stderr)
            continue
        print(f"rig: {log.path}: warning: {d['problem']} at byte {d['offset']}; {d['bytes']} "
              f"bytes skipped", file=sys.stderr)


def cmd_export(args):
    from rig.logs.export import export
    summary = export(args.log, args.out, topics=args.topics or (),
                     progress=progress_wanted(args))
    if args.json:
        print_json(summary)
    elif summary["format"] == "parquet":
        print(f"exported {len(summary['files'])} topics ("
              + ", ".join(f"{f['file']} {f['rows']} rows" for f in summary["files"])
              + f") to {summary['path']}, {summary['bytes'] / 1e6:.1f} MB")
    elif "frames" in summary:
        print(f"exported {summary['frames']} CAN frames ({summary['received']} received, "
              f"{summary['sent']} sent) to {summary['path']}")
    else:
        print(f"exported {', '.join(summary['topics'])} to {summary['path']}")
    return 0


def add_parsers(sub):
    """This group's commands, added to the parser's subcommands."""
    p = sub.add_parser("inspect", help="summarise, export or plot a rig MCAP log")
    p.add_argument("log", help="MCAP log, or a folder of logs (one summary row each)")
    p.add_argument("--json", action="store_true",
                   help="summary (or --oscillation / --step figures) as JSON")
    g = p.add_mutually_exclusive_group()
    g.add_argument("--csv", metavar="TOPIC", help="write TOPIC as CSV (stdout or -o)")
    g.add_argument("--plot", nargs="+", metavar="SIGNAL",
                   help="plot TOPIC.FIELD signals, e.g. sensors.load_pressure_bar")
    g.add_argument("--oscillation", metavar="SIGNAL",
                   help="oscillation episodes of a signal: onset, end, frequency, amplitude")
    g.add_argument("--step", metavar="SIGNAL", help="step-response figures of a signal: rise "
                                                    "time, overshoot, settling time")
    g.add_argument("--boost-curve", metavar="PNG", help="plot load pressure against torsion-bar "
                                                        "torque over the configured boost curve")
    p.add_argument("--compare", metavar="B.mcap", help="a second log side by side (with --plot: "
                                                        "overlaid)")
    p.add_argument("--threshold", type=number("threshold", lo=0.0, lo_open=True),
                   help="envelope threshold for --oscillation, in "
                                                   "the signal's display unit (default: 1 %% "
                                                   "of its range)")
    p.add_argument("--step-start", type=number("time", lo=0.0, hi=1.0e7), help="time of the step for --step (default: "
                                                    "detected)")
    p.add_argument("-o", "--output", help="output file for --csv / --plot")
    p.add_argument("--topics", nargs="+", metavar="TOPIC",
                   help="the summary of these topics only (short names: sensors, can/rx)")
    p.add_argument("--from", dest="time_from", metavar="T",
                   help="from this time: seconds from the log's start, or a UTC time "
                        "(2026-12-24T10:15:00Z); summary, --csv, --plot and the analyses")
    p.add_argument("--to", dest="time_to", metavar="T", help="up to this time (as --from)")
    p.add_argument("--scheduler", type=SCHEDULER,
                   help="for a folder of logs: an existing Dask cluster, tcp://HOST:PORT")
    p.add_argument("--workers", type=WORKERS, help="for a folder of logs: local worker processes")
    p.set_defaults(func=cmd_inspect)

    p = sub.add_parser("export", help="a log's CAN frames as BLF, ASC, candump or TRC; decoded "
                                      "signals and raw frames as MF4; topics as CSV")
    p.add_argument("log", help="rig MCAP log")
    p.add_argument("out", help="output file; its suffix picks the format: .blf .asc .log .trc "
                               ".mf4 .csv, or .parquet (a folder: one Parquet file a topic)")
    p.add_argument("--topic", dest="topics", action="append", metavar="TOPIC",
                   help="for .csv: a topic to include (repeatable; default sensors and commands)")
    p.add_argument("--json", action="store_true", help="summary as JSON")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=cmd_export)
