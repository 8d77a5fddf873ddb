"""Test article `steering_unit_end_stop`, the plant: an asymmetric, underlapped hydrostatic
steering unit held against its cylinder's end stop by the steering robot (paper:
asymmetric-steering-unit-end-stop, eq 1-14).

The rig computer's part is the steering robot: a torque motor on the steering wheel whose
torque the rig commands over CAN. The plant applies the commanded torque to the steering
wheel (an ideal torque source: the robot's current loop is far faster than the unit's
dynamics) and measures it back as the steering-wheel torque.

This module is the article's plant entry point (rig.config.article.PlantModule). The article's
own files:
    plant_models/steering_unit_end_stop/      this entry point; unit.py (orifices, gear
                                              set, valves, Stribeck friction: the kernel)
    controllers/steering_unit_end_stop/       the steering robot's torque profiles
    config/steering_unit_end_stop/            bench.toml, plant.toml, the DBC, scenarios/
    plant_models/steering_unit_end_stop/end_stop.py                the end-stop oscillation measure
    tools/studies/steering_unit_end_stop.py   the oscillation band, sensitivity ratios
    tests/test_steering_unit_end_stop.py
"""
import math
from typing import Literal

from pydantic import Field

from rig.config.schema import Strict, span, span0
from rig.kernels import split_step
from rig.studies.measures import Measure
from rig.units import DEG
from rig_plant_models.oil import OilSection, check_oil, viscosity_ratio
from rig_plant_models.steering_unit_end_stop.unit import PARAMETERS, SENSORS, TRUTH, EndStopPlant


class MechanicsSection(Strict):
    # inertias divide the accelerations: at least 1e-7 kg m^2 (a bare OSP spool is ~1e-5)
    spool_inertia_kgm2: float = span(1.0e-7, 1.0, lo_open=False)
    sleeve_inertia_kgm2: float = span(1.0e-7, 0.1, lo_open=False)
    spring_stiffness_nm_per_rad: float = span(0, 1.0e3)
    stop_angle_deg: float = span(0, 45.0)
    stop_stiffness_nm_per_rad: float = span(0, 1.0e6)
    stop_damping_nms_per_rad: float = span0(1.0e3)
    spool_sleeve_damping_nms_per_rad: float = span0(10.0)
    column_damping_nms_per_rad: float = span0(10.0)
    sleeve_damping_nms_per_rad: float = span0(10.0)
    coulomb_friction_nm: float = span0(100.0)
    stiction_nm: float = span0(100.0)
    stribeck_velocity_rad_s: float = span(0, 100.0)
    stick_velocity_rad_s: float = span(0, 1.0)


class GearSetSection(Strict):
    displacement_m3_per_rev: float = span(0, 2.0e-3)
    leakage_m3_s_pa: float = span0(1.0e-9)


class OrificeSection(Strict):
    underlap_area_m2: float = span(0, 1.0e-4)
    full_area_m2: float = span(0, 1.0e-3)
    underlap_deg: float = span(0, 15.0)
    full_open_deg: float = span(0, 45.0)
    a10_area_m2: float = span(0, 1.0e-4)
    a1314_area_m2: float = span0(1.0e-4)        # 0: the bleed row closed
    a1314_open_deg: float = span0(45.0)
    a1314_full_deg: float = span(0, 45.0)


class SupplySection(Strict):
    flow_m3_s: float = span(0, 0.01)
    relief_pressure_pa: float = span(0, 4.0e7)
    relief_gain_m3_s_pa: float = span(0, 1.0e-6)
    check_a1_m3_s_pa2: float = span0(1.0e-9)
    check_a2_m3_s_pa: float = span(0, 1.0e-5)


class VolumeSection(Strict):
    v1_m3: float = span(0, 1.0e-3)
    v2_m3: float = span(0, 1.0e-3)
    v2r_m3: float = span(0, 1.0e-3)
    full_chamber_m3: float = span(0, 0.01)       # the port of the chamber the piston left full
    emptied_port_m3: float = span(0, 0.01)       # the other port: hose and dead volume


class FluidSection(Strict):
    oil_density_kg_m3: float = span(500.0, 1500.0, lo_open=False)
    # a discharge coefficient: 0.6-0.8 for sharp-edged and spool orifices; under 0.1 no orifice
    flow_coefficient: float = Field(ge=0.1, le=1)
    laminar_transition_pa: float = span(0, 1.0e7)
    tank_pressure_pa: float = span0(1.0e6)      # gauge


