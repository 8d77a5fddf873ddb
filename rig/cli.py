"""The `rig` command line: replay, inspect (and analyze, run, plant as they land).

Bad input (a missing or malformed file, an unknown key, a value out of range, a log that is
not MCAP) ends with one line `rig: SOURCE: problem` on stderr and exit status 2.
"""
import argparse
import math
import os
import re
import signal
import sys
import time
from pathlib import Path

from rig.errors import RigInputError, one_line
from rig.operator import DaemonTimeout
from rig.stop import StopRequest, Stopped, raise_stopped
from rig.strict_json import dumps as strict_dumps

DEFAULT_BENCH = "config/closed_centre_ehps/bench.toml"
STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)


def _print_json(obj):
    """Machine output: strict RFC 8259 JSON (a value that is not a finite number is null)."""
    sys.stdout.write(strict_dumps(obj, indent=1))
    sys.stdout.write("\n")


class RigArgumentParser(argparse.ArgumentParser):
    """argparse, but a usage error is one line `rig: OPTION: problem` and exit 2, as for
    every other bad input."""

    def error(self, message):
        m = re.match(r"argument ([^:]+): (.*)", message)
        if m:
            raise RigInputError(m.group(1).split("/")[-1], m.group(2))
        raise RigInputError("command line", message)


def number(kind, *, lo=None, hi=None, lo_open=False):
    """An argparse type: a finite float within [lo, hi] ((lo, hi] with lo_open)."""
    def parse(text):
        try:
            value = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
        if not math.isfinite(value):
            raise argparse.ArgumentTypeError(f"{text!r} is not a finite number")
        if lo is not None and (value <= lo if lo_open else value < lo):
            raise argparse.ArgumentTypeError(f"{text} must be {'>' if lo_open else '>='} {lo:g}")
        if hi is not None and value > hi:
            raise argparse.ArgumentTypeError(f"{text} must be <= {hi:g}")
        return value
    parse.__name__ = kind          # argparse names the type in its message
    return parse


SECONDS = number("seconds", lo=0.0, hi=1.0e7, lo_open=True)


def whole_number(kind, lo, hi, what=None):
    """An argparse type: a whole number in [lo, hi] (decimal digits only)."""
    def parse(text):
        try:
            value = int(text, 10)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not a {kind}") from None
        if not lo <= value <= hi:
            raise argparse.ArgumentTypeError(f"{text} is not {what or f'{lo} to {hi}'}")
        return value
    parse.__name__ = kind
    return parse


# a TCP port, 0 (any free port) to 65535; a number of local worker processes
PORT = whole_number("port number", 0, 65535, "a port (0-65535)")
WORKERS = whole_number("whole number", 1, 64)


def ADDRESS(text):
    """An argparse type: an IP address to listen on (or localhost)."""
    import ipaddress
    if text == "localhost":
        return text
    try:
        return str(ipaddress.ip_address(text))
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not an IP address") from None


def SCHEDULER(text):
    """An argparse type: a Dask scheduler's address, tcp://HOST:PORT (HOST a name or an
    address, PORT 1-65535)."""
    import re
    m = re.fullmatch(r"tcp://(\[[0-9A-Fa-f:.]+\]|[A-Za-z0-9.-]+):(\d{1,5})", text)
    if m is None or not 1 <= int(m[2]) <= 65535:
        raise argparse.ArgumentTypeError(f"{text!r} is not tcp://HOST:PORT")
    return text


def _add_config_args(p):
    p.add_argument("--bench", help="bench setup TOML (default: the bench.toml of the scenario's "
                                    "article folder, else " + DEFAULT_BENCH + ")")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="override a config key, e.g. controller.prefilter=lowpass, "
                        "plant.mechanics.column_friction_nm=0, scenario.duration_s=2")


def _add_live_args(p):
    p.add_argument("--live", action="store_true",
                   help="serve the run to Foxglove (WebSocket) while it runs; the URL is printed")
    p.add_argument("--live-host", default=None, metavar="ADDRESS", type=ADDRESS,
                   help="address to listen on (default: 127.0.0.1, this machine only)")
    p.add_argument("--live-port", type=PORT, default=None,
                   help="port to listen on (default: 8765; 0: any free port)")


def _live_spec(args):
    from rig.live import DEFAULT_HOST, DEFAULT_PORT, LiveSpec
    if not args.live:
        for opt in ("live_host", "live_port"):
            if getattr(args, opt) is not None:
                raise RigInputError("--" + opt.replace("_", "-"), "needs --live")
        return None
    return LiveSpec(args.live_host if args.live_host is not None else DEFAULT_HOST,
                    args.live_port if args.live_port is not None else DEFAULT_PORT)


def _progress_wanted(args):
    """A progress bar on a terminal, unless --no-progress."""
    return not args.no_progress and sys.stderr.isatty()


def _print_live_url(url):
    print(f"live view: {url} (Foxglove: open connection, Foxglove WebSocket)", flush=True)


