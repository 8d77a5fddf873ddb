"""Test article `closed_centre_ehps`, the plant: the closed-centre electrohydraulic power
steering rig of Dell'Amico & Krus (paper: closed-centre-ehps-hil-rig): the 2-DOF steering
mechanics (eq 1-2), the four assistance servo valves and the load-cylinder valve (eq 9-12),
the open-centre bridge (eq 3-8) for the comparison case, the load cylinder with its spring
tyre, and the PID driver that turns the steering wheel along the scenario's profile.

This module is the article's plant entry point (rig.config.article.PlantModule): plant.toml's and
the scenario's schemas, cross-field checks, make_plant. Its integration substep is
plant.toml's [simulation] substep_s.

The article's own files:
    plant_models/closed_centre_ehps/      this entry point; steering_rig.py (the kernel)
    controllers/closed_centre_ehps/       the rig controller (boost curve, pre-filters,
                                          chamber pressure loops, load force)
    config/closed_centre_ehps/            bench.toml, bench_fd.toml, plant.toml,
                                          boost_curves.toml, the DBCs, scenarios/
    controllers/closed_centre_ehps/linear.py, prediction.py   the linear analysis (eq 15-35)
    tools/studies/closed_centre_ehps.py, closed_centre_ehps_fidelity.py   the paper's cases
    tests/test_closed_centre_ehps.py, test_boost.py, test_analysis.py, test_fidelity.py
"""
import math
from typing import Literal

import numpy as np
from pydantic import Field

from rig.config.schema import MAX_WHEEL_DEG, Strict, span, span0
from rig.units import DEG
from rig_plant_models.closed_centre_ehps.steering_rig import (
    SENSOR_NAMES,
    TRUTH_NAMES,
    RigParameters,
    SteeringRigPlant,
)
from rig_plant_models.driver_profile import (
    ProfileDrivenPlant,
    profile,
    rate_limited,
    reference_trajectory,
)
from rig_plant_models.oil import (
    OilSection,
    SuctionValveSection,
    check_oil,
    check_suction_valve,
    viscosity_ratio,
    wall_bulk_modulus,
)
from rig_plant_models.vehicle import VehicleRunSection, VehicleSection, check_vehicle


# --- plant.toml ----------------------------------------------------------------------------
class MechanicsSection(Strict):
    steering_wheel_inertia_kgm2: float = span(0, 10.0)
    steering_wheel_damping_nms: float = span0(100.0)
    torsion_bar_stiffness_nm_per_rad: float = span(0, 1.0e5)
    gear_ratio_rad_per_m: float = span(0, 1.0e4)
    column_friction_nm: float = span0(100.0)
    column_friction_velocity_rad_s: float = span(0, 10.0)
    rack_mass_kg: float = span(0, 1.0e4)
    rack_damping_ns_per_m: float = span0(1.0e7)
    rack_friction_base_n: float = span0(1.0e5)
    rack_friction_per_pa: float = span0(1.0e-2)
    rack_friction_stiffness_n_per_m: float = span(0, 1.0e10)


class TyreSection(Strict):
    stiffness_n_per_m: float = span0(1.0e9)


class HydraulicsSection(Strict):
    """The cylinder and its valves; pressure levels gauge."""
    piston_area_m2: float = span(0, 0.1)
    chamber_volume_m3: float = span(0, 0.1)
    # the volumes' effective modulus, oil with hoses, at WORKING_PRESSURE_PA: eq 7's oil in
    # series with the wall makes it (rig_plant_models.oil.wall_bulk_modulus; checked)
    bulk_modulus_pa: float = span(1.0e7, 3.0e9, lo_open=False)
    oil_density_kg_m3: float = span(500.0, 1500.0, lo_open=False)
    # a discharge coefficient: 0.6-0.8 for sharp-edged and spool orifices; under 0.1 no orifice
    flow_coefficient: float = Field(ge=0.1, le=1)
    laminar_transition_pa: float = span(0, 1.0e7)
    supply_pressure_pa: float = span(0, 5.0e7)                     # 500 bar
    tank_pressure_pa: float = span0(1.0e6)


class ServoValveSection(Strict):
    area_gradient_m2: float = span(0, 1.0e-2)
    rated_stroke: float = span(0, 1.0)
    natural_frequency_hz: float = span(0, 2000.0)
    damping: float = span(0, 10.0)
    spool_loop_integral_gain_per_s: float = span0(1.0e4)
    spool_null_bias: float = Field(ge=-0.1, le=0.1)


