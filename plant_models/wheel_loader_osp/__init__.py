"""Test article `wheel_loader_osp`, the plant: an articulated wheel loader with an orbital
steering unit (OSP), a priority valve and a load-sensing pump, and the EHi valve the rig
computer drives for active damping (paper: osp-active-damping-wheel-loader).

The steering robot follows a steering-wheel speed profile given as segments (duration,
RPM): velocity steps, pin-to-pin, a quarter turn with an abrupt stop, the slip test.

This module is the article's plant entry point (rig.config.article.PlantModule). The article's
own files:
    plant_models/wheel_loader_osp/      this entry point; loader.py (OSP, priority valve,
                                        cylinders, frames, tyres, EHi valve: the kernel)
    controllers/wheel_loader_osp/       active damping (eq 9), Table 1 presets
    config/wheel_loader_osp/            bench.toml, plant.toml, the DBC, scenarios/
    plant_models/wheel_loader_osp/comfort.py           ISO 2631-1 weighting, RMS and running RMS
    tools/studies/wheel_loader_osp.py   the paper's Table 1 tuning study
    tests/test_wheel_loader_osp.py
"""
import math
from typing import Literal

import numpy as np
from pydantic import Field

from rig.config.schema import Strict, span, span0
from rig.studies.measures import Measure
from rig.units import DEG, RPM
from rig_plant_models.driver_profile import ProfileDrivenPlant
from rig_plant_models.oil import (
    OilSection,
    SuctionValveSection,
    check_oil,
    check_suction_valve,
    viscosity_ratio,
    wall_bulk_modulus,
)
from rig_plant_models.wheel_loader_osp.loader import PARAMETERS, SENSORS, TRUTH, LoaderPlant


class RobotSection(Strict):
    kp_nm_per_rad: float = span(0, 1.0e4)
    kd_nms_per_rad: float = span0(1.0e3)
    torque_limit_nm: float = span(0, 100.0)


class OspSection(Strict):
    # inertias divide the accelerations: at least 1e-7 kg m^2 (a bare OSP spool is ~1e-5)
    spool_inertia_kgm2: float = span(1.0e-7, 10.0, lo_open=False)
    sleeve_inertia_kgm2: float = span(1.0e-7, 1.0, lo_open=False)
    spring_stiffness_nm_per_rad: float = span(0, 1.0e4)
    spring_preload_nm: float = span0(100.0)
    stop_angle_deg: float = span(0, 45.0)
    stop_stiffness_nm_per_rad: float = span(0, 1.0e7)
    stop_damping_nms_per_rad: float = span0(1.0e4)
    spool_damping_nms_per_rad: float = span0(100.0)
    sleeve_damping_nms_per_rad: float = span0(100.0)
    sleeve_coulomb_nm: float = span0(100.0)
    coulomb_velocity_rad_s: float = span(0, 10.0)
    inlet_open_deg: float = span0(45.0)
    inlet_full_deg: float = span(0, 45.0)
    inlet_area_m2: float = span(0, 1.0e-3)
    outlet_open_deg: float = span0(45.0)
    outlet_full_deg: float = span(0, 45.0)
    outlet_area_m2: float = span(0, 1.0e-3)
    return_open_deg: float = span0(45.0)
    return_full_deg: float = span(0, 45.0)
    return_area_m2: float = span(0, 1.0e-3)
    ls_area_m2: float = span(0, 1.0e-4)
    ls_drain_area_m2: float = span(0, 1.0e-4)
    displacement_m3_per_rev: float = span(0, 1.0e-2)
    gerotor_leak_m3_s_pa: float = span0(1.0e-9)


class PumpSection(Strict):
    max_flow_m3_s: float = span(0, 0.1)
    margin_pa: float = span(0, 1.0e7)
    regulation_band_pa: float = span(0, 1.0e7)
    max_pressure_pa: float = span(0, 5.0e7)
    standby_flow_m3_s: float = span0(1.0e-2)


class PriorityValveSection(Strict):
    spool_mass_kg: float = span(0, 10.0)
    spool_area_m2: float = span(0, 1.0e-2)
    spring_stiffness_n_per_m: float = span(0, 1.0e8)
    spring_margin_pa: float = span(0, 1.0e7)
    damping_ns_per_m: float = span0(1.0e6)
    stroke_m: float = span(0, 0.1)
    cf_area_m2: float = span(0, 1.0e-2)
    ef_area_m2: float = span(0, 1.0e-2)
    ef_pressure_pa: float = span0(1.0e7)