def cmd_replay(args):
    from rig.log import start_writer
    start_writer()          # its interpreter start overlaps this one's imports and set-up
    from rig.config import RigSetup, parse_overrides
    from rig.replay import replay
    from rig.outputs import check_output_path
    out = check_output_path(args.out, "--out")
    if args.can_log is not None:
        return _open_loop(args, out)
    if args.scenario is None:
        raise RigInputError("scenario", "give a scenario TOML (or --can-log TRACE for an "
                                        "open-loop replay of a recorded trace)")
    if args.json:
        raise RigInputError("--json", "only with --can-log (the comparison with the trace)")
    live = _live_spec(args)
    setup = RigSetup(_bench_for(args), args.scenario, parse_overrides(args.overrides))
    calibration = None
    if args.calibration is not None:
        from rig.calibration import calibration_for
        calibration = calibration_for(setup, args.calibration, allow_stale=True,
                                      source="--calibration")
    t0 = time.perf_counter()
    r = replay(setup, out, progress=_progress_wanted(args),
               live=live, on_live=_print_live_url, pace=args.pace, calibration=calibration)
    wall = time.perf_counter() - t0
    sim = r.cycles * setup.period_s
    lost = sum(r.plant_sent.values()) - sum(r.loop_accepted.values()) - sum(r.loop_rejected.values())
    print(f"replayed {setup.scenario.name}: {sim:g} s simulated in {wall:.2f} s "
          f"({sim / wall:.1f}x real time), {r.cycles} cycles, bus load "
          f"{100 * setup.bus_load:.1f} %, {sum(r.plant_sent.values())} frames to the rig "
          f"({sum(r.loop_rejected.values())} rejected, {lost} unaccounted), "
          f"final state {r.final_state}; log {out}")
    from plant_models.kernel import ledger_volumes
    cavitated = {k: v["cavitated"] for k, v in ledger_volumes(r.oil_ledger)[1].items()
                 if v["cavitated"] > 0.0}
    if cavitated:
        print("the plant cavitated: its clamp at zero pressure created "
              + ", ".join(f"{v * 1e6:.2f} cm3 of oil in {k}" for k, v in cavitated.items())
              + " (a mass balance error of the model; python -m tools.analysis.oil_balance)")
    return 0


def _open_loop(args, out):
    from rig.config import RigSetup, parse_overrides
    from rig.open_loop import open_loop_replay
    if args.scenario is not None:
        raise RigInputError("--can-log", "a trace replaces the scenario: give one or the other")
    for opt in ("live", "pace"):
        if getattr(args, opt):
            raise RigInputError("--" + opt, "not with --can-log (the trace has its own timing)")
    setup = RigSetup(args.bench or DEFAULT_BENCH, None, parse_overrides(args.overrides))
    t0 = time.perf_counter()
    r = open_loop_replay(setup, args.can_log, out,
                         progress=_progress_wanted(args))
    wall = time.perf_counter() - t0
    summary = {"trace": args.can_log, "log": str(out), "cycles": r.cycles,
               "sensor_frames": r.sensor_frames, "recorded_commands": r.recorded_commands,
               "compared": r.compared, "identical": r.identical,
               "first_difference_s": r.first_difference_s, "max_difference": r.max_difference,
               "wall_s": round(wall, 3)}
    if args.json:
        _print_json(summary)
        return 0
    verdict = ("identical to the recorded commands" if r.compared and r.identical == r.compared
               else f"{r.compared - r.identical} of {r.compared} command frames differ from "
                    f"the recorded ones, first at {r.first_difference_s:.4f} s; largest "
                    f"differences: " + ", ".join(f"{k} {v:.4g}" for k, v in
                                                  sorted(r.max_difference.items()))
               if r.compared else "no recorded command frames to compare with")
    print(f"open-loop replay of {args.can_log}: {r.cycles} cycles, {r.sensor_frames} frames "
          f"fed, {r.compared} command frames compared: {verdict}; log {out}")
    return 0


def cmd_inspect(args):
    from rig.outputs import check_output_path, write_text_output
    from tools.logs import log_inspect as ins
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
        from tools.sweeps.engine import inspect_folder
        rows = inspect_folder(args.log, scheduler=args.scheduler, workers=args.workers)
        if args.json:
            _print_json(rows)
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
    _warn_damage(log)
    if args.compare:
        other = ins.load_for(args.compare, everything=True)
        _warn_damage(other)
        if args.plot:
            ins.plot_compare(log, other, args.plot, plot_out)
            print(f"plot written to {plot_out}")
        elif args.json:
            _print_json(ins.compare_table(log, other))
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
              f"{_ms(rep['rise_time_s'])}, overshoot {rep['overshoot_percent']:.1f} %, "
              f"settling (2 %) {_ms(rep['settling_time_s'])}")
        return 0
    if args.boost_curve:
        ins.plot_boost_curve(log, args.boost_curve)
        print(f"boost-curve plot written to {args.boost_curve}")
        return 0
    if args.csv:
        topic = log.topic(args.csv)          # refused here, before any output is opened
        if args.output:
            write_text_output(args.output, "-o", lambda fh: ins.write_csv(log, topic.topic, fh))
        else:
            ins.write_csv(log, topic.topic, sys.stdout)
        return 0
    if args.plot:
        ins.plot(log, args.plot, plot_out)
        print(f"plot written to {plot_out}")
        return 0
    summary = ins.summarize(log)
    if args.json:
        _print_json(summary)
    else:
        ins.print_summary(summary)
    return 0


def _warn_damage(log):
    for d in log.damage:
        print(f"rig: {log.path}: warning: {d['problem']} at byte {d['offset']}; {d['bytes']} "
              f"bytes skipped", file=sys.stderr)


def _ms(seconds):
    return f"{1e3 * seconds:.1f} ms" if seconds is not None and math.isfinite(seconds) \
        else "undefined"


def _bench_for(args):
    """--bench if given, else the bench of the scenario's article folder, else the default."""
    from rig.config import article_of_scenario
    if args.bench:
        return args.bench
    return article_of_scenario(args.scenario) or DEFAULT_BENCH


def _scenario_for(args, setup_bench):
    """--scenario if given, else the article's default scenario (article.default_scenario)."""
    if args.scenario:
        return args.scenario
    from rig.config import default_scenario
    return default_scenario(setup_bench)


def cmd_export(args):
    from tools.logs.export import export
    summary = export(args.log, args.out, topics=args.topics or (),
                     progress=_progress_wanted(args))
    if args.json:
        _print_json(summary)
    elif "frames" in summary:
        print(f"exported {summary['frames']} CAN frames ({summary['received']} received, "
              f"{summary['sent']} sent) to {summary['path']}")
    else:
        print(f"exported {', '.join(summary['topics'])} to {summary['path']}")
    return 0


