"""The simulation and study commands: `rig articles`, `rig replay`, `rig sweep`,
`rig analyze`.
"""
import os
import sys
import time
from pathlib import Path

from rig.cli.args import (
    SCHEDULER,
    WORKERS,
    add_config_args,
    add_live_args,
    bench_for,
    bench_path,
    live_spec,
    number,
    print_json,
    print_live_url,
    progress_wanted,
    scenario_for,
)
from rig.errors import RigInputError, one_line


def cmd_articles(args):
    from rig.config import RigSetup, article_folder, known_articles
    from rig.config.articles import add_project
    project = Path(args.project) if args.project is not None else Path.cwd()
    if args.project is not None and not project.is_dir():
        raise RigInputError("--project", f"{project} is not an existing folder")
    add_project(project)            # a project folder's own articles, listed beside
    if args.new is not None:
        from rig.config.new_article import create_article
        written = create_article(args.new, project, known_articles())
        for folder in written:
            print(f"wrote {_shown(folder)}/")
        print(f"replay it: rig replay {_shown(project / 'config' / args.new)}/scenarios/"
              f"step.toml --out {args.new}.mcap")
        return 0
    rows = []
    for name in known_articles():
        folder = article_folder(name)
        if folder is None:
            continue                  # packages without a configuration folder
        bench = folder / "bench.toml"
        setup = RigSetup(bench)
        scenarios = sorted(p.stem for p in (bench.parent / "scenarios").glob("*.toml"))
        a = setup.bench.article
        rows.append({"article": a.name, "description": a.description,
                     "bench": _shown(bench),
                     "frames": [f.name for f in setup.codec.frames],
                     "bus_load_percent": round(100 * setup.bus_load, 1),
                     "rate_hz": setup.bench.loop.rate_hz, "scenarios": scenarios})
    if args.json:
        print_json(rows)
        return 0
    for r in rows:
        print(f"{r['article']:<24} {r['description']} [{r['bench']}; {r['rate_hz']:g} Hz, "
              f"bus load {r['bus_load_percent']:.1f} %; scenarios: {', '.join(r['scenarios'])}]")
    return 0


def _shown(path):
    """A path as a person reads it: relative to the working directory where it lies
    under it, else absolute."""
    path = Path(path).resolve()
    try:
        return str(path.relative_to(Path.cwd().resolve()))
    except ValueError:
        return str(path)


def cmd_replay(args):
    from rig.logs.writer import start_writer
    start_writer()          # its interpreter start overlaps this one's imports and set-up
    from rig.config import RigSetup, parse_overrides
    from rig.outputs import check_output_path
    from rig.sim.replay import replay
    out = check_output_path(args.out, "--out")
    if args.can_log is not None:
        return _open_loop(args, out)
    if args.scenario is None:
        raise RigInputError("scenario", "give a scenario TOML (or --can-log TRACE for an "
                                        "open-loop replay of a recorded trace)")
    if args.json:
        raise RigInputError("--json", "only with --can-log (the comparison with the trace)")
    live = live_spec(args)
    if args.sweep_mode:
        for given, opt in ((args.pace, "--pace"), (live, "--live")):
            if given is not None:
                raise RigInputError("--sweep-mode", f"not with {opt}, which needs the frames "
                                                    f"on a bus")
    setup = RigSetup(bench_for(args), scenario_for(args, None), parse_overrides(args.overrides))
    calibration = None
    if args.calibration is not None:
        from rig.bench.calibration import calibration_for
        calibration = calibration_for(setup, args.calibration, allow_stale=True,
                                      source="--calibration")
    t0 = time.perf_counter()
    r = replay(setup, out, progress=progress_wanted(args),
               live=live, on_live=print_live_url, pace=args.pace, calibration=calibration,
               sweep_mode=args.sweep_mode)
    wall = time.perf_counter() - t0
    sim = r.cycles * setup.period_s
    lost = sum(r.plant_sent.values()) - sum(r.loop_accepted.values()) - sum(r.loop_rejected.values())
    print(f"replayed {setup.scenario.name}: {sim:g} s simulated in {wall:.2f} s "
          f"({sim / wall:.1f}x real time), {r.cycles} cycles, bus load "
          f"{100 * setup.bus_load:.1f} %, {sum(r.plant_sent.values())} frames to the rig "
          f"({sum(r.loop_rejected.values())} rejected, {lost} unaccounted), "
          f"final state {r.final_state}; log {out}")
    if r.fallback:
        print(f"the sweep mode ran in lockstep instead: {r.fallback}")
    from rig.kernels import ledger_volumes
    cavitated = {k: v["cavitated"] for k, v in ledger_volumes(r.oil_ledger)[1].items()
                 if v["cavitated"] > 0.0}
    if cavitated:
        print("the plant cavitated: its clamp at zero pressure created "
              + ", ".join(f"{v * 1e6:.2f} cm3 of oil in {k}" for k, v in cavitated.items())
              + " (a mass balance error of the model; python -m rig.studies.oil_balance)")
    return 0


