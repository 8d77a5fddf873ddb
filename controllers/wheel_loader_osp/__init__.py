"""Test article `wheel_loader_osp`, the controller (paper: osp-active-damping-wheel-loader):
active damping on the EHi valve by pressure-gradient feedback (eq 9,
controllers/wheel_loader_osp/active_damping.py), with the paper's Table 1 settings as
named presets.

The article's controller entry point (rig.config.article.ControllerModule); its other files are
listed in plant_models/wheel_loader_osp/.
"""
import math
from typing import Literal

from rig.config.schema import Strict, span
from rig.studies.measures import Measure
from rig_controllers.wheel_loader_osp.active_damping import ActiveDampingController

# Table 1 of the paper: field-test settings (K in m^3/Pa, omega as a break frequency in Hz)
# and the average damping each achieved on the loaded machine.
TABLE1 = {
    "test3": (5.0e-11, 3.0, 44.51), "test9": (5.0e-11, 3.0, 52.75),
    "test13": (7.5e-11, 3.0, 50.27), "test14": (7.5e-11, 5.0, 49.16),
    "test16": (5.0e-11, 5.0, 39.70), "test19": (5.0e-10, 5.0, 53.9),
    "test20": (5.0e-11, 1.5, 56.22),
}


class DampingSection(Strict):
    enabled: bool = False                      # off: the EHi valve held at null
    preset: Literal[("none",) + tuple(TABLE1)] = "none"   # a Table 1 setting (K, omega)
    # How Table 1's K is read; the paper gives it no unit. Eq 9, K*omega*s/(s + omega), has
    # the derivative gain K below omega and the gain K*omega above it.
    # - "above_break" (the default): K is the gain above omega, in m^3/(s Pa), the filter
    #   K*s/(s + omega) (derivative gain K/omega). Table 1's 5e-11..7.5e-11 are then 1.6-2.4
    #   times the cross-port leakage that damps this circuit best (omega_n * C_L, about
    #   3e-11 m^3/(s Pa)): a natural size for a damping orifice.
    # - "derivative": K is the derivative gain in m^3/Pa, as eq 9 is written. The circuit's
    #   own capacitance is V/2beta, about 1.8e-12 m^3/Pa, so 5e-11 is 28 times it: the
    #   feedback swamps the circuit and bleeds the steering flow whenever the load pressure
    #   ramps (the slip test turns 0.23 deg of 10.5).
    # The default is the reading under which the paper's gains give a working machine
    # (README, wheel_loader_osp); it applies to the presets only: a gain of one's own is
    # given in the key of its reading, below.
    gain_reading: Literal["above_break", "derivative"] = "above_break"
    form: Literal["eq9", "highpass", "bandpass"] = "eq9"
    # without a preset: the derivative gain (m^3/Pa) or the gain above the break
    # (m^3/(s Pa)); one of the two
    gain_m3_per_pa: float = span(0, 1.0e-6, 5.0e-11)
    gain_m3_per_s_pa: float | None = span(0, 1.0e-5, None)
    break_hz: float = span(0, 1000.0, 3.0)     # below Nyquist: checked
    # the EHi valve's rated flow, which a command of 1 opens: 20 l/min (an EHi of this
    # size at its nominal 35 bar edge drop); the plant's EHi area gives the same flow there
    rated_flow_m3_s: float = span(0, 0.1, 3.3e-4)


BENCH_SECTIONS = {"damping": DampingSection}


def settings(bench):
    """(derivative gain in m^3/Pa, break_hz) of the damping section: its preset's, read as
    `gain_reading` says, else its own (a gain above the break divided by omega)."""
    d = bench.damping
    if d.preset != "none":
        k, f, _ = TABLE1[d.preset]
        return (k / (2.0 * math.pi * f) if d.gain_reading == "above_break" else k), f
    if d.gain_m3_per_s_pa is not None:
        return d.gain_m3_per_s_pa / (2.0 * math.pi * d.break_hz), d.break_hz
    return d.gain_m3_per_pa, d.break_hz


def check(setup):
    setup.require_below_nyquist((("damping", "break_hz"),))
    d = setup.bench.damping
    if {"gain_m3_per_pa", "gain_m3_per_s_pa"} <= d.model_fields_set:
        setup.refuse((("damping", "gain_m3_per_pa"), ("damping", "gain_m3_per_s_pa")),
                     "damping: give the derivative gain gain_m3_per_pa or the gain above the "
                     "break gain_m3_per_s_pa, not both")
    _, f = settings(setup.bench)
    if f >= 0.5 * setup.bench.loop.rate_hz:
        setup.refuse(("damping", "preset"), f"damping.preset {setup.bench.damping.preset}: its "
                     f"{f:g} Hz is not below the loop's Nyquist frequency")


def make_controller(setup):
    d = setup.bench.damping
    k, f = settings(setup.bench)
    return ActiveDampingController(enabled=d.enabled, form=d.form, gain_m3_per_pa=k,
                                   break_hz=f, rated_flow_m3_s=d.rated_flow_m3_s,
                                   dt_s=setup.period_s)


# --- the article's measures of a run (rig.studies.measures), from the bench's own sensors ----

# the pump's pressure below which a turn measures the steering's gain: 90 % of its cut-off,
# where the LS pump still delivers what the OSP asks (its regulation band lies above)
GAIN_PRESSURE_FRACTION = 0.9


def static_gain(log, result, setup):
    """The steering's static gain, articulation per steering-wheel angle (deg/deg): the
    slope of a least-squares line through the samples where the wheel turns and the pump
    stays under GAIN_PRESSURE_FRACTION of its cut-off. Runs that differ in how far the
    wheel got (a stalled robot) compare alike: the same input turns the same output."""
    import numpy as np

    from rig.studies.measures import sensor_series
    t, wheel = sensor_series(log, "steering_wheel_angle_rad")
    _, articulation = sensor_series(log, "articulation_angle_rad")
    _, pump = sensor_series(log, "pump_pressure_pa")
    limit = GAIN_PRESSURE_FRACTION * setup.plant.pump.max_pressure_pa
    turning = np.abs(np.gradient(wheel, t)) > 1e-3
    below = pump < limit
    # the turn until the pump first reaches the limit (after it, the pressure decides)
    first = int(np.argmax(~below)) if not below.all() else len(pump)
    use = turning.copy()
    use[first:] = False
    if use.sum() < 10 or np.ptp(wheel[use]) < 1e-3:
        raise LookupError("no turn of the wheel below the pump's cut-off to measure it on")
    slope = np.polyfit(wheel[use], articulation[use], 1)[0]
    return float(slope)


def articulation_retained_percent(log, result):
    """The articulation left at the run's end in percent of its largest: what a stop keeps
    of the turn (damping that bleeds the steering flow gives it back)."""
    import numpy as np

    from rig.studies.measures import sensor_series
    _, articulation = sensor_series(log, "articulation_angle_rad")
    peak = float(np.max(np.abs(articulation)))
    if peak <= 0.0:
        raise LookupError("the machine never articulated")
    return float(100.0 * articulation[-1] * np.sign(articulation[np.argmax(np.abs(articulation))])
                 / peak)


MEASURES = {
    "static_gain": Measure("rig_controllers.wheel_loader_osp:static_gain",
                           doc="articulation per steering-wheel angle on a turn with the pump "
                               "under 90 % of its cut-off (deg/deg)"),
    "articulation_retained_percent": Measure(
        "rig_controllers.wheel_loader_osp:articulation_retained_percent",
        doc="the articulation at the end in percent of its largest"),
}
