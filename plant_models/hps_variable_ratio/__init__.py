"""Test article `hps_variable_ratio`, the plant: a passenger-car hydraulic power steering at
parking, with a variable-ratio rack and pinion (paper: hps-variable-ratio-rack-pinion): the
12-DOF mechanism (eq 1-2), the supply line (eq 3-9), the open-centre rotary valve (eq 10-14).

The rig computer's part is the driver: a steering robot whose torque it commands (a
position servo for the steering-wheel rate inputs, open-loop torque for the ramps).

This module is the article's plant entry point (rig.config.article.PlantModule). The article's
own files:
    plant_models/hps_variable_ratio/      this entry point; mechanics.py (the 12-DOF
                                          mechanism), supply_line.py (tube, hose, tube),
                                          plant.py (valve, load pressure, the kernel)
    controllers/hps_variable_ratio/       the steering robot
    config/hps_variable_ratio/            bench.toml, plant.toml, the DBC, scenarios/
    plant_models/hps_variable_ratio/modal.py               the modal analysis against rack position
    tools/studies/hps_variable_ratio.py   the paper's CR vs VR responses
    tests/test_hps_variable_ratio.py
"""
from typing import Literal

from pydantic import Field

from rig.config.schema import Strict, span, span0
from rig.kernels import split_step
from rig.units import DEG
from rig_plant_models.hps_variable_ratio.mechanics import MECH_PARAMETERS
from rig_plant_models.hps_variable_ratio.plant import HYD_PARAMETERS, SENSORS, TRUTH, HpsPlant
from rig_plant_models.hps_variable_ratio.supply_line import LineElement
from rig_plant_models.oil import OilGrade, check_oil, kinematic_viscosity_m2_s

# plant.toml key -> kernel parameter (SI; the key names carry the units)
MECHANICS = {
    "steering_wheel_inertia_kgm2": "j_sw", "column_inertia_kgm2": "j_c",
    "pinion_inertia_kgm2": "j_p", "housing_mass_kg": "m_h", "rack_mass_kg": "m_r",
    "road_wheel_inertia_kgm2": "j_fw", "contact_patch_inertia_kgm2": "j_cp",
    "wheel_lateral_mass_kg": "m_fw", "front_body_mass_kg": "m_v",
    "column_stiffness_nm_per_rad": "k_c", "torsion_bar_stiffness_nm_per_rad": "k_b",
    "mesh_stiffness_nm_per_rad": "k_p", "tie_rod_stiffness_n_per_m": "k_tr",
    "tyre_torsional_stiffness_nm_per_rad": "k_tro", "housing_mount_stiffness_n_per_m": "k_v",
    "suspension_lateral_stiffness_n_per_m": "k_s", "tyre_lateral_stiffness_n_per_m": "k_t",
    "column_damping_nms_per_rad": "c_c", "torsion_bar_damping_nms_per_rad": "c_b",
    "mesh_damping_nms_per_rad": "c_p", "tie_rod_damping_ns_per_m": "c_tr",
    "tyre_torsional_damping_nms_per_rad": "c_tro", "housing_mount_damping_ns_per_m": "c_v",
    "suspension_lateral_damping_ns_per_m": "c_s", "tyre_lateral_damping_ns_per_m": "c_t",
    "steering_arm_m": "arm",
    "column_friction_nm": "f_column", "rack_friction_n": "f_rack",
    "kingpin_friction_nm": "f_kingpin", "tyre_scrub_torque_nm": "f_scrub",
    "friction_velocity_rad_s": "friction_velocity",
    "rack_friction_velocity_m_s": "friction_velocity_rack",
}
VALVE = {
    "spool_radius_m": "valve_radius", "short_edge_gap_m": "short_gap",
    "long_edge_gap_m": "long_gap", "short_edge_width_m": "short_width",
    "long_edge_width_m": "long_width", "leak_area_m2": "leak_area",
    "open_limit_rad": "open_limit",
}
HYDRAULICS = {
    "flow_coefficient": "cd", "oil_density_kg_m3": "rho", "bulk_modulus_pa": "beta",
    "half_chamber_volume_m3": "v_half", "piston_area_m2": "piston_area",
    "pump_flow_m3_s": "pump_flow", "relief_pressure_pa": "relief_pressure",
    "relief_gain_m3_s_pa": "relief_gain",
}


POSITIVE = ("inertia", "mass", "velocity", "arm", "radius", "width", "volume", "area",
            "flow", "density", "coefficient", "bulk", "pressure", "limit", "gain")


def _section(name, keys, extra=None):
    """A strict table of float keys: positive where a zero would divide or make no sense
    (masses, inertias, friction velocities, geometry), non-negative otherwise."""
    fields = {k: (float, span(0, 1.0e10) if any(w in k for w in POSITIVE) else span0(1.0e10))
              for k in keys}
    fields.update(extra or {})
    from pydantic import create_model
    return create_model(name, __base__=Strict, **fields)


MechanicsSection = _section("MechanicsSection", MECHANICS)
ValveSection = _section("ValveSection", VALVE)
HydraulicsSection = _section("HydraulicsSection", HYDRAULICS, {
    "valve_inlet_volume_m3": (float, span0(1.0e-3))})