class CylinderSection(Strict):
    end_stop: Literal["left", "right"] = "left"


class SimulationSection(Strict):
    substep_s: float = span(1.0e-8, 1.0e-3, lo_open=False)


class PlantConfig(Strict):
    mechanics: MechanicsSection
    gear_set: GearSetSection
    orifices: OrificeSection
    supply: SupplySection
    volumes: VolumeSection
    oil: OilSection
    fluid: FluidSection
    cylinder: CylinderSection
    simulation: SimulationSection


PLANT_CONFIG = PlantConfig


class TorqueProfile(Strict):
    """The steering robot's torque; positive = clockwise (to the right).

    hold:    a constant torque `torque_nm` against the end stop (its sign follows the plant's
             end stop: negative at the left one), reached by a ramp of `rise_s` from start_s;
    ramp:    from 0 at start_s at `rate_nm_s` (signed) until `final_nm`, then held;
    up_down: from 0 at start_s at `rate_nm_s` (signed) to `peak_nm`, and back to 0 at the
             same rate.
    """
    kind: Literal["hold", "ramp", "up_down"]
    start_s: float = span0(60.0, 0.3)
    torque_nm: float = span0(30.0, 0.0)
    rise_s: float = span(0, 10.0, 0.2)
    rate_nm_s: float = Field(default=1.0, ge=-100.0, le=100.0)
    final_nm: float = Field(default=0.0, ge=-30.0, le=30.0)
    peak_nm: float = Field(default=0.0, ge=-30.0, le=30.0)


SCENARIO_SECTIONS = {"profile": TorqueProfile}

# the article's measures of a run (rig.studies.measures), imported only when asked for
_END_STOP = "rig_plant_models.steering_unit_end_stop.end_stop:"
MEASURES = {
    "wheel_oscillation_rad_s": Measure(_END_STOP + "wheel_oscillation_rad_s",
                                       doc="peak-to-peak of the 2 Hz high-passed steering-"
                                           "wheel speed over the last second (end-stop unit)"),
    "wheel_oscillation_hz": Measure(_END_STOP + "wheel_oscillation_hz",
                                    doc="its dominant frequency, where it oscillates"),
    "wheel_mean_speed_rad_s": Measure(_END_STOP + "wheel_mean_speed_rad_s",
                                      doc="mean steering-wheel speed over the last second "
                                          "(about 0: the end stop holds the wheel)"),
}



def check(setup):
    p = setup.plant
    check_oil(setup, p.oil)
    o, m = p.orifices, p.mechanics
    if not 0.0 < o.full_open_deg <= m.stop_angle_deg:
        setup.refuse(("plant", "orifices", "full_open_deg"),
                     "orifices.full_open_deg must lie in (0, mechanics.stop_angle_deg]",
                     setup.plant_path)
    if not o.a1314_open_deg < o.a1314_full_deg <= m.stop_angle_deg:
        setup.refuse((("plant", "orifices", "a1314_open_deg"), ("plant", "orifices", "a1314_full_deg")),
                     "orifices: needs a1314_open_deg < a1314_full_deg <= mechanics.stop_angle_deg",
                     setup.plant_path)
    if o.underlap_area_m2 > o.full_area_m2:
        setup.refuse(("plant", "orifices", "underlap_area_m2"),
                     "orifices.underlap_area_m2 must not exceed full_area_m2", setup.plant_path)
    prof = setup.scenario.profile if setup.scenario else None
    if prof is not None:
        if prof.kind == "ramp" and (prof.rate_nm_s == 0.0 or prof.final_nm * prof.rate_nm_s <= 0.0):
            setup.refuse(("scenario", "profile", "final_nm"),
                         "profile ramp: rate_nm_s and final_nm must be non-zero and of one sign",
                         setup.scenario_path)
        if prof.kind == "up_down" and (prof.rate_nm_s == 0.0 or
                                       prof.peak_nm * prof.rate_nm_s <= 0.0):
            setup.refuse(("scenario", "profile", "peak_nm"),
                         "profile up_down: rate_nm_s and peak_nm must be non-zero and of one sign",
                         setup.scenario_path)