def cmd_articles(args):
    from rig.config import CONFIG_ROOT, RigSetup, known_articles
    if args.new is not None:
        from rig.new_article import create_article
        written = create_article(args.new, CONFIG_ROOT.parent, known_articles())
        for folder in written:
            print(f"wrote {folder.relative_to(CONFIG_ROOT.parent)}/")
        print(f"replay it: rig replay config/{args.new}/scenarios/step.toml --out "
              f"runs/{args.new}.mcap")
        return 0
    rows = []
    for bench in sorted(CONFIG_ROOT.glob("*/bench.toml")):
        setup = RigSetup(bench)
        scenarios = sorted(p.stem for p in (bench.parent / "scenarios").glob("*.toml"))
        a = setup.bench.article
        rows.append({"article": a.name, "description": a.description,
                     "bench": str(bench.relative_to(CONFIG_ROOT.parent)),
                     "frames": [f.name for f in setup.codec.frames],
                     "bus_load_percent": round(100 * setup.bus_load, 1),
                     "rate_hz": setup.bench.loop.rate_hz, "scenarios": scenarios})
    if args.json:
        _print_json(rows)
        return 0
    for r in rows:
        print(f"{r['article']:<24} {r['description']} [{r['bench']}; {r['rate_hz']:g} Hz, "
              f"bus load {r['bus_load_percent']:.1f} %; scenarios: {', '.join(r['scenarios'])}]")
    return 0


def cmd_sweep(args):
    from tools.sweeps.engine import run_sweep
    if args.workers is not None and args.scheduler:
        raise RigInputError("--workers", "goes with the local cluster, not --scheduler")
    out = Path(args.out or Path("runs") / ("sweep-" + Path(args.sweep).stem))
    sw, plan, rows = run_sweep(args.sweep, out, scheduler=args.scheduler, workers=args.workers,
                               resume=args.resume,
                               progress=_progress_wanted(args))
    counts = {k: sum(r["status"] == k for r in rows) for k in ("passed", "failed", "error")}
    print(f"sweep {sw.name}: {len(rows)} runs, {counts['passed']} passed, {counts['failed']} "
          f"failed, {counts['error']} errors; results in {out} (results.csv, results.json, "
          f"junit.xml)")
    for r in rows:
        if r["status"] != "passed":
            print(f"  {r['index']:4d} {r['status']}: {r['reason'][:160]}")
    return 0


def _bus_source(args, setup):
    """Who a bus that will not open is named after: the option that chose it, else the
    bench file."""
    if getattr(args, "interface", None):
        return "--interface"
    if getattr(args, "channel", None):
        return "--channel"
    return setup.bench_path


def _bench_overrides(args):
    over = list(args.overrides)
    if getattr(args, "interface", None):
        over.append(f"can.interface={args.interface!r}".replace("'", '"'))
    if getattr(args, "channel", None):
        over.append(f"can.channel={args.channel!r}".replace("'", '"'))
    return over


def _log_folder(folder):
    """The run folder of `rig run` and `rig calibrate`: made if missing, writable."""
    log_dir = Path(folder)
    if not log_dir.is_dir():
        try:
            log_dir.mkdir(parents=True)
        except OSError as exc:
            raise RigInputError(log_dir, f"cannot create the log folder: {exc.strerror}") from None
    if not os.access(log_dir, os.W_OK | os.X_OK):
        raise RigInputError(log_dir, "the log folder is not writable")
    return log_dir


def _bench_daemon(args, setup, log_path, **kwargs):
    """A BenchDaemon on the configured bus, or on the in-process simulated plant with
    --sim-plant; returns (daemon, what to close after it ran)."""
    from rig.daemon import BenchDaemon
    clock, runner = None, None
    if args.sim_plant:
        if setup.bench.can.interface != "virtual":
            raise RigInputError("--sim-plant", "the in-process plant needs can.interface = virtual")
        from rig.canio import open_bus
        from rig.plant_runner import PacedPlantClock, PlantRunner
        runner = PlantRunner(setup, open_bus(setup.bench.can, source=setup.bench_path))
        clock = PacedPlantClock(runner, setup.period_s)
    # with the simulated plant in the loop's thread there is no bench to hold a deadline
    # for: no real-time set-up, which would put the plant's integration at the loop's
    # priority on its CPU (and starve everything else there)
    daemon = BenchDaemon(setup, log_path, clock=clock, stop=STOP, install_signals=False,
                         reset=RESET, bus_source=_bus_source(args, setup),
                         realtime=not args.sim_plant, **kwargs)
    return daemon, (runner.node.bus.shutdown if runner is not None else (lambda: None))


def _say_stale(calibration, who):
    """One console line for a stale calibration in force (--allow-stale-calibration)."""
    if calibration is not None and getattr(calibration, "stale_text", ""):
        print(one_line(f"{who}: warning: calibration stale: {calibration.stale_text}"),
              file=sys.stderr)