class RackSection(Strict):
    variable_ratio: bool = True               # false: the centre gain over the whole travel
    centre_gain_deg_per_mm: float = span(0, 100.0)
    end_gain_deg_per_mm: float = span(0, 100.0)
    centre_half_width_m: float = span0(0.2)
    transition_end_m: float = span(0, 0.2)
    travel_m: float = span(0, 0.2)


class LineElementSection(Strict):
    # under 1 mm, shorter than its own bore, no line: its capacitance A*L/beta vanishes
    # and the ladder's node pressures divide by it
    length_m: float = span(1.0e-3, 20.0, lo_open=False)
    # a steering line's bore is 6-13 mm; under 1 mm no line (its area and impedance divide)
    diameter_m: float = span(1.0e-3, 0.1, lo_open=False)
    bulk_modulus_pa: float = span(1.0e7, 3.0e9)
    sections: int = Field(ge=1, le=64)


class SupplyLineSection(Strict):
    tube_pump: LineElementSection
    hose: LineElementSection
    tube_valve: LineElementSection


class SimulationSection(Strict):
    substep_s: float = span(1.0e-7, 1.0e-3, lo_open=False)


class PlantConfig(Strict):
    mechanics: MechanicsSection
    rack: RackSection
    valve: ValveSection
    oil: OilGrade
    hydraulics: HydraulicsSection
    supply_line: SupplyLineSection
    simulation: SimulationSection


PLANT_CONFIG = PlantConfig
# `rig analyze`: the modal analysis of the 12-DOF mechanics
ANALYSIS = "rig_plant_models.hps_variable_ratio.modal:run_analyze"


class DriverProfile(Strict):
    """The driver: `rate` turns the steering wheel at rate_rad_s from neutral (start_s on);
    `torque_ramp` raises the steering-wheel torque from 0 to final_nm in ramp_s, then holds."""
    kind: Literal["rate", "torque_ramp"]
    start_s: float = span0(60.0, 0.0)
    rate_rad_s: float = Field(default=1.0, ge=-10.0, le=10.0)
    final_nm: float = Field(default=5.0, ge=-20.0, le=20.0)
    ramp_s: float = span(0, 60.0, 1.0)


SCENARIO_SECTIONS = {"profile": DriverProfile}


def check(setup):
    check_oil(setup, setup.plant.oil)
    r = setup.plant.rack
    if not r.centre_half_width_m < r.transition_end_m <= r.travel_m:
        setup.refuse((("plant", "rack", "centre_half_width_m"), ("plant", "rack", "transition_end_m")),
                     "rack: needs centre_half_width_m < transition_end_m <= travel_m",
                     setup.plant_path)


def parameters(setup):
    """{kernel parameter: SI value} of the setup's plant (dt aside)."""
    p = setup.plant
    values = {v: getattr(p.mechanics, k) for k, v in MECHANICS.items()}
    values.update({v: getattr(p.valve, k) for k, v in VALVE.items()})
    values.update({v: getattr(p.hydraulics, k) for k, v in HYDRAULICS.items()})
    r = p.rack
    gc = r.centre_gain_deg_per_mm * DEG / 1.0e-3
    values.update(gain_centre=gc, gain_end=r.end_gain_deg_per_mm * DEG / 1.0e-3
                  if r.variable_ratio else gc,
                  gain_x1=r.centre_half_width_m, gain_x2=r.transition_end_m)
    if set(values) | {"dt"} != set(MECH_PARAMETERS + HYD_PARAMETERS):
        raise RuntimeError("power-steering parameters out of step with rig_plant_models.hps_variable_ratio.plant")
    return values


def oil_viscosity_pa_s(setup):
    """The oil's dynamic viscosity at its temperature (the lines' laminar resistance)."""
    return kinematic_viscosity_m2_s(setup.plant.oil) * setup.plant.hydraulics.oil_density_kg_m3


def line_elements(setup):
    s = setup.plant.supply_line
    return [LineElement(e.length_m, e.diameter_m, e.bulk_modulus_pa, e.sections)
            for e in (s.tube_pump, s.hose, s.tube_valve)]


class HpsArticlePlant:
    COMMANDS = ("robot_torque_nm",)
    SENSORS = SENSORS
    TRUTH = SENSORS + TRUTH

    def oil_ledger(self):
        return self.plant.oil_ledger()

    def __init__(self, setup):
        h = setup.plant.hydraulics
        self.plant = HpsPlant(parameters(setup), setup.period_s,
                              setup.plant.simulation.substep_s, line_elements(setup),
                              oil_viscosity_pa_s(setup), h.valve_inlet_volume_m3)
        self.cycles = int(round(setup.scenario.duration_s / setup.period_s)) \
            if setup.scenario else 1

    def outputs(self):
        return self.plant.outputs().tolist()

    def step(self, commands, k, split=None):
        """One period with the commanded torque; split = (earlier commands, n): the first
        n substeps under the earlier torque (the bench's transport delay)."""
        return split_step(self.plant.step, commands, split, self.plant.n_substeps).tolist()


def make_plant(setup):
    return HpsArticlePlant(setup)