class FluidSection(Strict):
    # the volumes' effective bulk modulus, oil with its lines and hoses, at WORKING_PRESSURE_PA:
    # the wall's compliance in series with eq 7's oil is what makes it (rig_plant_models.oil)
    bulk_modulus_pa: float = span(1.0e7, 3.0e9, lo_open=False)
    oil_density_kg_m3: float = span(500.0, 1500.0, lo_open=False)
    # a discharge coefficient: 0.6-0.8 for sharp-edged and spool orifices; under 0.1 no orifice
    flow_coefficient: float = Field(ge=0.1, le=1)
    laminar_transition_pa: float = span(0, 1.0e7)
    tank_pressure_pa: float = span0(1.0e6)
    pump_line_volume_m3: float = span(0, 0.1)
    steering_supply_volume_m3: float = span(0, 0.1)
    ls_line_volume_m3: float = span(0, 0.1)
    gerotor_side_volume_m3: float = span(0, 0.1)


class CylinderSection(Strict):
    area_m2: float = span(0, 0.1)
    chamber_volume_at_centre_m3: float = span(0, 0.1)
    friction_n: float = span0(1.0e6)
    friction_velocity_m_s: float = span(0, 10.0)
    lever_front_m: float = span(0, 10.0)
    lever_rear_m: float = span(0, 10.0)
    angle_at_centre_deg: float = span(0, 180.0)


class LoadCase(Strict):
    articulation_inertia_kgm2: float = span(0, 1.0e7)
    tyre_stiffness_nm_per_rad: float = span(0, 1.0e9)
    tyre_slide_torque_nm: float = span(0, 1.0e7)


class VehicleSection(Strict):
    load_case: Literal["empty", "loaded"] = "empty"
    empty: LoadCase
    loaded: LoadCase
    articulation_damping_nms_per_rad: float = span0(1.0e8)
    articulation_max_deg: float = span(0, 60.0)
    end_stop_stiffness_nm_per_rad: float = span(0, 1.0e10)
    seat_x_m: float = Field(ge=-10.0, le=10.0)
    seat_y_m: float = Field(ge=-10.0, le=10.0)
    rear_share: float = Field(gt=0, lt=1)


class EhiSection(Strict):
    area_m2: float = span(0, 1.0e-3)
    overlap_frac: float = Field(ge=0, lt=0.5)
    natural_frequency_hz: float = span(0, 200.0)
    damping: float = span(0, 10.0)
    ls_area_m2: float = span(0, 1.0e-4)


class SimulationSection(Strict):
    substep_s: float = span(1.0e-7, 0.01, lo_open=False)


class PlantConfig(Strict):
    robot: RobotSection
    osp: OspSection
    pump: PumpSection
    priority_valve: PriorityValveSection
    oil: OilSection
    fluid: FluidSection
    suction_valve: SuctionValveSection
    cylinder: CylinderSection
    vehicle: VehicleSection
    ehi: EhiSection
    simulation: SimulationSection


PLANT_CONFIG = PlantConfig


class ProfileSection(Strict):
    """Steering-wheel speed segments: [[duration_s, rpm], ...]; positive = right."""
    kind: Literal["speed_segments"]
    segments: list[list[float]] = Field(min_length=1)
    start_s: float = span0(60.0, 0.0)


SCENARIO_SECTIONS = {"profile": ProfileSection}

# the article's measures of a run (rig.studies.measures), imported only when asked for
MEASURES = {
    "weighted_lateral_rms_m_s2": Measure("rig_plant_models.wheel_loader_osp.comfort:"
                                         "weighted_lateral_rms_m_s2", bench=False,
                                         doc="ISO 2631-1 W_d RMS at the seat (wheel loader)"),
    "max_running_rms_m_s2": Measure("rig_plant_models.wheel_loader_osp.comfort:"
                                    "max_running_rms_m_s2", bench=False,
                                    doc="ISO 2631-1 maximum running RMS, 1 s (wheel loader)"),
}



