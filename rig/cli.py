"""The `rig` command line: replay, inspect (and analyze, run, plant as they land).

Bad input (a missing or malformed file, an unknown key, a value out of range, a log that is
not MCAP) ends with one line `rig: SOURCE: problem` on stderr and exit status 2.
"""
import argparse
import json
import sys
import time
from pathlib import Path

from rig.errors import RigInputError

DEFAULT_BENCH = "config/bench.toml"


def _print_json(obj):
    json.dump(obj, sys.stdout, indent=1, default=float)
    sys.stdout.write("\n")


def _add_config_args(p):
    p.add_argument("--bench", default=DEFAULT_BENCH, help="bench setup TOML (default: %(default)s)")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="override a config key, e.g. controller.prefilter=lowpass, "
                        "plant.mechanics.column_friction_nm=0, scenario.duration_s=2")


def cmd_replay(args):
    from rig.config import RigSetup, parse_overrides
    from rig.replay import replay
    setup = RigSetup(args.bench, args.scenario, parse_overrides(args.overrides))
    out = Path(args.out)
    if not out.parent.is_dir():
        raise RigInputError(out, "output folder does not exist")
    t0 = time.perf_counter()
    r = replay(setup, out, progress=not args.no_progress and sys.stderr.isatty())
    wall = time.perf_counter() - t0
    sim = r.cycles * setup.period_s
    lost = sum(r.plant_sent.values()) - sum(r.loop_accepted.values()) - sum(r.loop_rejected.values())
    print(f"replayed {setup.scenario.name}: {sim:g} s simulated in {wall:.2f} s "
          f"({sim / wall:.1f}x real time), {r.cycles} cycles, bus load "
          f"{100 * setup.bus_load:.1f} %, {sum(r.plant_sent.values())} sensor frames "
          f"({sum(r.loop_rejected.values())} rejected, {lost} unaccounted), "
          f"final state {r.final_state}; log {out}")
    return 0


def cmd_inspect(args):
    from tools import log_inspect as ins
    detailed = args.csv or args.plot or args.oscillation or args.step or args.boost_curve \
        or args.compare
    log = ins.load_for(args.log, bool(detailed))
    if args.compare:
        other = ins.load_for(args.compare, everything=True)
        if args.plot:
            out = args.output or "compare.png"
            ins.plot_compare(log, other, args.plot, out)
            print(f"plot written to {out}")
        else:
            ins.compare(log, other)
        return 0
    if args.oscillation:
        rep = ins.oscillation_report(log, args.oscillation, args.threshold)
        if args.json:
            _print_json(rep)
            return 0
        print(f"{rep['signal']}: oscillation episodes (envelope RMS above {rep['threshold']:.4g}"
              f"; high-pass 15 Hz, 0.1 s windows): {len(rep['events'])}")
        for e in rep["events"]:
            print(f"  {e['onset_s']:8.3f} - {e['end_s']:8.3f} s  {e['frequency_hz']:6.1f} Hz  "
                  f"amplitude {e['amplitude']:.4g}  envelope {e['envelope_rms']:.4g} "
                  f"[{rep['label']}]")
        return 0
    if args.step:
        rep = ins.step_report(log, args.step, args.step_start)
        if args.json:
            _print_json(rep)
            return 0
        print(f"{rep['signal']} [{rep['label']}]: step at {rep['step_start_s']:.3f} s from "
              f"{rep['initial']:.4g} to {rep['final']:.4g}: rise time (10-90 %) "
              f"{1e3 * rep['rise_time_s']:.1f} ms, overshoot {rep['overshoot_percent']:.1f} %, "
              f"settling (2 %) {1e3 * rep['settling_time_s']:.1f} ms")
        return 0
    if args.boost_curve:
        ins.plot_boost_curve(log, args.boost_curve)
        print(f"boost-curve plot written to {args.boost_curve}")
        return 0
    if args.csv:
        if args.output:
            with open(args.output, "w", newline="") as fh:
                ins.write_csv(log, args.csv, fh)
        else:
            ins.write_csv(log, args.csv, sys.stdout)
        return 0
    if args.plot:
        out = args.output or "plot.png"
        ins.plot(log, args.plot, out)
        print(f"plot written to {out}")
        return 0
    summary = ins.summarize(log)
    if args.json:
        _print_json(summary)
    else:
        ins.print_summary(summary)
    return 0


