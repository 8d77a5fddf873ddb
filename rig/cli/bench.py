"""The bench commands: `rig run` (the daemon), `rig test`, `rig ctl`, `rig calibrate`,
`rig plant`.
"""
import os
import sys
from pathlib import Path

from rig.cli.args import (
    SECONDS,
    SET_HELP,
    add_live_args,
    bench_path,
    live_spec,
    number,
    print_json,
    print_live_url,
    scenario_for,
)
from rig.cli.process import RESET, STOP
from rig.errors import RigInputError, one_line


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
    from rig.bench.daemon import BenchDaemon
    clock, runner = None, None
    if args.sim_plant:
        if setup.bench.can.interface != "virtual":
            raise RigInputError("--sim-plant", "the in-process plant needs can.interface = virtual")
        from rig.canbus.canio import open_bus
        from rig.sim.plant_runner import PacedPlantClock, PlantRunner
        runner = PlantRunner(setup, open_bus(setup.bench.can, source=setup.bench_path))
        clock = PacedPlantClock(runner, setup.period_s)
        if getattr(args, "sim_panel", False):
            _panel_from_stdin(runner.node)
    # with the simulated plant in the loop's thread there is no bench to hold a deadline
    # for: no real-time set-up, which would put the plant's integration at the loop's
    # priority on its CPU (and starve everything else there)
    daemon = BenchDaemon(setup, log_path, clock=clock, stop=STOP, install_signals=False,
                         reset=RESET, bus_source=_bus_source(args, setup),
                         realtime=not args.sim_plant, **kwargs)
    return daemon, (runner.node.bus.shutdown if runner is not None else (lambda: None))


def _panel_from_stdin(node):
    """--sim-panel: the simulated bench's safety inputs worked from standard input, a line
    each: `estop|enable|door open|close` (a test's or a demonstrator's hand on the panel).
    A line of anything else is answered on stderr and changes nothing."""
    import threading

    def read():
        for line in sys.stdin:
            words = line.split()
            if len(words) == 2 and words[0] in node.PANEL_INPUTS \
                    and words[1] in ("open", "close"):
                node.work_panel(words[0], words[1] == "close")
                print(f"rig run: simulated panel: {words[0]} {words[1]}", file=sys.stderr,
                      flush=True)
            else:
                print(one_line(f"rig run: --sim-panel: {line.strip()!r}: expected "
                               f"{'|'.join(node.PANEL_INPUTS)} open|close"), file=sys.stderr,
                      flush=True)
    if node.bench_frame is None:
        raise RigInputError("--sim-panel", "this bench has no safety controller's frame to "
                                           "work")
    threading.Thread(target=read, name="rig-sim-panel", daemon=True).start()


def _say_stale(calibration, who):
    """One console line for a stale calibration in force (--allow-stale-calibration)."""
    if calibration is not None and getattr(calibration, "stale_text", ""):
        print(one_line(f"{who}: warning: calibration stale: {calibration.stale_text}"),
              file=sys.stderr)


def cmd_run(args):
    args.bench = bench_path(args.bench, "--config")
    if args.sim_panel and not args.sim_plant:
        raise RigInputError("--sim-panel", "works the simulated plant's panel: needs "
                                           "--sim-plant")
    from rig.bench.calibration import calibration_for
    from rig.bench.control_socket import SOCKET_NAME, check_control_folder, check_socket_folder
    from rig.bench.daemon import log_file_name
    from rig.bench.operator import StatusConsole
    from rig.config import RigSetup, parse_overrides
    # a scenario drives its profile on any interface: the steering robot of a robot-driven
    # article follows it; on a bench where the profile is the operator's part, its
    # instruction is shown and the run's clock starts when the operator confirms
    scenario = scenario_for(args, args.bench) if args.sim_plant or args.scenario else None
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
    from rig.bench.plan import check_identity, default_station
    operator = args.operator or os.environ.get("USER") or "operator"
    station = args.station or default_station()
    check_identity(args.dut or "none", operator, station)
    unit = {"dut": args.dut, "operator": operator, "station": station}
    duration = args.duration
    if setup.scenario is not None and not args.sim_plant and not setup.article.robot_driven:
        from rig.bench.runner import ConsoleOperator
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
                                  live=live_spec(args), on_live=print_live_url,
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
    if not args.json_lines:
        return _test(args, None)
    # the machine channel has stdout to itself: every line for a person goes to stderr
    from rig.bench.runner import Events
    events = Events(sys.stdout)
    sys.stdout = sys.stderr
    try:
        return _test(args, events)
    finally:
        sys.stdout = events.stream