def check(setup):
    p = setup.plant
    check_oil(setup, p.oil)
    check_suction_valve(setup, p.oil, p.suction_valve, p.fluid.tank_pressure_pa,
                        ("fluid", "tank_pressure_pa"))
    try:
        wall_bulk_modulus(p.oil, p.fluid.bulk_modulus_pa, WORKING_PRESSURE_PA)
    except ValueError as exc:
        setup.refuse((("plant", "fluid", "bulk_modulus_pa"), ("plant", "oil", "bulk_modulus_pa")),
                     f"fluid.bulk_modulus_pa: {exc}", setup.plant_path)
    o = p.osp
    for edge in ("inlet", "outlet", "return"):
        lo, hi = getattr(o, f"{edge}_open_deg"), getattr(o, f"{edge}_full_deg")
        if not lo < hi <= o.stop_angle_deg:
            setup.refuse((("plant", "osp", f"{edge}_open_deg"), ("plant", "osp", f"{edge}_full_deg")),
                         f"osp.{edge}: needs open_deg < full_deg <= stop_angle_deg",
                         setup.plant_path)
    if p.priority_valve.spring_margin_pa >= p.pump.margin_pa:
        setup.refuse((("plant", "priority_valve", "spring_margin_pa"), ("plant", "pump", "margin_pa")),
                     "priority_valve.spring_margin_pa must be below the pump's LS margin, or "
                     "the priority valve never regulates", setup.plant_path)
    c = p.cylinder
    stroke = max(abs(cylinder_extension(setup, a)) for a in (-1.0, 1.0))
    if c.area_m2 * stroke >= c.chamber_volume_at_centre_m3:
        setup.refuse(("plant", "cylinder", "chamber_volume_at_centre_m3"),
                     f"cylinder.chamber_volume_at_centre_m3 must exceed area x the largest "
                     f"stroke from centre ({c.area_m2 * stroke:.4g} m^3)", setup.plant_path)
    for i, seg in enumerate(setup.scenario.profile.segments if setup.scenario else ()):
        if len(seg) != 2 or not (0.0 < seg[0] <= 3600.0 and abs(seg[1]) <= 300.0):
            setup.refuse(("scenario", "profile", "segments"),
                         f"profile.segments[{i}]: needs [duration_s, rpm] with the duration in "
                         f"(0, 3600] s and |rpm| <= 300", setup.scenario_path)


def cylinder_extension(setup, sign):
    from rig_plant_models.wheel_loader_osp.loader import cylinder_kinematics
    c, v = setup.plant.cylinder, setup.plant.vehicle
    a0 = c.angle_at_centre_deg * DEG
    l0, _ = cylinder_kinematics(0.0, c.lever_front_m, c.lever_rear_m, a0)
    l1, _ = cylinder_kinematics(sign * v.articulation_max_deg * DEG, c.lever_front_m,
                                c.lever_rear_m, a0)
    return l1 - l0


# where plant.toml's [fluid] bulk_modulus_pa holds (gauge): the steering's working pressure,
# half its pump's cut-off
WORKING_PRESSURE_PA = 100.0e5