def cmd_run(args):
    from rig.calibration import calibration_for
    from rig.config import RigSetup, parse_overrides
    from rig.daemon import log_file_name
    from rig.operator import (SOCKET_NAME, StatusConsole, check_control_folder,
                              check_socket_folder)
    # a scenario drives its profile on any interface: the steering robot of a robot-driven
    # article follows it; on a bench where the profile is the operator's part, its
    # instruction is shown and the run's clock starts when the operator confirms
    scenario = _scenario_for(args, args.bench) if args.sim_plant or args.scenario else None
    setup = RigSetup(args.bench, scenario, parse_overrides(_bench_overrides(args)))
    if args.enable and not setup.bench.operator.auto_enable:
        raise RigInputError("--enable", f"this bench does not allow running without an "
                            f"operator's request (operator.auto_enable = false in "
                            f"{setup.bench_path.name})")
    calibration = calibration_for(setup, args.calibration, args.allow_stale_calibration,
                                  source="--calibration")
    _say_stale(calibration, "rig run")
    from rig.config import safety_controller_line
    waiver = safety_controller_line(setup, args.sim_plant)
    if waiver:
        print(one_line(f"rig run: warning: {waiver}"), file=sys.stderr)
    from rig.bench_test import check_identity, default_station
    operator = args.operator or os.environ.get("USER") or "operator"
    station = args.station or default_station()
    check_identity(args.dut or "none", operator, station)
    unit = {"dut": args.dut, "operator": operator, "station": station}
    duration = args.duration
    if setup.scenario is not None and not args.sim_plant and not setup.article.robot_driven:
        from rig.bench_test import ConsoleOperator
        text = setup.scenario.instruction or (f"drive scenario {setup.scenario.name} by hand "
                                              f"for {setup.scenario.duration_s:g} s")
        if not ConsoleOperator(STOP).confirm(setup.scenario.name, text):
            print("rig run: not confirmed: nothing run")
            return 1
    if setup.scenario is not None and (duration is None
                                       or duration > setup.scenario.duration_s):
        # the simulated plant's profile is not repeated (a repeat would jump): the run
        # ends with its scenario
        if duration is not None:
            print(f"rig run: --duration {duration:g} s: the run ends with its scenario "
                  f"{setup.scenario.name} at {setup.scenario.duration_s:g} s")
        duration = setup.scenario.duration_s
    check_socket_folder(args.log_dir or setup.bench.log.directory,
                        "--log-dir" if args.log_dir else f"{setup.bench_path}: log.directory")
    log_dir = _log_folder(args.log_dir or setup.bench.log.directory)
    check_control_folder(log_dir)                 # before the log is made
    log_path = log_dir / log_file_name()
    shown = f"{log_path} (split: {log_path.stem}-0000.mcap, -0001, ...)" \
        if setup.bench.log.split else log_path

    def started():
        print(f"rig run: log {shown}; control socket {log_dir / SOCKET_NAME} "
              f"(rig ctl enable|disable|reset|status --dir {log_dir})", flush=True)
    daemon, close = _bench_daemon(args, setup, log_path, duration_s=duration,
                                  live=_live_spec(args), on_live=_print_live_url,
                                  auto_enable=args.enable, control_dir=log_dir,
                                  console=StatusConsole(), calibration=calibration,
                                  on_start=started, unit=unit)
    try:
        summary = daemon.run()
    finally:
        close()
    print(summary.text())
    if daemon.log_error:
        raise RigInputError(daemon.log_path, f"the log could not be written "
                            f"({daemon.log_error}); the "
                            f"rig was put safe and what was written is kept")
    print(summary.verdict())
    return summary.exit_status


def cmd_test(args):
    from rig.bench_test import (ConsoleOperator, PlanRunner, SimulatedOperator,
                                check_identity, default_station, exit_status, load_plan,
                                out_folder, verdict_text, write_outputs)
    from rig.calibration import calibration_for
    operator = args.operator or os.environ.get("USER") or "operator"
    station = args.station or default_station()
    check_identity(args.dut, operator, station)
    if args.sim and (args.interface or args.channel):
        raise RigInputError("--sim", "the simulated plant runs on a virtual bus of its own: "
                            "no --interface or --channel")
    plan = load_plan(args.plan, args.sim, _bench_overrides(args), args.deviation)
    first = plan.steps[0].setup
    calibration = calibration_for(first, args.calibration, args.allow_stale_calibration,
                                  source="--calibration") if not args.sim or args.calibration \
        else None
    if not args.sim and args.out:
        from rig.operator import check_socket_folder
        check_socket_folder(args.out, "--out")          # the bench's control socket is there
    _say_stale(calibration, "rig test")
    from rig.config import safety_controller_line
    waiver = safety_controller_line(first, args.sim)
    if waiver:
        print(one_line(f"rig test: warning: {waiver}"), file=sys.stderr)
    out = out_folder(args.out, plan, args.dut)
    n = len(plan.steps)
    print(one_line(f"rig test: {plan.file.name}: {n} step{'s' if n != 1 else ''} on "
          f"{'the simulated plant' if args.sim else first.bench.can.interface + ' ' + str(first.bench.can.channel)}"
          f", unit {args.dut}; results in {out}"), flush=True)
    runner = PlanRunner(plan, out, args.dut, operator, station, STOP,
                        SimulatedOperator() if args.sim else ConsoleOperator(STOP),
                        calibration=calibration, realtime=not args.sim,
                        progress=(lambda line: print(one_line(f"rig test: {line}"),
                                                     flush=True))
                        if not args.no_progress else None,
                        control_dir=out)
    record = runner.run()
    write_outputs(plan, record, out, runner.runs)
    # (names and reasons are the plan's text: no control character reaches the terminal)
    for i, st in enumerate(record["steps"], 1):
        print(one_line(f"  {i:2d}. {st['name']:<40} {st['outcome'].upper():<8} "
                       f"{st['reason']}"))
    print(one_line(f"rig test: {verdict_text(record)}: unit {args.dut}, plan "
                   f"{plan.file.name}; {out / 'report.html'}"))
    return exit_status(record["verdict"])


