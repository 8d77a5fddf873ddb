"""Linear prediction against replay: for each configuration and torque level, the linear
verdict (closed-loop right-half-plane poles of the steering loop) beside what the replay of
the 25 deg sine did at that torque level (oscillation envelope of the load pressure in the
0.1 s windows whose mean |torsion-bar torque| is within +-0.5 Nm of the level)."""
from pathlib import Path

import numpy as np

from rig.config import RigSetup, parse_overrides
from rig.logs.columns import open_log
from rig.logs.signals import OSCILLATION_THRESHOLD_BAR, load_pressure_oscillation
from rig.sim.replay import replay
from rig_controllers.closed_centre_ehps.linear import PAPER_CASES, SteeringLoopModel

TORQUE_BAND_NM = 0.5


def case_overrides(case):
    if case.mode == "open_centre":
        return ["controller.mode=open_centre"]
    return [f"controller.prefilter={case.prefilter}",
            f"controller.prefilter_break_hz={case.break_hz}",
            f"controller.boost_curve={case.boost_curve}"]


def replay_envelope_by_torque(log):
    """(mean |T| per window, envelope per window in bar) from a replay log, after the
    manoeuvre's start."""
    t, env, level = load_pressure_oscillation(log, "torsion_bar_torque_nm", 1.0)
    keep = t >= 0.3
    return level[keep], env[keep]


def predict_and_replay(bench, scenario, out_dir, extra=(), cases=PAPER_CASES, progress=None):
    rows = []
    for i, case in enumerate(cases, 1):
        if progress:
            progress(f"[{i}/{len(cases)}] {case.name}")
        setup = RigSetup(bench, scenario, parse_overrides(case_overrides(case) + list(extra)))
        model = SteeringLoopModel(setup)
        path = Path(out_dir) / f"predict_{i}.mcap"
        replay(setup, path)
        level, env = replay_envelope_by_torque(open_log(path))
        for t in model.torque_levels(case):
            lin = model.margins(case, t)
            sel = np.abs(level - t) <= TORQUE_BAND_NM
            rep_env = float(env[sel].max()) if sel.any() else float("nan")
            rows.append({
                "case": case.name, "torque_nm": t,
                "load_pressure_bar": model.valve_of(case).load_pressure(t) / 1e5,
                "amplitude_margin_db": lin["amplitude_margin_db"],
                "open_loop_rhp_poles": lin["open_loop_rhp_poles"],
                "linear_stable": lin["stable"],
                "replay_envelope_bar": rep_env,
                "replay_stable": None if not sel.any() else rep_env <= OSCILLATION_THRESHOLD_BAR,
            })
    return rows


def agreement(row):
    if row["replay_stable"] is None:
        return "not reached"
    return "agree" if row["replay_stable"] == row["linear_stable"] else "DISAGREE"