def _bench_overrides(args):
    over = list(args.overrides)
    if getattr(args, "interface", None):
        over.append(f"can.interface={args.interface!r}".replace("'", '"'))
    if getattr(args, "channel", None):
        over.append(f"can.channel={args.channel!r}".replace("'", '"'))
    return over


def cmd_run(args):
    import threading
    from rig.config import RigSetup, parse_overrides
    from rig.daemon import BenchDaemon, log_file_name
    setup = RigSetup(args.bench, args.scenario if args.sim_plant else None,
                     parse_overrides(_bench_overrides(args)))
    log_dir = Path(args.log_dir or setup.bench.log.directory)
    if not log_dir.is_dir():
        try:
            log_dir.mkdir(parents=True)
        except OSError as exc:
            raise RigInputError(log_dir, f"cannot create the log folder: {exc.strerror}") from None
    daemon = BenchDaemon(setup, log_dir / log_file_name(), duration_s=args.duration)
    plant_thread = None
    if args.sim_plant:
        if setup.bench.can.interface != "virtual":
            raise RigInputError("--sim-plant", "the in-process plant needs can.interface = virtual")
        from rig.canio import open_bus
        from rig.plant_runner import PlantRunner
        runner = PlantRunner(setup, open_bus(setup.bench.can, source=setup.bench_path))
        plant_thread = threading.Thread(target=runner.run, name="sim-plant", daemon=True)
        plant_thread.start()
    try:
        summary = daemon.run()
    finally:
        if plant_thread is not None:
            runner.stop_requested = True
            plant_thread.join(timeout=2)
            runner.node.bus.shutdown()
    print(summary.text())
    return 0


def cmd_plant(args):
    import signal
    from rig.canio import open_bus
    from rig.config import RigSetup, parse_overrides
    from rig.plant_runner import PlantRunner
    setup = RigSetup(args.bench, args.scenario, parse_overrides(_bench_overrides(args)))
    bus = open_bus(setup.bench.can, {f.frame_id for f in setup.codec.sent_by("RIG")},
                   source=setup.bench_path)
    runner = PlantRunner(setup, bus, command_timeout_s=args.command_timeout_s)

    def stop(*_):
        runner.stop_requested = True
    signal.signal(signal.SIGTERM, stop)
    signal.signal(signal.SIGINT, stop)
    try:
        sched = runner.run(args.duration)
    finally:
        bus.shutdown()
    node = runner.node
    print(f"rig plant: {sched.cycles} periods, {sched.overruns} overruns, "
          f"{sum(node.sent.values())} sensor frames sent, {sum(node.checker.accepted.values())} "
          f"command frames accepted, valves {'safe' if node.commands_safe else 'commanded'} "
          f"at exit")
    return 0


def cmd_analyze(args):
    from rig.config import RigSetup, parse_overrides
    from tools import analyze
    setup = RigSetup(args.bench, None, parse_overrides(args.overrides))
    if args.compare_replays:
        from tools.prediction import agreement, predict_and_replay
        scenario = args.scenario
        rows = predict_and_replay(args.bench, scenario, args.compare_replays,
                                  extra=args.overrides,
                                  progress=lambda m: print(m, file=sys.stderr, flush=True))
        if args.json:
            _print_json(rows)
            return 0
        print(f"{'case':<46} {'T/Nm':>6} {'p_L/bar':>8} {'linear':>9} {'replay env/bar':>15}  ")
        for r in rows:
            env = r["replay_envelope_bar"]
            print(f"{r['case']:<46} {r['torque_nm']:6.2f} {r['load_pressure_bar']:8.1f} "
                  f"{'stable' if r['linear_stable'] else 'UNSTABLE':>9} "
                  f"{('%.2f' % env) if env == env else '-':>15}  {agreement(r)}")
        return 0
    return analyze.run(setup, args)