def cmd_ctl(args):
    from rig.operator import SOCKET_NAME, send_request
    path = Path(args.socket) if args.socket else Path(args.dir) / SOCKET_NAME
    reply = send_request(path, args.request, args.ttl, args.daemon_user)
    if args.json:
        _print_json(reply)
    else:
        if reply["ok"]:
            line = f"{args.request}: done"
        elif "refused" in reply:
            line = f"{args.request}: refused: {reply['refused']}"
        else:
            line = f"{args.request}: {reply.get('error', 'failed')}"
        extra = f" ({reply['safe_reason']})" if reply.get("safe_reason") else ""
        state = f"; state {reply['state']}{extra}" if "state" in reply else ""
        faults = ""
        if "faults" in reply:
            kinds = ", ".join(f"{k} {n}" for k, n in reply.get("faults_by_kind", {}).items())
            faults = f", faults {reply['faults']}" + (f" ({kinds})" if kinds else "")
        more = ""
        if args.request == "status":
            io = reply.get("bench_io")
            more = ("; " + ", ".join(f"{k} {v}" for k, v in io.items()) if io
                    else "; no bench safety controller")
            if "cycles" in reply:
                more += f"; cycle {reply['cycles']}"
        when = f"; {reply['utc']}" if reply.get("utc") else ""
        # the texts are the daemon's: a control character in one never reaches the terminal
        print(one_line(line + state + faults + more + when))
    return 0 if reply["ok"] else 1


def cmd_calibrate(args):
    from rig.calibration import (RestSampler, calibration_for, check_made_by, tare_offsets,
                                 write_calibration)
    from rig.config import RigSetup, parse_overrides
    from rig.daemon import log_file_name
    check_made_by(args.by)                # before anything is measured
    scenario = None
    if args.sim_plant:
        scenario = Path(args.scenario) if args.scenario else \
            Path(args.bench).parent / "scenarios" / "at_rest.toml"
        if not scenario.is_file():
            raise RigInputError("--scenario", f"{scenario}: the simulated plant needs a "
                                f"scenario that holds the unit at rest")
    elif args.scenario:
        raise RigInputError("--scenario", "a scenario is for --sim-plant (on the bench the "
                            "unit is at rest as it stands)")
    setup = RigSetup(args.bench, scenario, parse_overrides(_bench_overrides(args)))
    unknown = [s for s in args.signals if s not in setup.measurements]
    if unknown:
        raise RigInputError("rig calibrate tare", f"{unknown[0]}: not one of the article's "
                            f"measurements ({', '.join(setup.measurements)})")
    out = Path(args.calibration) if args.calibration else \
        setup.bench_path.parent / setup.bench.calibration.file
    if not out.parent.is_dir() or not os.access(out.parent, os.W_OK | os.X_OK):
        raise RigInputError(out, "the calibration file's folder is missing or not writable")
    old = calibration_for(setup, out if out.exists() else None, allow_stale=True)
    log_dir = _log_folder(args.log_dir or setup.bench.log.directory)
    sampler = RestSampler(args.signals, args.settle)
    daemon, close = _bench_daemon(args, setup, log_dir / ("tare-" + log_file_name()),
                                  duration_s=args.settle + args.seconds, sampler=sampler)
    try:
        summary = daemon.run()
    finally:
        close()
    if summary.ended_on or not summary.armed:
        raise RigInputError("rig calibrate tare", "the rig did not stay armed during the "
                            f"tare ({summary.verdict().split(': ', 1)[1]}): nothing written")
    offsets = tare_offsets(sampler.samples, setup.bench.calibration.tare_max_std)
    kept = write_calibration(out, old, offsets, args.by, args.valid_days)
    for name, offset in offsets.items():
        print(f"tared {name}: offset {offset:.6g} ({len(sampler.samples[name])} samples at rest)")
    print(f"wrote {out}" + (f"; the previous one kept as {kept.name}" if kept else ""))
    return 0


def cmd_plant(args):
    from rig.canio import open_bus
    from rig.config import RigSetup, parse_overrides
    from rig.plant_runner import PlantRunner
    setup = RigSetup(args.bench, _scenario_for(args, args.bench),
                     parse_overrides(_bench_overrides(args)))
    bus = open_bus(setup.bench.can, {f.frame_id for f in setup.codec.sent_by("RIG")},
                   source=_bus_source(args, setup))
    runner = PlantRunner(setup, bus, command_timeout_s=args.command_timeout_s, stop=STOP)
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
    from tools.analysis import analyze
    if args.plot_dir is not None and not Path(args.plot_dir).exists():
        try:                              # made if missing, as `rig sweep --out` does
            Path(args.plot_dir).mkdir(parents=True)
        except OSError as exc:
            raise RigInputError("--plot-dir", f"cannot create {args.plot_dir}: "
                                              f"{exc.strerror}") from None
    for option, folder in (("--plot-dir", args.plot_dir), ("--compare-replays",
                                                           args.compare_replays)):
        if folder is not None:
            d = Path(folder)
            if not d.is_dir():
                raise RigInputError(option, f"{d} is not an existing folder")
            if not os.access(d, os.W_OK | os.X_OK):
                raise RigInputError(option, f"folder {d} is not writable")
    args.bench = args.bench or DEFAULT_BENCH
    setup = RigSetup(args.bench, None, parse_overrides(args.overrides))
    analysis = analyze.analysis_for(setup)
    if args.compare_replays:
        analyze.require_article(setup)
        from tools.analysis.prediction import agreement, predict_and_replay
        scenario = _scenario_for(args, args.bench)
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
    return analysis(setup, args)


SET_HELP = ("override a config key before validation (repeatable): can.bitrate=500000, "
            "plant.mechanics.column_friction_nm=0, scenario.duration_s=2, ...")


def _version():
    from importlib.metadata import PackageNotFoundError, version
    try:
        return version("ehps-rig")
    except PackageNotFoundError:
        return "unknown (not installed)"