def parameters(setup):
    """{PARAMETERS name: SI value} of the setup's plant (the selected load case)."""
    p = setup.plant
    r, o, pu, pv, f, c, v = (p.robot, p.osp, p.pump, p.priority_valve, p.fluid, p.cylinder,
                             p.vehicle)
    oil = p.oil
    atm = oil.atmospheric_pressure_pa
    case = getattr(v, v.load_case)
    values = dict(
        robot_kp=r.kp_nm_per_rad, robot_kd=r.kd_nms_per_rad, robot_torque_limit=r.torque_limit_nm,
        j_spool=o.spool_inertia_kgm2, j_sleeve=o.sleeve_inertia_kgm2,
        spring_stiffness=o.spring_stiffness_nm_per_rad, spring_preload=o.spring_preload_nm,
        stop_angle=o.stop_angle_deg * DEG, stop_stiffness=o.stop_stiffness_nm_per_rad,
        stop_damping=o.stop_damping_nms_per_rad, spool_damping=o.spool_damping_nms_per_rad,
        # the sleeve's in its housing's oil film, given at 40 deg C: it follows the viscosity
        sleeve_damping=o.sleeve_damping_nms_per_rad * viscosity_ratio(oil),
        sleeve_coulomb=o.sleeve_coulomb_nm,
        coulomb_velocity=o.coulomb_velocity_rad_s,
        in_open=o.inlet_open_deg * DEG, in_full=o.inlet_full_deg * DEG, in_area=o.inlet_area_m2,
        out_open=o.outlet_open_deg * DEG, out_full=o.outlet_full_deg * DEG,
        out_area=o.outlet_area_m2, ret_open=o.return_open_deg * DEG,
        ret_full=o.return_full_deg * DEG, ret_area=o.return_area_m2, ls_area=o.ls_area_m2,
        ls_drain_area=o.ls_drain_area_m2,
        displacement=o.displacement_m3_per_rev / (2.0 * math.pi),
        # the gear set's leakage is laminar: given at 40 deg C, it scales with 1/viscosity
        gerotor_leak=o.gerotor_leak_m3_s_pa / viscosity_ratio(oil),
        pump_flow_max=pu.max_flow_m3_s, pump_margin=pu.margin_pa, pump_band=pu.regulation_band_pa,
        pump_max_pressure=atm + pu.max_pressure_pa, standby_flow=pu.standby_flow_m3_s,
        pv_mass=pv.spool_mass_kg, pv_area=pv.spool_area_m2,
        pv_stiffness=pv.spring_stiffness_n_per_m,
        pv_preload=pv.spring_margin_pa * pv.spool_area_m2, pv_damping=pv.damping_ns_per_m,
        pv_stroke=pv.stroke_m, pv_cf_area=pv.cf_area_m2, pv_ef_area=pv.ef_area_m2,
        ef_pressure=atm + pv.ef_pressure_pa,
        v_pump=f.pump_line_volume_m3, v_cf=f.steering_supply_volume_m3, v_ls=f.ls_line_volume_m3,
        v_gerotor=f.gerotor_side_volume_m3, v_cylinder_centre=c.chamber_volume_at_centre_m3,
        oil_bulk_modulus=oil.bulk_modulus_pa, air_fraction=oil.air_fraction,
        air_exponent=oil.air_exponent, p_atm=atm,
        wall_bulk_modulus=wall_bulk_modulus(oil, f.bulk_modulus_pa, WORKING_PRESSURE_PA),
        rho=f.oil_density_kg_m3, cq=f.flow_coefficient,
        p_transition=f.laminar_transition_pa, tank_pressure=atm + f.tank_pressure_pa,
        suction_area=p.suction_valve.area_m2, suction_cracking=p.suction_valve.cracking_pa,
        cyl_area=c.area_m2, cyl_friction=c.friction_n,
        cyl_friction_velocity=c.friction_velocity_m_s, lever_front=c.lever_front_m,
        lever_rear=c.lever_rear_m, cyl_angle0=c.angle_at_centre_deg * DEG,
        alpha_max=v.articulation_max_deg * DEG, end_stiffness=v.end_stop_stiffness_nm_per_rad,
        j_articulation=case.articulation_inertia_kgm2,
        articulation_damping=v.articulation_damping_nms_per_rad,
        tyre_stiffness=case.tyre_stiffness_nm_per_rad,
        tyre_slide_torque=case.tyre_slide_torque_nm,
        seat_x=v.seat_x_m, seat_y=v.seat_y_m, rear_share=v.rear_share,
        ehi_area=p.ehi.area_m2, ehi_overlap=p.ehi.overlap_frac, ehi_ls_area=p.ehi.ls_area_m2)
    derived = {"ehi_phi11", "ehi_phi12", "ehi_phi21", "ehi_phi22", "ehi_gam1", "ehi_gam2", "dt"}
    if set(values) | derived != set(PARAMETERS):
        raise RuntimeError("wheel loader parameters out of step with rig_plant_models.wheel_loader_osp.loader")
    return values


def robot_reference(segments, start_s, period_s, duration_s):
    """(angle, speed) of the steering robot per period: speed steps as the segments give
    them (rpm -> rad/s), the angle their integral; zero speed before start_s and after the
    last segment."""
    n = int(round(duration_s / period_s))
    t = np.arange(n) * period_s
    speed = np.zeros(n)
    t0 = start_s
    for duration, rpm in segments:
        speed[(t >= t0 - 1e-12) & (t < t0 + duration - 1e-12)] = rpm * RPM
        t0 += duration
    angle = np.concatenate(([0.0], np.cumsum(speed[:-1]) * period_s))
    return angle, speed


class WheelLoaderArticlePlant(ProfileDrivenPlant):
    COMMANDS = ("ehi_valve_frac",)
    SENSORS = SENSORS
    TRUTH = TRUTH + ("steering_wheel_speed_reference_rad_s",)

    def oil_ledger(self):
        return self.plant.oil_ledger()

    def __init__(self, setup):
        p = setup.plant
        self.plant = LoaderPlant(parameters(setup), setup.period_s, p.simulation.substep_s,
                                 p.ehi.natural_frequency_hz, p.ehi.damping)
        prof = setup.scenario.profile
        theta, omega = robot_reference(prof.segments, prof.start_s, setup.period_s,
                                       setup.scenario.duration_s)
        super().__init__(lambda cmd, th, om, n=None: self.plant.step(cmd[0], th, om, n),
                         self.plant.outputs().tolist(), theta.tolist(), omega.tolist(),
                         omega.tolist(), self.plant.n_substeps)


def make_plant(setup):
    return WheelLoaderArticlePlant(setup)