class OpenCentreSection(Strict):
    # a steering pump delivers 4-15 l/min; under 0.06 l/min (1e-6 m^3/s) no pump: a divisor
    pump_flow_m3_s: float = span(1.0e-6, 1.0e-2, lo_open=False)
    pump_volume_m3: float = span(0, 0.1)
    relief_pressure_pa: float = span(0, 5.0e7)


class LoadCylinderSection(Strict):
    piston_area_m2: float = span(0, 0.1)
    chamber_volume_m3: float = span(0, 0.1)
    valve_area_m2: float = span(0, 1.0e-3)
    valve_leak_area_m2: float = span0(1.0e-4)


class SimulationSection(Strict):
    substep_s: float = span(1.0e-7, 0.01, lo_open=False)


class PlantConfig(Strict):
    mechanics: MechanicsSection
    tyre: TyreSection
    # the vehicle a scenario's [vehicle] drives; a plant.toml without one runs the spring
    vehicle: VehicleSection | None = None
    oil: OilSection
    hydraulics: HydraulicsSection
    suction_valve: SuctionValveSection
    servo_valve: ServoValveSection
    open_centre: OpenCentreSection
    load_cylinder: LoadCylinderSection
    simulation: SimulationSection


PLANT_CONFIG = PlantConfig


# --- boost_curves.toml: every table one valve geometry --------------------------------------
class BoostCurveConfig(Strict):
    area_centre_m2: float = span(0, 1.0e-3)
    area_min_m2: float = span(0, 1.0e-3)
    area_max_m2: float = span(0, 1.0e-3)
    closing_torque_nm: float = span(0, 100.0)
    softness_m2: float = span(0, 1.0e-3)
    # the flow the emulated valve is designed for (eq 5's q_p); None: the plant's pump flow
    pump_flow_m3_s: float | None = span(1.0e-6, 1.0e-2, None, lo_open=False)   # as above


TABLE_FILES = {"boost_curves": ("boost_curves.toml", BoostCurveConfig)}


# --- scenario tables --------------------------------------------------------------------------
class ProfileSection(Strict):
    kind: Literal["sine", "sweep", "ramp", "step", "table"]
    amplitude_deg: float = Field(0.0, ge=-MAX_WHEEL_DEG, le=MAX_WHEEL_DEG)
    frequency_hz: float = span0(100.0, 0.0)
    frequency_end_hz: float = span0(100.0, 0.0)     # a sweep's last frequency
    rate_limit_deg_s: float | None = span(0, 1.0e5, None)
    rate_deg_s: float = span0(1.0e5, 0.0)
    final_deg: float = Field(0.0, ge=-MAX_WHEEL_DEG, le=MAX_WHEEL_DEG)
    start_s: float = span0(86400.0, 0.0)
    file: str | None = Field(None, min_length=1)


class DriverSection(Strict):
    # a human arm holding a wheel is 10-100 Nm/rad; the bounds keep the PID driver's own
    # dynamics well inside what the plant's substep integrates stably
    kp_nm_per_rad: float = span0(1.0e4)
    ki_nm_per_rad_s: float = span0(1.0e6)
    kd_nms_per_rad: float = span0(100.0)


SCENARIO_SECTIONS = {"profile": ProfileSection, "driver": DriverSection,
                     "vehicle": VehicleRunSection}
# the scenario's tables that may be left out (None in the scenario then)
OPTIONAL_SCENARIO_SECTIONS = ("vehicle",)


