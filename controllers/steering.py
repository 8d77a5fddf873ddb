"""The rig controller: boost-curve reference, pre-filter, chamber pressure loops, load force.

Inputs are the rig's sensors in SI units (names as the DBC codec produces them); outputs
are the five servo-valve spool references. In `closed_centre` mode the reference pressure
is the boost curve p_L(T, q) of eq 5, including the load-flow term of eq 14 (q = A_p*v/q_p,
v from a filtered derivative of rack position), shaped by the pre-filter, split into the
two chambers on top of the mean-pressure offset and tracked by one eq 13 loop per chamber.
In `open_centre` mode the hydromechanical valve does the work: the assistance servo valves
stay closed (the shut-off valves isolate them) and only the load cylinder is controlled.
"""
from dataclasses import dataclass

from controllers.discrete import filtered_derivative
from controllers.load_force import LoadForceController
from controllers.prefilter import make_prefilter
from controllers.pressure import ChamberPressureController

MEASUREMENTS = (
    "torsion_bar_torque_nm", "steering_wheel_angle_rad", "rack_position_m",
    "supply_pressure_pa", "right_chamber_pressure_pa", "left_chamber_pressure_pa",
    "load_cylinder_force_n",
)
COMMANDS = (
    "right_meter_in_valve_frac", "right_meter_out_valve_frac",
    "left_meter_in_valve_frac", "left_meter_out_valve_frac", "load_valve_frac",
)
INTERNALS = (
    "boost_pressure_pa", "reference_load_pressure_pa", "reference_right_pressure_pa",
    "reference_left_pressure_pa", "kq_hat_right_m3_s", "kc_hat_right_m3_s_pa",
    "kq_hat_left_m3_s", "kc_hat_left_m3_s_pa", "rack_velocity_m_s", "load_force_reference_n",
)
MODES = ("closed_centre", "open_centre")


@dataclass(frozen=True)
class PressureLoopSettings:
    crossover_hz: float
    gamma: float
    alpha: float
    valve_bias: float


@dataclass(frozen=True)
class LoadForceSettings:
    gain_per_n: float
    integral_time_s: float
    lead_zero_time_s: float
    lead_pole_time_s: float


class RigController:
    INTERNALS = INTERNALS

    def __init__(self, *, mode, prefilter, prefilter_break_hz, valve, mean_pressure_offset_pa,
                 max_load_pressure_pa, rack_velocity_cutoff_hz, dt_s, pressure_loop,
                 load_force, piston_area_m2, chamber_volume_m3, pump_volume_m3,
                 bulk_modulus_pa, supply_pressure_pa, flow_coefficient, oil_density_kg_m3,
                 servo_valve_area_m2, valve_natural_hz, tyre_stiffness_n_per_m):
        if mode not in MODES:
            raise ValueError(f"unknown mode {mode!r}; expected one of {MODES}")
        self.mode = mode
        self.closed_centre = mode == "closed_centre"
        self.mode_code = MODES.index(mode)          # as the status frame's VAL_ table
        self.valve = valve
        self.offset = mean_pressure_offset_pa
        self.max_load_pressure = max_load_pressure_pa
        self.flow_per_velocity = piston_area_m2 / valve.pump_flow_m3_s
        # eq 8 load volume of the open-centre valve: the two chambers in series, V_p/2
        self.prefilter = make_prefilter(
            prefilter, break_hz=prefilter_break_hz, valve=valve,
            load_volume_m3=0.5 * chamber_volume_m3, pump_volume_m3=pump_volume_m3,
            bulk_modulus_pa=bulk_modulus_pa, dt_s=dt_s)
        self._velocity = filtered_derivative(rack_velocity_cutoff_hz, dt_s)
        chamber = dict(dt_s=dt_s, crossover_hz=pressure_loop.crossover_hz,
                       gamma=pressure_loop.gamma, alpha=pressure_loop.alpha,
                       valve_natural_hz=valve_natural_hz, chamber_volume_m3=chamber_volume_m3,
                       bulk_modulus_pa=bulk_modulus_pa, supply_pressure_pa=supply_pressure_pa,
                       flow_coefficient=flow_coefficient, oil_density_kg_m3=oil_density_kg_m3,
                       valve_area_m2=servo_valve_area_m2, valve_bias=pressure_loop.valve_bias)
        self.right = ChamberPressureController(**chamber)
        self.left = ChamberPressureController(**chamber)
        self.load = LoadForceController(
            dt_s=dt_s, tyre_stiffness_n_per_m=tyre_stiffness_n_per_m,
            gain_per_n=load_force.gain_per_n, integral_time_s=load_force.integral_time_s,
            lead_zero_time_s=load_force.lead_zero_time_s,
            lead_pole_time_s=load_force.lead_pole_time_s)
        self.internals = [0.0] * len(INTERNALS)
        self._first = True

    def reset(self):
        self.prefilter.reset(0.0)
        self._velocity.reset(0.0)
        self.right.reset()
        self.left.reset()
        self.load.reset()
        self._first = True

    def boost_reference(self, torque_nm, rack_velocity_m_s):
        """Static reference p_L(T, q) of eq 5, limited to the configured maximum."""
        q = self.flow_per_velocity * rack_velocity_m_s
        q = 0.8 if q > 0.8 else (-0.8 if q < -0.8 else q)
        p = self.valve.load_pressure(torque_nm, q)
        m = self.max_load_pressure
        return m if p > m else (-m if p < -m else p)

    def step(self, m):
        """One control period. m: dict of MEASUREMENTS. Returns the COMMANDS as a tuple."""
        torque = m["torsion_bar_torque_nm"]
        x_rack = m["rack_position_m"]
        if self._first:
            self._velocity.reset(x_rack)     # start from rest wherever the rack is
            self._first = False
        v = self._velocity.step(x_rack)
        p_static = self.boost_reference(torque, v)
        load_cmd = self.load.step(x_rack, m["load_cylinder_force_n"])
        it = self.internals
        if self.closed_centre:
            p_ref = self.prefilter.step(p_static, torque)
            pr_ref = self.offset + (p_ref if p_ref > 0.0 else 0.0)
            pl_ref = self.offset + (-p_ref if p_ref < 0.0 else 0.0)
            ri, ro = self.right.step(pr_ref, m["right_chamber_pressure_pa"])
            li, lo = self.left.step(pl_ref, m["left_chamber_pressure_pa"])
        else:
            p_ref = pr_ref = pl_ref = 0.0
            ri = ro = li = lo = 0.0
        it[0] = p_static
        it[1] = p_ref
        it[2] = pr_ref
        it[3] = pl_ref
        it[4] = self.right.kq_hat
        it[5] = self.right.kc_hat
        it[6] = self.left.kq_hat
        it[7] = self.left.kc_hat
        it[8] = v
        it[9] = self.load.force_ref_n
        return (ri, ro, li, lo, load_cmd)