def build_parser():
    ap = RigArgumentParser(prog="rig", description="Hydraulic power-steering test rig software")
    ap.add_argument("--version", action="version", version=f"rig (ehps-rig) {_version()}")
    sub = ap.add_subparsers(dest="command", required=True, parser_class=RigArgumentParser)

    p = sub.add_parser("articles", help="the test articles the rig hosts, one line each")
    p.add_argument("--json", action="store_true", help="as JSON")
    p.add_argument("--new", metavar="NAME", help="write a new article's skeleton (a "
                   "first-order plant, a PI loop, one measurement, one command) under "
                   "plant_models/NAME/, controllers/NAME/ and config/NAME/")
    p.set_defaults(func=cmd_articles)

    p = sub.add_parser("replay", help="replay a scenario against the simulated plant on a "
                                      "virtual CAN bus, in lockstep virtual time")
    p.add_argument("scenario", nargs="?", help="scenario TOML, e.g. "
                                    "config/closed_centre_ehps/scenarios/sine_25deg.toml")
    p.add_argument("--out", required=True, help="MCAP log to write")
    p.add_argument("--can-log", metavar="TRACE", help="open loop: feed the sensor frames of a "
                   "recorded trace (.blf .asc .log .trc .mf4) to the controller with their "
                   "recorded timing, and log its commands beside the recorded ones")
    p.add_argument("--json", action="store_true", help="with --can-log: the comparison as JSON")
    p.add_argument("--calibration", help="apply a bench calibration file in the loop, as the "
                                         "daemon does (the study of a calibration's effect)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--pace", type=number("pace", lo=0.0, hi=1000.0, lo_open=True),
                   help="simulated seconds per wall second (1: real time, to watch it live); "
                        "default: as fast as it runs")
    _add_live_args(p)
    _add_config_args(p)
    p.set_defaults(func=cmd_replay)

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
    p.add_argument("--threshold", type=number("threshold", lo=0.0, lo_open=True), help="envelope threshold for --oscillation, in "
                                                   "the signal's display unit (default: 1 %% "
                                                   "of its range)")
    p.add_argument("--step-start", type=number("time", lo=0.0, hi=1.0e7), help="time of the step for --step (default: "
                                                    "detected)")
    p.add_argument("-o", "--output", help="output file for --csv / --plot")
    p.add_argument("--scheduler", type=SCHEDULER,
                   help="for a folder of logs: an existing Dask cluster, tcp://HOST:PORT")
    p.add_argument("--workers", type=WORKERS, help="for a folder of logs: local worker processes")
    p.set_defaults(func=cmd_inspect)

    p = sub.add_parser("export", help="a log's CAN frames as BLF, ASC, candump or TRC; decoded "
                                      "signals and raw frames as MF4; topics as CSV")
    p.add_argument("log", help="rig MCAP log")
    p.add_argument("out", help="output file; its suffix picks the format: .blf .asc .log .trc "
                               ".mf4 .csv")
    p.add_argument("--topic", dest="topics", action="append", metavar="TOPIC",
                   help="for .csv: a topic to include (repeatable; default sensors and commands)")
    p.add_argument("--json", action="store_true", help="summary as JSON")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=cmd_export)

    p = sub.add_parser("sweep", help="many replays on a Dask cluster (local by default): a grid "
                                     "or list of overrides, measures and limits per run")
    p.add_argument("sweep", help="sweep TOML, e.g. config/sweeps/smoke.toml")
    p.add_argument("--out", help="results folder (default: runs/sweep-NAME)")
    p.add_argument("--scheduler", type=SCHEDULER,
                   help="address of an existing Dask scheduler, tcp://HOST:PORT")
    p.add_argument("--workers", type=WORKERS,
                   help="local worker processes, 1-64 (default: cores, at most 4)")
    p.add_argument("--resume", action="store_true", help="finish a sweep in --out: run only "
                                                         "what has no row yet")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=cmd_sweep)

    p = sub.add_parser("run", help="the bench daemon: control loop on a real clock against "
                                   "the configured CAN bus, logging to MCAP")
    p.add_argument("--config", dest="bench", default=DEFAULT_BENCH,
                   help="bench setup TOML (default: %(default)s)")
    p.add_argument("--duration", type=SECONDS, help="stop after this many seconds")
    p.add_argument("--log-dir", help="folder for rig-YYYYmmdd-HHMMSS.mcap (default: log.directory)")
    p.add_argument("--interface", help="override can.interface")
    p.add_argument("--channel", help="override can.channel")
    p.add_argument("--sim-plant", action="store_true",
                   help="run the simulated plant in this process on the virtual bus (no rig)")
    p.add_argument("--scenario", help="the scenario to drive: its profile, for the steering "
                   "robot or (shown as an instruction) the operator; the run ends with it "
                   "(with --sim-plant: the simulated driver's; default there: the article's "
                   "default scenario)")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help=SET_HELP)
    p.add_argument("--enable", action="store_true",
                   help="run without an operator's request, once at start (an unattended "
                        "bench; needs operator.auto_enable = true)")
    p.add_argument("--calibration", help="calibration file (default: calibration.file "
                                         "beside bench.toml, where it exists)")
    p.add_argument("--allow-stale-calibration", action="store_true",
                   help="run with a calibration past its validity (the log records it)")
    p.add_argument("--dut", help="the unit on the bench: its serial (in the log's "
                                 "provenance)")
    p.add_argument("--operator", help="who runs the bench (default: $USER)")
    p.add_argument("--station", help="the test station (default: the host name)")
    _add_live_args(p)
    p.set_defaults(func=cmd_run)

    p = sub.add_parser("test", help="a test plan against one unit: a verdict per step, a "
                       "record, JUnit and an HTML report (on the bench, or --sim)")
    p.add_argument("plan", help="plan TOML, e.g. config/closed_centre_ehps/plans/conformity.toml")
    p.add_argument("--dut", required=True, help="the unit's serial number")
    p.add_argument("--operator", help="who runs the test (default: $USER)")
    p.add_argument("--station", help="the test station (default: the host name)")
    p.add_argument("--out", help="the run's folder, new or empty (default: "
                                 "runs/test-PLAN-DUT-UTCTIME)")
    p.add_argument("--sim", action="store_true", help="against the simulated plant in "
                   "lockstep instead of the bench")
    p.add_argument("--interface", help="override can.interface")
    p.add_argument("--channel", help="override can.channel")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="a bench override for every step (repeatable)")
    p.add_argument("--calibration", help="calibration file (default: calibration.file "
                   "beside the bench file, if present; none with --sim)")
    p.add_argument("--allow-stale-calibration", action="store_true",
                   help="run with an expired calibration (recorded)")
    p.add_argument("--no-progress", action="store_true", help="no progress lines")
    p.add_argument("--deviation", metavar="REASON",
                   help="the run loosens a safety setting of the bench (a plan step's set, "
                        "a --set): why; recorded, on the report's first screen, and the "
                        "verdict reads PASS with deviation (without it such a run is "
                        "refused)")
    p.set_defaults(func=cmd_test)

    p = sub.add_parser("ctl", help="an operator's request to the running daemon: enable, "
                                   "disable, reset, status")
    p.add_argument("request", help="enable | disable | reset | status")
    p.add_argument("--dir", default="runs", help="the daemon's log folder, where its "
                                                 "rig.sock is (default: %(default)s)")
    p.add_argument("--socket", help="the control socket itself (instead of --dir)")
    p.add_argument("--json", action="store_true", help="the daemon's answer as JSON")
    p.add_argument("--ttl", type=number("s", lo=0.05, hi=10.0), default=2.0,
                   help="the request's time to live: the loop serves it within this or it "
                        "is never executed (default: %(default)s s; rig ctl waits 1.5 s "
                        "longer, to hear which)")
    p.add_argument("--daemon-user", default=os.environ.get("RIG_DAEMON_USER") or None,
                   help="the user the daemon runs as, where it is not root or you (a "
                        "socket owned by anyone else is refused; default: "
                        "$RIG_DAEMON_USER)")
    p.set_defaults(func=cmd_ctl)

    p = sub.add_parser("calibrate", help="sensor calibration: tare zero offsets at rest")
    p.add_argument("action", choices=["tare"])
    p.add_argument("signals", nargs="+", metavar="SIGNAL", help="measurements to zero, e.g. "
                                                                "torsion_bar_torque_nm")
    p.add_argument("--seconds", type=number("seconds", lo=0.05, hi=600.0), default=2.0,
                   help="how long to measure at rest (default: %(default)s)")
    p.add_argument("--settle", type=number("seconds", lo=0.0, hi=600.0), default=1.0,
                   help="wait this long after the rig arms before measuring (default: "
                        "%(default)s)")
    p.add_argument("--by", default=os.environ.get("USER") or "operator",
                   help="who tares (recorded in the file; default: the user)")
    p.add_argument("--valid-days", type=number("days", lo=0.0, hi=3650.0, lo_open=True),
                   default=90.0, help="how long the tare holds (default: %(default)s)")
    p.add_argument("--config", dest="bench", default=DEFAULT_BENCH,
                   help="bench setup TOML (default: %(default)s)")
    p.add_argument("--calibration", help="the file to write (default: calibration.file "
                                         "beside bench.toml)")
    p.add_argument("--log-dir", help="folder for the tare's log (default: log.directory)")
    p.add_argument("--interface", help="override can.interface")
    p.add_argument("--channel", help="override can.channel")
    p.add_argument("--sim-plant", action="store_true",
                   help="tare against the simulated plant in this process (no rig)")
    p.add_argument("--scenario", help="the simulated plant's scenario (default: the "
                                      "article's scenarios/at_rest.toml)")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help=SET_HELP)
    p.set_defaults(func=cmd_calibrate)

    p = sub.add_parser("plant", help="the simulated plant as a CAN node on a real clock")
    p.add_argument("--config", dest="bench", default=DEFAULT_BENCH,
                   help="bench setup TOML (default: %(default)s)")
    p.add_argument("--interface", help="override can.interface")
    p.add_argument("--channel", help="override can.channel")
    p.add_argument("--scenario", help="profile the simulated driver follows, repeated "
                                      "(default: the article's default scenario)")
    p.add_argument("--duration", type=SECONDS, help="stop after this many seconds")
    p.add_argument("--command-timeout-s", type=number("seconds", lo=0.0, hi=10.0, lo_open=True),
                   default=0.02,
                   help="valves go safe when commands are older than this (default: %(default)s)")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help=SET_HELP)
    p.set_defaults(func=cmd_plant)

    p = sub.add_parser("analyze", help="linear analysis: steering-loop margins against torque "
                                       "for the paper's four configurations, Bode plots, "
                                       "pre-filter design, prediction against replay")
    p.add_argument("--json", action="store_true", help="table as JSON")
    p.add_argument("--plot-dir", help="write the plots here (made if missing): "
                                      "margins.png, bode_60bar.png, "
                                      "fig8_open_centre_pressure.png, "
                                      "fig9_open_centre_open_loop.png, "
                                      "closed_centre_pressure_loop.png; with --bench of "
                                      "the power steering its modal plots")
    p.add_argument("--ideal-spring", action="store_true",
                   help="load as the ideal spring C_rw (the paper's analysis) instead of the "
                        "rig's force-controlled load cylinder")
    p.add_argument("--design-prefilter", action="store_true",
                   help="find the fastest first-order pre-filter keeping --min-margin-db")
    p.add_argument("--boost-curve", default="original", help="for --design-prefilter")
    p.add_argument("--min-margin-db", type=number("dB", lo=-60.0, hi=60.0), default=3.0, help="for --design-prefilter")
    p.add_argument("--patches", choices=("free", "held"), default="free",
                   help="hps_variable_ratio modal analysis: contact patches free (the "
                        "paper's K) or held by static friction")
    p.add_argument("--compare-replays", metavar="DIR",
                   help="replay each configuration (logs in DIR) and put the linear verdict "
                        "beside the replay's at each torque level")
    p.add_argument("--scenario", help="scenario for --compare-replays (default: the "
                                      "article's default scenario)")
    _add_config_args(p)
    p.set_defaults(func=cmd_analyze)
    return ap