# --- checks and construction ------------------------------------------------------------------
def check(setup):
    """Cross-field sense of this article's plant against the rest of the setup."""
    p = setup.plant
    check_oil(setup, p.oil)
    check_suction_valve(setup, p.oil, p.suction_valve, p.hydraulics.tank_pressure_pa,
                        ("hydraulics", "tank_pressure_pa"))
    try:
        wall_bulk_modulus(p.oil, p.hydraulics.bulk_modulus_pa, WORKING_PRESSURE_PA)
    except ValueError as exc:
        setup.refuse((("plant", "hydraulics", "bulk_modulus_pa"),
                      ("plant", "oil", "bulk_modulus_pa")),
                     f"hydraulics.bulk_modulus_pa: {exc}", setup.plant_path)
    sv = p.servo_valve
    if 2 * math.pi * sv.natural_frequency_hz * p.simulation.substep_s > 0.5:
        setup.refuse((("plant", "servo_valve", "natural_frequency_hz"),
                      ("plant", "simulation", "substep_s")),
                     f"servo_valve.natural_frequency_hz = {sv.natural_frequency_hz:g} Hz is too "
                     f"fast for simulation.substep_s = {p.simulation.substep_s:g} s (needs "
                     f"2*pi*f*substep <= 0.5)", setup.plant_path)
    pr = setup.scenario.profile if setup.scenario is not None else None
    if pr is not None and pr.kind == "sweep" and not (
            0.0 < pr.frequency_hz < pr.frequency_end_hz
            and setup.scenario.duration_s > pr.start_s):
        setup.refuse((("scenario", "profile", "frequency_hz"),
                      ("scenario", "profile", "frequency_end_hz")),
                     f"profile: a sweep goes up from frequency_hz > 0 to frequency_end_hz "
                     f"(got {pr.frequency_hz:g} to {pr.frequency_end_hz:g} Hz), and starts "
                     f"before the scenario's end", setup.scenario_path)
    check_vehicle(setup)
    curves = setup.tables["boost_curves"]
    if "original" not in curves:
        setup.refuse(("boost_curves",), "needs the rig valve's own curve 'original'",
                     setup.table_paths["boost_curves"])
    for name, c in curves.items():
        if not c.area_min_m2 < c.area_centre_m2 < c.area_max_m2:
            setup.refuse([("boost_curves", name, k) for k in
                          ("area_min_m2", "area_centre_m2", "area_max_m2")],
                         f"{name}: needs area_min_m2 < area_centre_m2 < area_max_m2 (got "
                         f"{c.area_min_m2:g}, {c.area_centre_m2:g}, {c.area_max_m2:g})",
                         setup.table_paths["boost_curves"])
    supply = p.hydraulics.supply_pressure_pa
    for name, lim in setup.bench.limits.signal.items():
        if name.endswith("_chamber_pressure_pa") and lim.max is not None and lim.max > supply:
            setup.refuse((("limits", "signal", name, "max"),
                          ("plant", "hydraulics", "supply_pressure_pa")),
                         f"limits.signal.{name}.max = {lim.max:g} Pa is above the supply "
                         f"pressure of the plant ({supply:g} Pa): it can never trip")
    # what the plant reaches must fit its sensor signals: the chambers and the supply line
    # reach the supply pressure
    for name in ("supply_pressure_pa", "right_chamber_pressure_pa", "left_chamber_pressure_pa"):
        setup.require_in_signal_range(name, supply, ("plant", "hydraulics", "supply_pressure_pa"),
                                      "the plant's supply pressure")


# where Table I's beta holds (gauge): the rig's +50 bar mean-pressure offset
# (bench.toml's controller), the operating point the paper linearises about (eq 20)
WORKING_PRESSURE_PA = 50.0e5


