"""The measures a sweep computes on each run's log (and the replay's own counts). Each says
which logs it serves: a measure whose signals a log lacks is None with the run's reason,
not a crash.

Oscillation measures are the ones of tools/logs/signals.py (load pressure high-passed at 15 Hz,
RMS in 0.1 s windows: the measure of the paper's four cases); comfort measures are those of
tools/analysis/comfort.py (ISO 2631-1 W_d, the wheel loader's seat).
"""
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Measure:
    fn: object
    numeric: bool = True
    doc: str = ""
    params: tuple = ()          # the arguments a test plan gives it (torque_nm, branch, ...)
    bench: bool = True          # False: needs the simulated plant's truth (/plant/truth),
    #                             which no bench log has


def _series(log, topic, field):
    """(t_s, SI values) of one field of a topic, or LookupError naming what is missing."""
    from tools.logs.mcap_log import series
    t, x = series(log, topic, (field,))
    return t, x[field]


def _sensor(log, field):
    return _series(log, "/rig/sensors", field)


def _truth(log, field):
    return _series(log, "/plant/truth", field)


def _rate(t):
    return (len(t) - 1) / (t[-1] - t[0])


def oscillation_envelope_bar(log, result):
    from tools.logs.signals import oscillation_envelope
    t, p = _sensor(log, "load_pressure_pa")
    return float(np.max(oscillation_envelope(p * 1e-5, _rate(t))[1]))


def oscillation_frequency_hz(log, result):
    from tools.logs.signals import dominant_frequency
    t, p = _sensor(log, "load_pressure_pa")
    return dominant_frequency(p * 1e-5, _rate(t))


def peak_load_pressure_bar(log, result):
    _, p = _sensor(log, "load_pressure_pa")
    return float(np.max(np.abs(p)) * 1e-5)


def _step(log):
    from tools.logs.signals import step_response
    t, p = _sensor(log, "load_pressure_pa")
    try:
        return step_response(t, p)
    except ValueError as exc:
        raise LookupError(f"no step response: {exc}") from None


def step_rise_time_s(log, result):
    return _step(log)["rise_time_s"]


def step_overshoot_percent(log, result):
    return _step(log)["overshoot_percent"]


def weighted_lateral_rms_m_s2(log, result):
    from tools.analysis.comfort import comfort
    t, a = _truth(log, "seat_lateral_acceleration_m_s2")
    return comfort(a, _rate(t))["weighted_rms_m_s2"]


def max_running_rms_m_s2(log, result):
    from tools.analysis.comfort import comfort
    t, a = _truth(log, "seat_lateral_acceleration_m_s2")
    return comfort(a, _rate(t))["max_running_rms_m_s2"]


def _torque(log):
    """The driver's torque as the article measures it: the torsion bar's where the bench
    has that sensor (the closed-centre rig), else the steering wheel's."""
    ch = log.channels.get("/rig/sensors")
    fields = ch.fields if ch is not None else ()
    name = "torsion_bar_torque_nm" if "torsion_bar_torque_nm" in fields else \
        "steering_wheel_torque_nm"
    return _sensor(log, name)


def _at(t, x, y, x0, branch, what):
    from tools.logs.signals import value_at_crossing
    try:
        return value_at_crossing(t, x, y, x0, branch)
    except ValueError as exc:
        raise LookupError(f"{what} {exc}") from None


def load_pressure_at_torque_bar(log, result, torque_nm, branch):
    """A boost-curve point: load pressure where the driver's torque passes torque_nm on
    the rising or falling branch."""
    t, tau = _torque(log)
    _, p = _sensor(log, "load_pressure_pa")
    return _at(t, tau, p * 1e-5, torque_nm, branch, "the driver's torque")


def boost_hysteresis_bar(log, result, torque_nm):
    """The boost curve's hysteresis at torque_nm: load pressure on the rising branch less
    that on the falling branch, in absolute value."""
    return abs(load_pressure_at_torque_bar(log, result, torque_nm, "rising")
               - load_pressure_at_torque_bar(log, result, torque_nm, "falling"))


def wheel_torque_at_rack_force_nm(log, result, force_n, branch):
    """The driver's torque where the rack force (the load cylinder's, as the bench measures
    it) passes force_n on the rising or falling branch."""
    t, f = _sensor(log, "load_cylinder_force_n")
    _, tau = _torque(log)
    return _at(t, f, tau, force_n, branch, "the rack force")


def _end_stop(log):
    from tools.analysis.end_stop import hold_measures
    return hold_measures(log)