def _open_loop(args, out):
    from rig.config import RigSetup, parse_overrides
    from rig.sim.open_loop import open_loop_replay
    if args.scenario is not None:
        raise RigInputError("--can-log", "a trace replaces the scenario: give one or the other")
    for opt in ("live", "pace"):
        if getattr(args, opt):
            raise RigInputError("--" + opt, "not with --can-log (the trace has its own timing)")
    if args.sweep_mode:
        raise RigInputError("--sweep-mode", "not with --can-log (the trace's frames are the "
                                            "replay)")
    setup = RigSetup(bench_path(args.bench), None, parse_overrides(args.overrides))
    t0 = time.perf_counter()
    r = open_loop_replay(setup, args.can_log, out,
                         progress=progress_wanted(args))
    wall = time.perf_counter() - t0
    summary = {"trace": args.can_log, "log": str(out), "cycles": r.cycles,
               "sensor_frames": r.sensor_frames, "recorded_commands": r.recorded_commands,
               "compared": r.compared, "identical": r.identical,
               "first_difference_s": r.first_difference_s, "max_difference": r.max_difference,
               "wall_s": round(wall, 3)}
    if args.json:
        print_json(summary)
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


def cmd_sweep(args):
    from rig.studies.sweep import run_sweep
    if args.workers is not None and args.scheduler:
        raise RigInputError("--workers", "goes with the local cluster, not --scheduler")
    # a sweep's rows go to a results store only where one is named (--results, or a station
    # file's): a study is no unit's test, and the user's own store is for those
    from rig.config.station import read_station, results_url
    station = read_station(args.station_file)
    store_url = None
    if args.results is not None or station.results_url is not None:
        from rig.results.store import check_url
        store_url, store_source = results_url(station, args.results)
        check_url(store_url, store_source)          # a bad URL before anything runs
    from rig.cli.args import with_project
    from rig.config.articles import resolve_sweep
    with_project()                  # the working directory's own articles and measures
    args.sweep = resolve_sweep(args.sweep, "sweep")
    out = Path(args.out or Path("runs") / ("sweep-" + Path(args.sweep).stem))
    sw, plan, rows = run_sweep(args.sweep, out, scheduler=args.scheduler, workers=args.workers,
                               resume=args.resume,
                               progress=progress_wanted(args))
    counts = {k: sum(r["status"] == k for r in rows) for k in ("passed", "failed", "error")}
    print(f"sweep {sw.name}: {len(rows)} runs, {counts['passed']} passed, {counts['failed']} "
          f"failed, {counts['error']} errors; results in {out} (results.csv, results.json, "
          f"junit.xml)")
    for r in rows:
        if r["status"] != "passed":
            print(f"  {r['index']:4d} {r['status']}: {r['reason'][:160]}")
    if store_url is not None:
        from rig.bench.plan import default_station
        _store_sweep(out, store_url, store_source, station.name or default_station())
    return 0