def parameters(setup):
    """RigParameters from the setup's plant, boost curves, mode and scenario driver;
    plant.toml's gauge pressure levels made absolute."""
    p = setup.plant
    m, h, sv, oc, lc = p.mechanics, p.hydraulics, p.servo_valve, p.open_centre, p.load_cylinder
    oil = p.oil
    atm = oil.atmospheric_pressure_pa
    rig_valve = setup.tables["boost_curves"]["original"]
    drv = setup.scenario.driver if setup.scenario else DriverSection(
        kp_nm_per_rad=0.0, ki_nm_per_rad_s=0.0, kd_nms_per_rad=0.0)
    return RigParameters(
        steering_wheel_inertia_kgm2=m.steering_wheel_inertia_kgm2,
        steering_wheel_damping_nms=m.steering_wheel_damping_nms,
        torsion_bar_stiffness_nm_per_rad=m.torsion_bar_stiffness_nm_per_rad,
        gear_ratio_rad_per_m=m.gear_ratio_rad_per_m,
        column_friction_nm=m.column_friction_nm,
        column_friction_velocity_rad_s=m.column_friction_velocity_rad_s,
        rack_mass_kg=m.rack_mass_kg,
        # b_rw is the seals' and the gear's oil film, given at 40 deg C: it follows the
        # viscosity
        rack_damping_ns_per_m=m.rack_damping_ns_per_m * viscosity_ratio(oil),
        rack_friction_base_n=m.rack_friction_base_n,
        rack_friction_per_pa=m.rack_friction_per_pa,
        rack_friction_stiffness_n_per_m=m.rack_friction_stiffness_n_per_m,
        piston_area_m2=h.piston_area_m2, chamber_volume_m3=h.chamber_volume_m3,
        oil_bulk_modulus_pa=oil.bulk_modulus_pa, air_fraction=oil.air_fraction,
        air_exponent=oil.air_exponent, atmospheric_pressure_pa=atm,
        wall_bulk_modulus_pa=wall_bulk_modulus(oil, h.bulk_modulus_pa, WORKING_PRESSURE_PA),
        oil_density_kg_m3=h.oil_density_kg_m3,
        flow_coefficient=h.flow_coefficient, laminar_transition_pa=h.laminar_transition_pa,
        supply_pressure_pa=atm + h.supply_pressure_pa, tank_pressure_pa=atm + h.tank_pressure_pa,
        suction_area_m2=p.suction_valve.area_m2, suction_cracking_pa=p.suction_valve.cracking_pa,
        servo_area_gradient_m2=sv.area_gradient_m2, servo_rated_stroke=sv.rated_stroke,
        valve_natural_frequency_hz=sv.natural_frequency_hz, valve_damping=sv.damping,
        spool_loop_integral_gain=sv.spool_loop_integral_gain_per_s,
        spool_null_bias=sv.spool_null_bias,
        pump_flow_m3_s=oc.pump_flow_m3_s, pump_volume_m3=oc.pump_volume_m3,
        relief_pressure_pa=atm + oc.relief_pressure_pa,
        oc_area_centre_m2=rig_valve.area_centre_m2, oc_area_min_m2=rig_valve.area_min_m2,
        oc_area_max_m2=rig_valve.area_max_m2,
        oc_closing_torque_nm=rig_valve.closing_torque_nm,
        oc_area_softness_m2=rig_valve.softness_m2,
        load_piston_area_m2=lc.piston_area_m2, load_chamber_volume_m3=lc.chamber_volume_m3,
        load_valve_area_m2=lc.valve_area_m2, load_valve_leak_area_m2=lc.valve_leak_area_m2,
        open_centre_mode=1.0 if setup.bench.controller.mode == "open_centre" else 0.0,
        driver_kp_nm_per_rad=drv.kp_nm_per_rad, driver_ki_nm_per_rad_s=drv.ki_nm_per_rad_s,
        driver_kd_nms_per_rad=drv.kd_nms_per_rad, substep_s=p.simulation.substep_s)


def driver_reference(setup):
    """(theta_ref, omega_ref) arrays, one sample per control period of the scenario."""
    sc = setup.scenario
    dt = setup.period_s
    n = int(round(sc.duration_s / dt))
    t = np.arange(n) * dt
    pr = sc.profile
    table_t = table_a = None
    if setup.scenario_table:
        table_t, table_a = setup.scenario_table
    shape = profile(pr.kind, t, amplitude_rad=pr.amplitude_deg * DEG,
                    frequency_hz=pr.frequency_hz, rate_rad_s=pr.rate_deg_s * DEG,
                    final_rad=pr.final_deg * DEG, start_s=pr.start_s,
                    table_t_s=table_t, table_rad=table_a,
                    frequency_end_hz=pr.frequency_end_hz, sweep_s=sc.duration_s - pr.start_s)
    limit = pr.rate_limit_deg_s * DEG if pr.rate_limit_deg_s else None
    return reference_trajectory(rate_limited(shape, dt, limit), dt)


class ClosedCentreRigPlant(ProfileDrivenPlant):
    """The rig plant with the scenario's driver: step(valve commands, period index)."""

    COMMANDS = ("right_meter_in_valve_frac", "right_meter_out_valve_frac",
                "left_meter_in_valve_frac", "left_meter_out_valve_frac", "load_valve_frac")
    SENSORS = SENSOR_NAMES
    TRUTH = TRUTH_NAMES + ("steering_wheel_angle_reference_rad",)

    def oil_ledger(self):
        return self.plant.oil_ledger()

    def __init__(self, setup):
        self.plant = SteeringRigPlant(parameters(setup), setup.period_s)
        theta, omega = driver_reference(setup)
        super().__init__(self.plant.step, self.plant.outputs().tolist(), theta.tolist(),
                         omega.tolist(), theta.tolist(), self.plant.n_substeps,
                         self.plant.step_delayed)


def make_plant(setup):
    return ClosedCentreRigPlant(setup)