def _linear(setup):
    """The closed-centre linear analysis of the run's configuration (eq 15-35): stable at
    every torque level, and the smallest amplitude margin (dB)."""
    if setup.article_name != "closed_centre_ehps":
        raise LookupError("the linear analysis is of the closed-centre rig")
    from tools.analysis.linear import LoopCase, SteeringLoopModel
    c = setup.bench.controller
    case = LoopCase("run", mode=c.mode, prefilter=c.prefilter, break_hz=c.prefilter_break_hz,
                    boost_curve=c.boost_curve)
    model = SteeringLoopModel(setup)
    rows = [model.margins(case, t) for t in model.torque_levels(case)]
    margins = [r["amplitude_margin_db"] for r in rows if r.get("amplitude_margin_db") is not None]
    return all(r["stable"] for r in rows), (min(margins) if margins else None)


MEASURES = {
    "oscillation_envelope_bar": Measure(oscillation_envelope_bar,
                                        doc="largest 0.1 s envelope of the load pressure"),
    "oscillation_frequency_hz": Measure(oscillation_frequency_hz,
                                        doc="dominant frequency of the high-passed load pressure"),
    "peak_load_pressure_bar": Measure(peak_load_pressure_bar, doc="max |load pressure|"),
    "step_rise_time_s": Measure(step_rise_time_s, doc="10-90 % rise of the load pressure "
                                                       "after its step (step scenarios)"),
    "step_overshoot_percent": Measure(step_overshoot_percent,
                                      doc="overshoot of the load pressure after its step"),
    "fault_events": Measure(lambda log, r: r.fault_count, doc="faults the loop counted"),
    "final_state": Measure(lambda log, r: r.final_state, numeric=False,
                           doc="supervisor state at the end"),
    "weighted_lateral_rms_m_s2": Measure(weighted_lateral_rms_m_s2, bench=False,
                                         doc="ISO 2631-1 W_d RMS at the seat (wheel loader)"),
    "max_running_rms_m_s2": Measure(max_running_rms_m_s2, bench=False,
                                    doc="ISO 2631-1 maximum running RMS, 1 s (wheel loader)"),
    "load_pressure_at_torque_bar": Measure(load_pressure_at_torque_bar,
                                           params=("torque_nm", "branch"),
                                           doc="a boost-curve point: load pressure where the "
                                               "driver's torque passes torque_nm, rising or "
                                               "falling"),
    "boost_hysteresis_bar": Measure(boost_hysteresis_bar, params=("torque_nm",),
                                    doc="|rising - falling| load pressure at torque_nm"),
    "wheel_torque_at_rack_force_nm": Measure(wheel_torque_at_rack_force_nm,
                                             params=("force_n", "branch"),
                                             doc="the driver's torque where the rack force "
                                                 "passes force_n, rising or falling"),
    "wheel_oscillation_rad_s": Measure(lambda log, r: _end_stop(log)["amplitude_rad_s"],
                                       doc="peak-to-peak of the 2 Hz high-passed steering-"
                                           "wheel speed over the last second (end-stop unit)"),
    "wheel_oscillation_hz": Measure(lambda log, r: _end_stop(log)["frequency_hz"],
                                    doc="its dominant frequency, where it oscillates"),
    "wheel_mean_speed_rad_s": Measure(lambda log, r: _end_stop(log)["mean_speed_rad_s"],
                                      doc="mean steering-wheel speed over the last second "
                                          "(about 0: the end stop holds the wheel)"),
    "linear_verdict": Measure(lambda log, r, setup: "stable" if _linear(setup)[0] else "unstable",
                              numeric=False, doc="closed-centre linear analysis at the run's "
                                                 "settings, every torque level"),
    "linear_min_margin_db": Measure(lambda log, r, setup: _linear(setup)[1],
                                    doc="smallest amplitude margin of that analysis"),
}


def measure(name, log, result, setup, **args):
    """One measure's value: (value, None), or (None, the reason the log cannot give it)."""
    m = MEASURES[name]
    fn = m.fn
    try:
        if m.params:
            return fn(log, result, **args), None
        return (fn(log, result, setup) if fn.__code__.co_argcount == 3
                else fn(log, result)), None
    except LookupError as exc:
        return None, str(exc)


def compute(names, log, result, setup):
    out = {}
    for name in names:
        out[name], reason = measure(name, log, result, setup)
        if reason is not None:
            out[f"{name}_reason"] = reason
    return out