STOP = StopRequest()      # set by SIGINT/SIGTERM in `rig run` and `rig plant`
RESET = StopRequest()     # set by SIGUSR1 in `rig run`: a reset request


def _stop_on_signals(argv):
    """`rig run`, `rig plant` and `rig calibrate` catch the stop signals before anything
    slow starts: from here on a SIGINT or SIGTERM (once or many times, to the process or its
    group) only asks for a clean stop, which the run honours as soon as it can (the safe
    commands, a finished log). In `rig run`, SIGUSR1 is a reset request. Every other command
    is stopped by the first of them where it is (rig.stop.Stopped)."""
    words = [a for a in argv if not a.startswith("-")]
    if words[:1] in (["run"], ["plant"], ["calibrate"], ["test"]):
        for sig in STOP_SIGNALS:
            signal.signal(sig, STOP.set)
    else:
        # every other command stops where it is: rig.stop.Stopped aborts its outputs on the
        # way out and main() exits 128 + the signal
        for sig in STOP_SIGNALS:
            signal.signal(sig, raise_stopped)
    if words[:1] == ["run"]:
        signal.signal(signal.SIGUSR1, RESET.set)


def _quiet_stdout():
    """stdout cannot be written (full disk, closed pipe): send the rest to /dev/null so the
    interpreter's own flush at exit does not print a second error."""
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        os.close(devnull)
    except (OSError, ValueError):
        pass


