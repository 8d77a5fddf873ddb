"""The measures a sweep computes on each run's log (and the replay's own counts). Each says
which logs it serves: a measure whose signals a log lacks is None with the run's reason,
not a crash.

Oscillation measures are the ones of rig/logs/signals.py (load pressure high-passed at 15 Hz,
RMS in 0.1 s windows: the measure of the paper's four cases). An article adds its own
(MEASURES in its packages: the wheel loader's seat comfort, the end-stop unit's wheel
oscillation, the closed-centre rig's linear analysis at a run's settings).
"""
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Measure:
    """A measure of a run's log: fn(log, result[, setup], **params). An article declares
    its own in its packages' MEASURES, with fn as "module:function" so that nothing of it is
    imported until a run asks for the measure."""
    fn: object
    numeric: bool = True
    doc: str = ""
    params: tuple = ()          # the arguments a test plan gives it (torque_nm, branch, ...)
    bench: bool = True          # False: needs the simulated plant's truth (/plant/truth),
    #                             which no bench log has

    @property
    def function(self):
        if not isinstance(self.fn, str):
            return self.fn
        import importlib
        module, _, name = self.fn.partition(":")
        return getattr(importlib.import_module(module), name)


def limit_bounds(lim):
    """(lo, hi) of a numeric limit, {min, max} or {ref, tol} (a side not given: None)."""
    if lim.get("ref") is not None and lim.get("tol") is not None:
        return lim["ref"] - lim["tol"], lim["ref"] + lim["tol"]
    return lim.get("min"), lim.get("max")


def meets_limit(value, lim):
    """Whether a measure's value meets its limit: {equals} by equality, {min, max} or
    {ref, tol} inclusive at its bounds (OpenHTF's in_range, which judges a plan's
    measures); a value that is none or no number never meets a numeric limit. What a
    sweep's verdict, and an import's check of a record's outcomes, both apply."""
    if lim.get("equals") is not None:
        return value == lim["equals"]
    if not isinstance(value, (int, float)) or isinstance(value, bool):
        return False
    lo, hi = limit_bounds(lim)
    return (lo is None or value >= lo) and (hi is None or value <= hi)


def series_of(log, topic, field):
    """(t_s, SI values) of one field of a topic, or LookupError naming what is missing."""
    from rig.logs.reader import series
    t, x = series(log, topic, (field,))
    return t, x[field]


def sensor_series(log, field):
    return series_of(log, "/rig/sensors", field)


def truth_series(log, field):
    return series_of(log, "/plant/truth", field)


def sample_rate_hz(t):
    return (len(t) - 1) / (t[-1] - t[0])


def oscillation_envelope_bar(log, result):
    from rig.logs.signals import oscillation_envelope
    t, p = sensor_series(log, "load_pressure_pa")
    return float(np.max(oscillation_envelope(p * 1e-5, sample_rate_hz(t))[1]))


def oscillation_frequency_hz(log, result):
    from rig.logs.signals import dominant_frequency
    t, p = sensor_series(log, "load_pressure_pa")
    return dominant_frequency(p * 1e-5, sample_rate_hz(t))


def peak_load_pressure_bar(log, result):
    _, p = sensor_series(log, "load_pressure_pa")
    return float(np.max(np.abs(p)) * 1e-5)


def _step(log):
    from rig.logs.signals import step_response
    t, p = sensor_series(log, "load_pressure_pa")
    try:
        return step_response(t, p)
    except ValueError as exc:
        raise LookupError(f"no step response: {exc}") from None


def step_rise_time_s(log, result):
    return _step(log)["rise_time_s"]


def step_overshoot_percent(log, result):
    return _step(log)["overshoot_percent"]


def _torque(log):
    """The driver's torque as the article measures it: the torsion bar's where the bench
    has that sensor (the closed-centre rig), else the steering wheel's."""
    ch = log.channels.get("/rig/sensors")
    fields = ch.fields if ch is not None else ()
    name = "torsion_bar_torque_nm" if "torsion_bar_torque_nm" in fields else \
        "steering_wheel_torque_nm"
    return sensor_series(log, name)


def _at(t, x, y, x0, branch, what):
    from rig.logs.signals import value_at_crossing
    try:
        return value_at_crossing(t, x, y, x0, branch)
    except ValueError as exc:
        raise LookupError(f"{what} {exc}") from None


def load_pressure_at_torque_bar(log, result, torque_nm, branch):
    """A boost-curve point: load pressure where the driver's torque passes torque_nm on
    the rising or falling branch."""
    t, tau = _torque(log)
    _, p = sensor_series(log, "load_pressure_pa")
    return _at(t, tau, p * 1e-5, torque_nm, branch, "the driver's torque")


def boost_hysteresis_bar(log, result, torque_nm):
    """The boost curve's hysteresis at torque_nm: load pressure on the rising branch less
    that on the falling branch, in absolute value."""
    return abs(load_pressure_at_torque_bar(log, result, torque_nm, "rising")
               - load_pressure_at_torque_bar(log, result, torque_nm, "falling"))


def wheel_torque_at_rack_force_nm(log, result, force_n, branch):
    """The driver's torque where the rack force (the load cylinder's, as the bench measures
    it) passes force_n on the rising or falling branch."""
    t, f = sensor_series(log, "load_cylinder_force_n")
    _, tau = _torque(log)
    return _at(t, f, tau, force_n, branch, "the rack force")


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
}


def measures_of(article):
    """{name: Measure} of a run of this article (rig.config.articles.Article): the rig's
    own and the article's."""
    return {**MEASURES, **article.measures}


def every_measure():
    """{name: Measure} of every known article's runs (a sweep's measures are checked
    against these before its runs are known)."""
    from rig.config.articles import article, known_articles
    out = dict(MEASURES)
    for name in known_articles():
        out.update(article(name, "measures").measures)
    return out


def measure(name, log, result, setup, **args):
    """One measure's value: (value, None), or (None, the reason the log cannot give it)."""
    m = measures_of(setup.article).get(name)
    if m is None:
        return None, f"{name} is not a measure of article {setup.article_name}"
    fn = m.function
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
