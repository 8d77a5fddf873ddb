"""Test article `closed_centre_ehps`, the controller: what the rig computer runs for the
closed-centre rig (paper: closed-centre-ehps-hil-rig): the boost curve (eq 5) behind its
pre-filter (eq 14), the two chamber pressure loops (eq 13, adaptive K^q/K^c of eq 30-35,
simultaneous meter-in/out of eq 28) and the load-cylinder force loop with the spring tyre.

This module is the article's controller entry point (rig.config.article.ControllerModule): the
bench.toml tables it adds, their cross-field checks, make_controller. Its own modules:
boost.py (eq 5, the open-centre linearisation), prefilter.py (eq 14), pressure.py (eq 13),
load_force.py, and rig_controller.py, which compiles their per-sample laws into one kernel.
The article's other files are listed in plant_models/closed_centre_ehps/.
"""
import math
from typing import Literal

from pydantic import Field

from rig.config.schema import Strict, span, span0
from rig.studies.measures import Measure
from rig.units import BAR
from rig_controllers.closed_centre_ehps.boost import OpenCentreValve
from rig_controllers.closed_centre_ehps.rig_controller import (
    LoadForceSettings,
    PressureLoopSettings,
    RigController,
)
from rig_controllers.vehicle_tyre import vehicle_model


class ControllerSection(Strict):
    mode: Literal["closed_centre", "open_centre"] = "closed_centre"
    prefilter: Literal["none", "lowpass", "open_centre"] = "open_centre"
    prefilter_break_hz: float = span(0, 10000.0, 50.0)          # below Nyquist: checked
    boost_curve: str = "original"
    mean_pressure_offset_bar: float = span0(300.0, 50.0)
    max_load_pressure_bar: float = span(0, 500.0, 135.0)
    rack_velocity_filter_hz: float = span(0, 10000.0, 100.0)     # below Nyquist: checked


class PressureLoopSection(Strict):
    crossover_hz: float = span(0, 10000.0, 60.0)                 # below Nyquist: checked
    gamma: float = Field(0.0, ge=0, lt=1)
    alpha: float = Field(0.3, gt=0, le=1)
    valve_bias_percent: float = Field(0.5, ge=0, lt=50)


class LoadForceSection(Strict):
    gain_per_n: float = span(0, 1.0, 1.0e-4)
    integral_time_s: float = span(0, 1000.0, 0.05)
    lead_zero_hz: float = span(0, 10000.0, 40.0)                 # below Nyquist: checked
    lead_pole_hz: float = span(0, 10000.0, 160.0)                # below Nyquist: checked


BENCH_SECTIONS = {"controller": ControllerSection, "pressure_loop": PressureLoopSection,
                  "load_force": LoadForceSection}

# the article's measures of a run (rig.studies.measures), imported only when asked for
MEASURES = {
    "linear_verdict": Measure("rig_controllers.closed_centre_ehps.linear:linear_verdict",
                              numeric=False, doc="closed-centre linear analysis at the run's "
                                                 "settings, every torque level"),
    "linear_min_margin_db": Measure("rig_controllers.closed_centre_ehps.linear:"
                                    "linear_min_margin_db",
                                    doc="smallest amplitude margin of that analysis"),
    "load_force_tracking_rms_n": Measure("rig_controllers.closed_centre_ehps.load_force:"
                                         "load_force_tracking_rms_n",
                                         doc="RMS of the load cylinder's force against its "
                                             "reference (the spring's or the vehicle's)"),
    "load_force_tracking_max_n": Measure("rig_controllers.closed_centre_ehps.load_force:"
                                         "load_force_tracking_max_n",
                                         doc="largest |load cylinder force - reference|"),
}
# `rig analyze`: the linear analysis (eq 15-35); `rig inspect LOG --boost-curve PNG`
ANALYSIS = "rig_controllers.closed_centre_ehps.analysis:run"
PLOTS = {"boost-curve": "rig_controllers.closed_centre_ehps.boost_log:plot_boost_curve"}

FREQUENCY_KEYS = (("controller", "prefilter_break_hz"), ("controller", "rack_velocity_filter_hz"),
                  ("pressure_loop", "crossover_hz"), ("load_force", "lead_zero_hz"),
                  ("load_force", "lead_pole_hz"))


def check(setup):
    b = setup.bench
    setup.require_below_nyquist(FREQUENCY_KEYS)
    curves = setup.tables["boost_curves"]
    if b.controller.boost_curve not in curves:
        setup.refuse(("controller", "boost_curve"),
                     f"controller.boost_curve: {b.controller.boost_curve!r} is not one of "
                     f"{sorted(curves)} in {setup.table_paths['boost_curves'].name}")


def valve(setup, curve_name):
    """The open-centre valve of a boost curve, with its design flow (else the plant's pump
    flow) and the plant's oil."""
    return valve_of(setup.tables["boost_curves"][curve_name], setup.plant)


def valve_of(c, p):
    """The open-centre valve of boost curve c (a BoostCurveConfig) in plant p (its
    PlantConfig): the curve's design flow, else the plant's pump flow, and the plant's oil."""
    return OpenCentreValve(
        area_centre_m2=c.area_centre_m2, area_min_m2=c.area_min_m2,
        area_max_m2=c.area_max_m2, closing_torque_nm=c.closing_torque_nm,
        softness_m2=c.softness_m2,
        pump_flow_m3_s=c.pump_flow_m3_s if c.pump_flow_m3_s is not None
        else p.open_centre.pump_flow_m3_s,
        oil_density_kg_m3=p.hydraulics.oil_density_kg_m3,
        flow_coefficient=p.hydraulics.flow_coefficient)


def make_controller(setup):
    b, p = setup.bench, setup.plant
    lf = b.load_force
    return RigController(
        mode=b.controller.mode, prefilter=b.controller.prefilter,
        prefilter_break_hz=b.controller.prefilter_break_hz,
        valve=valve(setup, b.controller.boost_curve),
        mean_pressure_offset_pa=b.controller.mean_pressure_offset_bar * BAR,
        max_load_pressure_pa=b.controller.max_load_pressure_bar * BAR,
        rack_velocity_cutoff_hz=b.controller.rack_velocity_filter_hz,
        dt_s=setup.period_s,
        pressure_loop=PressureLoopSettings(
            crossover_hz=b.pressure_loop.crossover_hz, gamma=b.pressure_loop.gamma,
            alpha=b.pressure_loop.alpha, valve_bias=b.pressure_loop.valve_bias_percent / 100),
        load_force=LoadForceSettings(
            gain_per_n=lf.gain_per_n, integral_time_s=lf.integral_time_s,
            lead_zero_time_s=1.0 / (2 * math.pi * lf.lead_zero_hz),
            lead_pole_time_s=1.0 / (2 * math.pi * lf.lead_pole_hz)),
        piston_area_m2=p.hydraulics.piston_area_m2,
        chamber_volume_m3=p.hydraulics.chamber_volume_m3,
        pump_volume_m3=p.open_centre.pump_volume_m3,
        bulk_modulus_pa=p.hydraulics.bulk_modulus_pa,
        supply_pressure_pa=p.hydraulics.supply_pressure_pa,
        flow_coefficient=p.hydraulics.flow_coefficient,
        oil_density_kg_m3=p.hydraulics.oil_density_kg_m3,
        servo_valve_area_m2=p.servo_valve.area_gradient_m2 * p.servo_valve.rated_stroke,
        valve_natural_hz=p.servo_valve.natural_frequency_hz,
        tyre_stiffness_n_per_m=p.tyre.stiffness_n_per_m,
        vehicle=vehicle_model(setup))
