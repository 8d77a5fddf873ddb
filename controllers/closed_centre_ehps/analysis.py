"""`rig analyze` of the closed-centre rig (the article's ANALYSIS): margins table, Bode and
margin plots, prediction vs replay, pre-filter design. Parameters from the same config files
as the plant and controllers."""
import math
import sys
from pathlib import Path

from rig.errors import RigInputError
from rig.strict_json import dumps as strict_dumps
from rig_controllers.closed_centre_ehps.linear import (
    PAPER_CASES,
    SteeringLoopModel,
    bode_plot,
    design_prefilter,
    margin_plot,
    margin_table,
    margin_text,
    torque_at_pressure,
)


def print_margins(rows, out=None):
    w = (out or sys.stdout).write
    w(f"{'case':<46} {'T/Nm':>6} {'p_L/bar':>8} {'amplitude margin':>18} {'phase margin':>13}"
      f" {'f180/Hz':>8}  verdict\n")
    for r in rows:
        pm = r["phase_margin_deg"]
        w(f"{r['case']:<46} {r['torque_nm']:6.2f} {r['load_pressure_bar']:8.1f} {margin_text(r):>18}"
          f" {(f'{pm:+.0f} deg') if math.isfinite(pm) else 'none':>13} "
          f"{r['phase_crossover_hz']:8.1f}  {'stable' if r['stable'] else 'UNSTABLE'}\n")


def run(setup, args):
    """`rig analyze` of the closed-centre rig: the margins table (or JSON), its plots, the
    pre-filter design, or the prediction against replays."""
    if args.compare_replays:
        return compare_replays(setup, args)
    if getattr(args, "patches", "free") != "free":
        raise RigInputError("--patches", "only for the hps_variable_ratio modal analysis")
    model = SteeringLoopModel(setup, load="spring" if args.ideal_spring else "cylinder")
    if args.design_prefilter:
        curves = setup.tables["boost_curves"]
        if args.boost_curve not in curves:
            raise RigInputError("--boost-curve", f"no boost curve {args.boost_curve!r}; "
                                                 f"known: {', '.join(sorted(curves))}")
        f, m, t = design_prefilter(model, boost_curve=args.boost_curve,
                                   min_margin_db=args.min_margin_db)
        if f is None:
            print(f"no first-order pre-filter keeps {args.min_margin_db:g} dB on the "
                  f"{args.boost_curve} boost curve (worst {m:.1f} dB at {t:.2f} Nm even at 1 Hz)")
            return 1
        print(f"fastest first-order pre-filter for the {args.boost_curve} boost curve with an "
              f"amplitude margin of at least {args.min_margin_db:g} dB: {f:.1f} Hz "
              f"(worst margin {m:.1f} dB at {t:.2f} Nm)")
        print(f"replay it with: rig replay SCENARIO --out F.mcap --set controller.prefilter=lowpass "
              f"--set controller.prefilter_break_hz={f:.1f} --set controller.boost_curve="
              f"{args.boost_curve}")
        return 0
    rows = margin_table(model)
    if args.json:
        sys.stdout.write(strict_dumps(rows, indent=1) + "\n")
    else:
        print_margins(rows)
    if args.plot_dir:
        d = Path(args.plot_dir)
        load = "ideal spring load" if args.ideal_spring else "load cylinder under force control"
        margin_plot(rows, d / "margins.png", f"Steering-loop amplitude margin against torque "
                                             f"({load})")
        level = {c.name: torque_at_pressure(model, c, 60e5) for c in PAPER_CASES}
        bode_plot(model, PAPER_CASES, level, d / "bode_60bar.png",
                  f"Open loop of the steering system at 60 bar load pressure ({load}); "
                  f"cf. Fig. 9, 10")
        from rig_controllers.closed_centre_ehps.linear import paper_figures
        names = ["margins.png", "bode_60bar.png"] + paper_figures(model, d)
        print(f"plots written to {d}: {', '.join(names)}", file=sys.stderr)
    return 0


def compare_replays(setup, args):
    """--compare-replays DIR: replay each configuration and put the linear verdict beside
    the replay's at each torque level."""
    from rig.cli.args import print_json, scenario_for
    from rig_controllers.closed_centre_ehps.prediction import agreement, predict_and_replay
    scenario = scenario_for(args, setup.bench_path)
    rows = predict_and_replay(setup.bench_path, scenario, args.compare_replays,
                              extra=args.overrides,
                              progress=lambda m: print(m, file=sys.stderr, flush=True))
    if args.json:
        print_json(rows)
        return 0
    print(f"{'case':<46} {'T/Nm':>6} {'p_L/bar':>8} {'linear':>9} {'replay env/bar':>15}  ")
    for r in rows:
        env = r["replay_envelope_bar"]
        print(f"{r['case']:<46} {r['torque_nm']:6.2f} {r['load_pressure_bar']:8.1f} "
              f"{'stable' if r['linear_stable'] else 'UNSTABLE':>9} "
              f"{(f'{env:.2f}') if env == env else '-':>15}  {agreement(r)}")
    return 0