def _keep_out_mdf(argv):
    """python-can imports asammdf (a third of a second) when it is imported, for its MF4
    reader and writer. Only `rig export` and an open-loop replay of a trace may need MF4:
    for every other command the rig hides asammdf from python-can (which then leaves MF4
    out, as it does where asammdf is not installed)."""
    if "asammdf" in sys.modules or "can" in sys.modules:
        return
    if argv[:1] == ["export"] or "--can-log" in argv or any(a.startswith("--can-log=")
                                                            for a in argv):
        return
    sys.modules["asammdf"] = None


def _check_environment():
    """The environment the rig reads, checked like any other input."""
    mode = os.environ.get("RIG_KERNELS")
    if mode is not None:
        from plant_models.kernel import MODE_ENV, MODES
        if mode not in MODES:
            raise RigInputError(MODE_ENV, f"{mode!r} is not one of {', '.join(MODES)}")


def _closed_stdio():
    """A standard stream closed when the rig was started (`rig articles >&-`): Python has
    None there; what would go to it goes nowhere instead, and the exit status still says
    how the command ended."""
    for name in ("stdout", "stderr"):
        if getattr(sys, name) is None:
            setattr(sys, name, open(os.devnull, "w"))


class _ThirdPartyLines:
    """A logging handler for the libraries the rig uses (python-can, cantools, asammdf):
    what they would print raw ("Kvaser canlib is unavailable.", "TRCReader: Failed to parse
    message") becomes one line of the rig's, `rig: warning: LIBRARY: ...`."""
    import logging as _logging

    class Handler(_logging.Handler):
        def emit(self, record):
            from rig.errors import one_line
            try:
                print(one_line(f"rig: warning: {record.name.split('.')[0]}: "
                               f"{record.getMessage()}"), file=sys.stderr)
            except Exception:       # a message that cannot be formatted is not worth a crash
                pass

    @classmethod
    def install(cls):
        import logging
        # cantools warns of what the rig's own DBC checks refuse with a better line (a
        # frame id defined twice): only its errors are passed on
        for name, level in (("can", logging.WARNING), ("cantools", logging.ERROR),
                            ("asammdf", logging.WARNING)):
            lg = logging.getLogger(name)
            if not any(isinstance(h, cls.Handler) for h in lg.handlers):
                lg.addHandler(cls.Handler(level))
            lg.propagate = False


def main(argv=None):
    _closed_stdio()
    _ThirdPartyLines.install()
    argv = sys.argv[1:] if argv is None else list(argv)
    _keep_out_mdf(argv)
    _stop_on_signals(argv)
    try:
        _check_environment()
        args = build_parser().parse_args(argv)
        code = args.func(args)
        sys.stdout.flush()
        return code
    except RigInputError as exc:
        print(f"rig: {exc}", file=sys.stderr)
        return 2
    except DaemonTimeout as exc:
        print(one_line(f"rig: {exc}"), file=sys.stderr)
        return exc.exit_status
    except Stopped as exc:
        name = signal.Signals(exc.signum).name
        print(f"rig: stopped by {name}: what was not finished was not written (no partial "
              f"file, no lock left)", file=sys.stderr)
        return 128 + exc.signum
    except BrokenPipeError:
        _quiet_stdout()
        return 0
    except OSError as exc:
        # an output the checks could not foresee: a disk that fills, stdout on /dev/full
        where = exc.filename or "stdout"
        if where == "stdout":
            _quiet_stdout()
        print(f"rig: {where}: {exc.strerror or exc}", file=sys.stderr)
        return 2


def entry():
    """The console script: main, then a prompt exit once its files are closed (the
    interpreter's teardown of numba and numpy costs a replay a quarter of a second)."""
    code = main()
    try:
        sys.stdout.flush()
        sys.stderr.flush()
    except OSError:
        pass
    os._exit(code)


if __name__ == "__main__":
    entry()