def parameters(setup):
    """{PARAMETERS name: SI value} (absolute pressures) of the setup's plant, dt aside."""
    p = setup.plant
    m, g, o, s, v, f = (p.mechanics, p.gear_set, p.orifices, p.supply, p.volumes, p.fluid)
    oil = p.oil
    left = p.cylinder.end_stop == "left"
    values = dict(
        j_spool=m.spool_inertia_kgm2, j_sleeve=m.sleeve_inertia_kgm2,
        spring_stiffness=m.spring_stiffness_nm_per_rad, stop_angle=m.stop_angle_deg * DEG,
        stop_stiffness=m.stop_stiffness_nm_per_rad, stop_damping=m.stop_damping_nms_per_rad,
        # the oil films (spool in sleeve, sleeve in housing), given at 40 deg C: they
        # follow the viscosity, as the star's leakage follows its inverse
        b_spool=m.spool_sleeve_damping_nms_per_rad * viscosity_ratio(oil),
        b_column=m.column_damping_nms_per_rad,
        b_sleeve=m.sleeve_damping_nms_per_rad * viscosity_ratio(oil), tau_coulomb=m.coulomb_friction_nm,
        tau_stiction=m.stiction_nm, stribeck_velocity=m.stribeck_velocity_rad_s,
        stick_velocity=m.stick_velocity_rad_s,
        # the star's leakage is laminar: given at 40 deg C, it scales with 1/viscosity
        displacement=g.displacement_m3_per_rev / (2.0 * math.pi),
        leakage=g.leakage_m3_s_pa / viscosity_ratio(oil),
        a_under=o.underlap_area_m2, a_full=o.full_area_m2, under_angle=o.underlap_deg * DEG,
        full_angle=o.full_open_deg * DEG, a10=o.a10_area_m2, a1314=o.a1314_area_m2,
        a1314_open=o.a1314_open_deg * DEG, a1314_full_angle=o.a1314_full_deg * DEG,
        supply_flow=s.flow_m3_s, relief_pressure=s.relief_pressure_pa,
        relief_gain=s.relief_gain_m3_s_pa, check_a1=s.check_a1_m3_s_pa2,
        check_a2=s.check_a2_m3_s_pa,
        v1=v.v1_m3, v2=v.v2_m3, v2r=v.v2r_m3,
        vr=v.emptied_port_m3 if left else v.full_chamber_m3,
        vl=v.full_chamber_m3 if left else v.emptied_port_m3,
        beta0=oil.bulk_modulus_pa, air_fraction=oil.air_fraction, air_exponent=oil.air_exponent,
        p_atm=oil.atmospheric_pressure_pa, rho=f.oil_density_kg_m3, cd=f.flow_coefficient,
        p_transition=f.laminar_transition_pa,
        tank_pressure=oil.atmospheric_pressure_pa + f.tank_pressure_pa)
    if set(values) | {"dt"} != set(PARAMETERS):
        raise RuntimeError("end-stop parameters out of step with rig_plant_models.steering_unit_end_stop.unit")
    return values


_PRESSURES = (5, 6, 7, 8, 9)      # p1, p2, p2r, pr, pl in the kernel's outputs


class EndStopArticlePlant:
    COMMANDS = ("robot_torque_nm",)
    SENSORS = SENSORS
    TRUTH = SENSORS + TRUTH           # sensors first; pressures gauge in both

    def oil_ledger(self):
        return self.plant.oil_ledger()

    def __init__(self, setup):
        self.plant = EndStopPlant(parameters(setup), setup.period_s,
                                  setup.plant.simulation.substep_s)
        self.p_atm = setup.plant.oil.atmospheric_pressure_pa
        self.cycles = int(round(setup.scenario.duration_s / setup.period_s)) \
            if setup.scenario else 1
        self._out = self._outputs(0.0, self.plant.outputs())

    def _outputs(self, tau, y):
        y = y.tolist()
        for i in _PRESSURES:
            y[i] -= self.p_atm
        p1, p2, p2r, pr, pl = (y[i] for i in _PRESSURES)
        return [tau, y[0], y[1], p1, p2, p2r, pr, pl] + y

    def outputs(self):
        return self._out

    def step(self, commands, k, split=None):
        """One period with commands; split = (earlier commands, n): the first n substeps
        still under the earlier commands (the bench's transport delay)."""
        y = split_step(self.plant.step, commands, split, self.plant.n_substeps)
        self._out = self._outputs(commands[0], y)
        return self._out


def make_plant(setup):
    return EndStopArticlePlant(setup)