def _store_sweep(out, url, source, station):
    """The sweep's rows into the results store; a store that is away loses nothing (the
    folder is the record: rig results import adds it later)."""
    from rig.results.store import ResultsStore, StoreUnavailable
    try:
        with ResultsStore.open(url, source) as store:
            n = store.add_sweep(out, station)
            print(one_line(f"sweep: {n} runs into the results store {store.where}"))
    except (StoreUnavailable, RigInputError) as exc:
        print(one_line(f"sweep: not in the results store ({exc}); rig results import "
                       f"{out} adds it later"), file=sys.stderr)


def cmd_analyze(args):
    from rig.config import RigSetup, parse_overrides
    from rig.studies import analyze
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
    args.bench = bench_path(args.bench)
    setup = RigSetup(args.bench, None, parse_overrides(args.overrides))
    return analyze.analysis_for(setup)(setup, args)


def add_parsers(sub):
    """This group's commands, added to the parser's subcommands."""
    p = sub.add_parser("articles", help="the test articles the rig hosts, one line each")
    p.add_argument("--json", action="store_true", help="as JSON")
    p.add_argument("--new", metavar="NAME", help="write a new article's skeleton (a "
                   "first-order plant, a PI loop, one measurement, one command) under "
                   "plant_models/NAME/, controllers/NAME/ and config/NAME/ of the project "
                   "folder")
    p.add_argument("--project", metavar="DIR", help="a project folder of a lab's own "
                   "articles (plant_models/, controllers/, config/), listed beside the "
                   "shipped ones; --new writes there (default: the working directory)")
    p.set_defaults(func=cmd_articles)

    p = sub.add_parser("replay", help="replay a scenario against the simulated plant on a "
                                      "virtual CAN bus, in lockstep virtual time")
    p.add_argument("scenario", nargs="?", help="scenario TOML, an article's name (its default "
                   "scenario) or ARTICLE/NAME (its scenarios/NAME.toml)")
    p.add_argument("--out", required=True, help="MCAP log to write")
    p.add_argument("--can-log", metavar="TRACE", help="open loop: feed the sensor frames of a "
                   "recorded trace (.blf .asc .log .trc .mf4) to the controller with their "
                   "recorded timing, and log its commands beside the recorded ones")
    p.add_argument("--json", action="store_true", help="with --can-log: the comparison as JSON")
    p.add_argument("--calibration", help="apply a bench calibration file in the loop, as the "
                                         "daemon does (the study of a calibration's effect)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--sweep-mode", action="store_true", help="hand each frame from plant "
                   "node to loop and back without the bus, as its receiver would take it "
                   "(a sweep's replays): the same log, in about two thirds of the time; "
                   "where a frame would be rejected, the replay runs again in lockstep")
    p.add_argument("--pace", type=number("pace", lo=0.0, hi=1000.0, lo_open=True),
                   help="simulated seconds per wall second (1: real time, to watch it live); "
                        "default: as fast as it runs")
    add_live_args(p)
    add_config_args(p)
    p.set_defaults(func=cmd_replay)

    p = sub.add_parser("sweep", help="many replays on a Dask cluster (local by default): a grid "
                                     "or list of overrides, measures and limits per run")
    p.add_argument("sweep", help="sweep TOML, or the name of a shipped sweep (its sweeps/NAME.toml, "
                   "e.g. smoke)")
    p.add_argument("--out", help="results folder (default: runs/sweep-NAME)")
    p.add_argument("--scheduler", type=SCHEDULER,
                   help="address of an existing Dask scheduler, tcp://HOST:PORT")
    p.add_argument("--workers", type=WORKERS,
                   help="local worker processes, 1-64 (default: cores, at most 4)")
    p.add_argument("--resume", action="store_true", help="finish a sweep in --out: run only "
                                                         "what has no row yet")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    from rig.cli.results import add_store_args
    add_store_args(p)
    p.set_defaults(func=cmd_sweep)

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
                   help="for a modal analysis: contact patches free (the "
                        "paper's K) or held by static friction")
    p.add_argument("--compare-replays", metavar="DIR",
                   help="replay each configuration (logs in DIR) and put the linear verdict "
                        "beside the replay's at each torque level")
    p.add_argument("--scenario", help="scenario for --compare-replays (default: the "
                                      "article's default scenario)")
    add_config_args(p)
    p.set_defaults(func=cmd_analyze)