def build_parser():
    ap = argparse.ArgumentParser(prog="rig", description="Closed-centre EHPS test rig software")
    sub = ap.add_subparsers(dest="command", required=True)

    p = sub.add_parser("replay", help="replay a scenario against the simulated plant on a "
                                      "virtual CAN bus, in lockstep virtual time")
    p.add_argument("scenario", help="scenario TOML, e.g. config/scenarios/sine_25deg.toml")
    p.add_argument("--out", required=True, help="MCAP log to write")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    _add_config_args(p)
    p.set_defaults(func=cmd_replay)

    p = sub.add_parser("inspect", help="summarise, export or plot a rig MCAP log")
    p.add_argument("log", help="MCAP log")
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
    p.add_argument("--threshold", type=float, help="envelope threshold for --oscillation, in "
                                                   "the signal's display unit (default: 1 %% "
                                                   "of its range)")
    p.add_argument("--step-start", type=float, help="time of the step for --step (default: "
                                                    "detected)")
    p.add_argument("-o", "--output", help="output file for --csv / --plot")
    p.set_defaults(func=cmd_inspect)

    p = sub.add_parser("run", help="the bench daemon: control loop on a real clock against "
                                   "the configured CAN bus, logging to MCAP")
    p.add_argument("--config", dest="bench", default=DEFAULT_BENCH,
                   help="bench setup TOML (default: %(default)s)")
    p.add_argument("--duration", type=float, help="stop after this many seconds")
    p.add_argument("--log-dir", help="folder for rig-YYYYmmdd-HHMMSS.mcap (default: log.directory)")
    p.add_argument("--interface", help="override can.interface")
    p.add_argument("--channel", help="override can.channel")
    p.add_argument("--sim-plant", action="store_true",
                   help="run the simulated plant in this process on the virtual bus (no rig)")
    p.add_argument("--scenario", default="config/scenarios/sine_25deg.toml",
                   help="driver profile for --sim-plant (default: %(default)s)")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE")
    p.set_defaults(func=cmd_run)

    p = sub.add_parser("plant", help="the simulated plant as a CAN node on a real clock")
    p.add_argument("--config", dest="bench", default=DEFAULT_BENCH,
                   help="bench setup TOML (default: %(default)s)")
    p.add_argument("--interface", help="override can.interface")
    p.add_argument("--channel", help="override can.channel")
    p.add_argument("--scenario", default="config/scenarios/sine_25deg.toml",
                   help="steering-wheel profile the simulated driver follows, repeated")
    p.add_argument("--duration", type=float, help="stop after this many seconds")
    p.add_argument("--command-timeout-s", type=float, default=0.02,
                   help="valves go safe when commands are older than this (default: %(default)s)")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE")
    p.set_defaults(func=cmd_plant)

    p = sub.add_parser("analyze", help="linear analysis: steering-loop margins against torque "
                                       "for the paper's four configurations, Bode plots, "
                                       "pre-filter design, prediction against replay")
    p.add_argument("--json", action="store_true", help="table as JSON")
    p.add_argument("--plot-dir", help="write margins.png and bode_top_torque.png here")
    p.add_argument("--ideal-spring", action="store_true",
                   help="load as the ideal spring C_rw (the paper's analysis) instead of the "
                        "rig's force-controlled load cylinder")
    p.add_argument("--design-prefilter", action="store_true",
                   help="find the fastest first-order pre-filter keeping --min-margin-db")
    p.add_argument("--boost-curve", default="original", help="for --design-prefilter")
    p.add_argument("--min-margin-db", type=float, default=3.0, help="for --design-prefilter")
    p.add_argument("--compare-replays", metavar="DIR",
                   help="replay each configuration (logs in DIR) and put the linear verdict "
                        "beside the replay's at each torque level")
    p.add_argument("--scenario", default="config/scenarios/sine_25deg.toml",
                   help="scenario for --compare-replays (default: %(default)s)")
    _add_config_args(p)
    p.set_defaults(func=cmd_analyze)
    return ap


def main(argv=None):
    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except RigInputError as exc:
        print(f"rig: {exc}", file=sys.stderr)
        return 2
    except BrokenPipeError:
        return 0


if __name__ == "__main__":
    sys.exit(main())