def _test(args, events):
    from rig.bench.calibration import calibration_for
    from rig.bench.plan import check_identity, default_station, load_plan
    from rig.bench.record import exit_status, out_folder, verdict_text, write_outputs
    from rig.bench.runner import ConsoleOperator, PlanRunner, SimulatedOperator
    from rig.config.station import read_station, results_url
    from rig.results.store import check_url
    operator = args.operator or os.environ.get("USER") or "operator"
    station_file = read_station(args.station_file)
    station = args.station or station_file.name or default_station()
    check_identity(args.dut, operator, station)
    if args.rework is not None:
        from rig.errors import check_text
        check_text(args.rework, "--rework", 500, "why the unit came back: 1 to 500 printable "
                                                 "characters")
    store_url, store_source = results_url(station_file, args.results)
    check_url(store_url, store_source)              # a bad URL before anything runs
    if args.sim and (args.interface or args.channel):
        raise RigInputError("--sim", "the simulated plant runs on a virtual bus of its own: "
                            "no --interface or --channel")
    from rig.cli.args import with_project
    from rig.config.articles import resolve_plan
    with_project()
    plan = load_plan(resolve_plan(args.plan), args.sim, _bench_overrides(args), args.deviation)
    first = plan.steps[0].setup
    calibration = calibration_for(first, args.calibration, args.allow_stale_calibration,
                                  source="--calibration") if not args.sim or args.calibration \
        else None
    if not args.sim and args.out:
        from rig.bench.control_socket import check_socket_folder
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
    if events is not None:
        from rig.bench.runner import ChannelOperator
        who = ChannelOperator(STOP, events)
    else:
        who = SimulatedOperator() if args.sim else ConsoleOperator(STOP)

    def progress(line):
        print(one_line(f"rig test: {line}"), flush=True)
        if events is not None:
            events.emit("progress", text=line)
    runner = PlanRunner(plan, out, args.dut, operator, station, STOP, who,
                        calibration=calibration, realtime=not args.sim,
                        progress=progress if not args.no_progress else None,
                        control_dir=out, rework=args.rework, events=events)
    if events is not None:
        events.emit("plan", run_id=runner.run_id, plan=plan.file.name, file=str(plan.path),
                    sha256=plan.sha256, dut=args.dut,
                    operator=operator, station=station, sim=args.sim, out=str(out),
                    steps=[{"index": st.index, "name": st.spec.name, "kind": st.spec.kind,
                            "instruction": st.instruction, "duration_s": st.duration_s,
                            "measures": [{"key": m.key, "measure": m.measure,
                                          "limit_text": m.limit_text()}
                                         for m in st.spec.measures]}
                           for st in plan.steps])
    record = runner.run()
    write_outputs(plan, record, out, runner.runs)
    # (names and reasons are the plan's text: no control character reaches the terminal)
    for i, st in enumerate(record["steps"], 1):
        print(one_line(f"  {i:2d}. {st['name']:<40} {st['outcome'].upper():<8} "
                       f"{st['reason']}"))
    print(one_line(f"rig test: {verdict_text(record)}: unit {args.dut}, plan "
                   f"{plan.file.name}; {out / 'report.html'}"))
    if events is not None:
        events.emit("verdict", verdict=record["verdict"], text=verdict_text(record),
                    aborted=record["aborted"], report=str(out / "report.html"),
                    record=str(out / "record.json"),
                    steps=[{"name": st["name"], "outcome": st["outcome"],
                            "reason": st["reason"]} for st in record["steps"]])
    stored = _store_run(out, store_url, store_source, args.results, record["artifacts"])
    if events is not None:
        events.emit("stored", **stored)
    return exit_status(record["verdict"])


def _store_run(out, url, source, given, hashed):
    """The run into the results store, once its folder is complete (hashed: its files'
    hashes as the record has them, made by this process a moment ago: not made again). A
    store that is down, full or refuses it loses nothing: the folder is the record, and
    one line says how to add it later."""
    import shlex

    from rig.results.store import ResultsStore, StoreUnavailable, parse_url, shown
    again = f"rig results import {shlex.quote(str(out))}" + (
        f" --results {shlex.quote(shown(parse_url(given, '--results')))}" if given else "")
    try:
        with ResultsStore.open(url, source) as store:
            new = store.add(out, hashed=hashed)
            print(one_line(f"rig test: {'in' if new else 'already in'} the results store "
                           f"{store.where}"))
            return {"stored": True, "where": store.where}
    except (StoreUnavailable, RigInputError) as exc:
        why = str(exc)
    except Exception as exc:  # noqa: BLE001 (the verdict stands whatever the store did)
        why = f"{type(exc).__name__}: {exc}"
    print(one_line(f"rig test: not in the results store ({why}); the folder is the "
                   f"record: {again}"), file=sys.stderr)
    return {"stored": False, "why": one_line(why), "again": again}


def cmd_ctl(args):
    from rig.bench.control_client import send_request
    from rig.bench.control_socket import SOCKET_NAME
    path = Path(args.socket) if args.socket else Path(args.dir) / SOCKET_NAME
    reply = send_request(path, args.request, args.ttl, args.daemon_user)
    if args.json:
        print_json(reply)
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
    args.bench = bench_path(args.bench, "--config")
    from rig.bench.calibration import (
        RestSampler,
        calibration_for,
        check_made_by,
        tare_offsets,
        write_calibration,
    )
    from rig.bench.daemon import log_file_name
    from rig.config import SHIPPED_CONFIG, RigSetup, parse_overrides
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
    if not args.calibration and out.resolve().is_relative_to(SHIPPED_CONFIG.resolve()):
        # the shipped configuration is the package's (site-packages, or the repository's
        # tracked files), never a bench's own calibration
        raise RigInputError("--calibration", f"{setup.bench_path.parent} is the shipped "
                            f"configuration, not a bench's own: give --calibration FILE, or "
                            f"copy that folder and run with --config on the copy")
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
    args.bench = bench_path(args.bench, "--config")
    from rig.canbus.canio import open_bus
    from rig.config import RigSetup, parse_overrides
    from rig.sim.plant_runner import PlantRunner
    setup = RigSetup(args.bench, scenario_for(args, args.bench),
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


def add_parsers(sub):
    """This group's commands, added to the parser's subcommands."""
    p = sub.add_parser("run", help="the bench daemon: control loop on a real clock against "
                                   "the configured CAN bus, logging to MCAP")
    p.add_argument("--config", dest="bench", help="bench setup TOML, or an article's name "
                   "(default: the default article's bench)")
    p.add_argument("--duration", type=SECONDS, help="stop after this many seconds")
    p.add_argument("--log-dir", help="folder for rig-YYYYmmdd-HHMMSS.mcap (default: log.directory)")
    p.add_argument("--interface", help="override can.interface")
    p.add_argument("--channel", help="override can.channel")
    p.add_argument("--sim-plant", action="store_true",
                   help="run the simulated plant in this process on the virtual bus (no rig)")
    p.add_argument("--sim-panel", action="store_true",
                   help="with --sim-plant: work the simulated bench's safety inputs from "
                        "standard input, a line each: estop|enable|door open|close")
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
    add_live_args(p)
    p.set_defaults(func=cmd_run)

    p = sub.add_parser("test", help="a test plan against one unit: a verdict per step, a "
                       "record, JUnit and an HTML report (on the bench, or --sim)")
    p.add_argument("plan", help="plan TOML, or ARTICLE/NAME (the article's plans/NAME.toml)")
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
    p.add_argument("--json-lines", action="store_true",
                   help="a station's machine channel: the run's events on stdout, one strict "
                        "JSON object a line, the operator's answers to its prompts on stdin "
                        "(also with --sim); the console's lines go to stderr")
    p.add_argument("--rework", metavar="NOTE",
                   help="why the unit is tested again (a retest after rework): in the "
                        "record and the results store")
    from rig.cli.results import add_store_args
    add_store_args(p)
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
    p.add_argument("--config", dest="bench", help="bench setup TOML, or an article's name "
                   "(default: the default article's bench)")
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
    p.add_argument("--config", dest="bench", help="bench setup TOML, or an article's name "
                   "(default: the default article's bench)")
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
