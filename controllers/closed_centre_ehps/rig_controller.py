"""The rig controller: boost-curve reference, pre-filter, chamber pressure loops, load force.

Inputs are the rig's sensors in SI units (names as the DBC codec produces them); outputs
are the five servo-valve spool references. In `closed_centre` mode the reference pressure
is the boost curve p_L(T, q) of eq 5, including the load-flow term of eq 14 (q = A_p*v/q_p,
v from a filtered derivative of rack position), shaped by the pre-filter, split into the
two chambers on top of the mean-pressure offset and tracked by one eq 13 loop per chamber.
In `open_centre` mode the hydromechanical valve does the work: the assistance servo valves
stay closed (the shut-off valves isolate them) and only the load cylinder is controlled.

`RigController` builds the design from its components (each module's class: constants,
checks, state at reset) and runs each period as one compiled kernel,
`rig_controller_step`, made of the components' own per-sample laws (`chamber_pressure_step`,
`load_force_step`, `prefilter_step`, the boost curve's `open_centre_load_pressure`) on one
state and one parameter array: about 1.3 µs a period (benchmarks/plant_step.py).
"""
from dataclasses import dataclass
from enum import auto

import numpy as np

from rig.kernels import Layout, compiled
from rig_controllers.closed_centre_ehps.boost import open_centre_load_pressure
from rig_controllers.closed_centre_ehps.load_force import (
    N_LOAD_PARAMETERS,
    N_LOAD_STATE,
    LoadForceController,
    LoadState,
    load_force_step,
    spring_force,
)
from rig_controllers.closed_centre_ehps.prefilter import (
    N_PREFILTER_PARAMETERS,
    N_PREFILTER_STATE,
    make_prefilter,
    prefilter_step,
)
from rig_controllers.closed_centre_ehps.pressure import (
    N_CHAMBER_STATE,
    ChamberParam,
    ChamberPressureController,
    ChamberState,
    chamber_pressure_step,
)
from rig_controllers.discrete import filtered_derivative, first_order_df2t
from rig_controllers.vehicle_tyre import (
    N_VEHICLE_PARAMETERS,
    N_VEHICLE_STATE,
    VehicleParam,
    VehicleState,
    VehicleTyreModel,
    vehicle_tyre_step,
)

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
    "vehicle_yaw_rate_rad_s", "vehicle_lateral_acceleration_m_s2", "front_slip_angle_rad",
    "front_lateral_force_n", "bore_torque_nm", "aligning_moment_nm",
)
MODES = ("closed_centre", "open_centre")


class Out(Layout):
    """The kernel's output array: the COMMANDS, then the INTERNALS, in their order."""
    RIGHT_METER_IN_VALVE_FRAC = auto()
    RIGHT_METER_OUT_VALVE_FRAC = auto()
    LEFT_METER_IN_VALVE_FRAC = auto()
    LEFT_METER_OUT_VALVE_FRAC = auto()
    LOAD_VALVE_FRAC = auto()
    BOOST_PRESSURE_PA = auto()
    REFERENCE_LOAD_PRESSURE_PA = auto()
    REFERENCE_RIGHT_PRESSURE_PA = auto()
    REFERENCE_LEFT_PRESSURE_PA = auto()
    KQ_HAT_RIGHT_M3_S = auto()
    KC_HAT_RIGHT_M3_S_PA = auto()
    KQ_HAT_LEFT_M3_S = auto()
    KC_HAT_LEFT_M3_S_PA = auto()
    RACK_VELOCITY_M_S = auto()
    LOAD_FORCE_REFERENCE_N = auto()
    VEHICLE_YAW_RATE_RAD_S = auto()
    VEHICLE_LATERAL_ACCELERATION_M_S2 = auto()
    FRONT_SLIP_ANGLE_RAD = auto()
    FRONT_LATERAL_FORCE_N = auto()
    BORE_TORQUE_NM = auto()
    ALIGNING_MOMENT_NM = auto()


if Out.names() != COMMANDS + INTERNALS:
    raise RuntimeError("rig_controller: layout Out out of step with COMMANDS and INTERNALS")

# the kernel's state array: the rack-velocity filter's, then each component's from its offset
S_VELOCITY_Z = 0
S_LOAD = 1
S_PREFILTER = S_LOAD + N_LOAD_STATE
S_RIGHT = S_PREFILTER + N_PREFILTER_STATE
S_LEFT = S_RIGHT + N_CHAMBER_STATE
S_VEHICLE = S_LEFT + N_CHAMBER_STATE
N_STATE = S_VEHICLE + N_VEHICLE_STATE


class Param(Layout):
    """The controller's own parameters, at the start of its parameter array (the load
    loop's, the pre-filter's, the chamber loops' and the vehicle-tyre model's follow: K_LOAD,
    K_PREFILTER, K_CHAMBER, K_VEHICLE)."""
    CLOSED_CENTRE = auto()
    FLOW_PER_VELOCITY = auto()
    MAX_LOAD_PRESSURE = auto()
    OFFSET = auto()
    VELOCITY_B0 = auto()
    VELOCITY_B1 = auto()
    VELOCITY_A1 = auto()
    VALVE = auto()


N_VALVE_CONSTANTS = 6                   # OpenCentreValve.load_pressure_constants()
K_LOAD = Param.VALVE + N_VALVE_CONSTANTS
K_PREFILTER = K_LOAD + N_LOAD_PARAMETERS
K_CHAMBER = K_PREFILTER + N_PREFILTER_PARAMETERS
# the chamber loops' parameters are one set for both sides (ChamberPressureController)
K_VEHICLE = K_CHAMBER + len(ChamberParam)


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
                 servo_valve_area_m2, valve_natural_hz, tyre_stiffness_n_per_m,
                 vehicle=None):
        """vehicle: a VehicleTyreModel, whose rack force the load cylinder applies; None:
        the spring tyre of tyre_stiffness_n_per_m."""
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
        v = self._velocity
        own = [1.0 if self.closed_centre else 0.0, self.flow_per_velocity,
               self.max_load_pressure, self.offset, v.b[0], v.b[1], v.a[1],
               *valve.load_pressure_constants()]
        self.vehicle = vehicle
        # without a vehicle its block is there, switched off (the kernel reads its ON)
        vehicle_parameters = vehicle.parameters() if vehicle is not None \
            else [0.0] * N_VEHICLE_PARAMETERS
        self._params = np.array(own + self.load.parameters() + self.prefilter.parameters()
                                + self.right.parameters() + vehicle_parameters)
        if len(self._params) != K_VEHICLE + N_VEHICLE_PARAMETERS:
            raise RuntimeError("rig_controller: parameter blocks out of step with K_*")
        self._table = self.prefilter.table
        self._state = np.zeros(N_STATE)
        self._out = np.zeros(len(Out))
        self.reset()

    def reset(self):
        s = self._state
        self._velocity.reset(0.0)
        s[S_VELOCITY_Z] = self._velocity.z[0]
        s[S_LOAD:S_LOAD + N_LOAD_STATE] = self.load.initial_state()
        s[S_PREFILTER:S_PREFILTER + N_PREFILTER_STATE] = self.prefilter.initial_state(0.0)
        s[S_RIGHT:S_RIGHT + N_CHAMBER_STATE] = self.right.initial_state()
        s[S_LEFT:S_LEFT + N_CHAMBER_STATE] = self.left.initial_state()
        s[S_VEHICLE:S_VEHICLE + N_VEHICLE_STATE] = VehicleTyreModel.initial_state()
        self._first = True

    def step(self, m):
        """One control period. m: dict of MEASUREMENTS. Returns the COMMANDS as a tuple."""
        x_rack = m["rack_position_m"]
        if self._first:
            self._velocity.reset(x_rack)     # start from rest wherever the rack is
            self._state[S_VELOCITY_Z] = self._velocity.z[0]
            if self.vehicle is not None:
                # the tyres untwisted at the wheels' angle now (the vehicle running straight)
                self._state[S_VEHICLE + VehicleState.WHEEL_ANGLE] = \
                    x_rack / self.vehicle.steering_arm
            self._first = False
        rig_controller_step(self._state, self._params, self._table,
                            m["torsion_bar_torque_nm"], x_rack,
                            m["load_cylinder_force_n"], m["right_chamber_pressure_pa"],
                            m["left_chamber_pressure_pa"], self._out)
        out = self._out.tolist()
        self.internals = out[len(COMMANDS):]
        return tuple(out[:len(COMMANDS)])


@compiled
def boost_reference(torque_nm, rack_velocity_m_s, c):
    """Static reference p_L(T, q) of eq 5 with the load-flow term of eq 14, limited to the
    configured maximum (parameters c, K_*)."""
    q = c[Param.FLOW_PER_VELOCITY] * rack_velocity_m_s
    q = 0.8 if q > 0.8 else (-0.8 if q < -0.8 else q)
    p = open_centre_load_pressure(torque_nm, q, c[Param.VALVE], c[Param.VALVE + 1], c[Param.VALVE + 2],
                                  c[Param.VALVE + 3], c[Param.VALVE + 4], c[Param.VALVE + 5])
    m = c[Param.MAX_LOAD_PRESSURE]
    return m if p > m else (-m if p < -m else p)


@compiled("void(f8[:], f8[:], f8[:], f8, f8, f8, f8, f8, f8[:])")
def rig_controller_step(s, c, table, torque, x_rack, load_force, p_right, p_left, out):
    """One control period of the rig controller with state s and parameters c: writes the
    COMMANDS, then the INTERNALS, into out."""
    v, z = first_order_df2t(c[Param.VELOCITY_B0], c[Param.VELOCITY_B1], c[Param.VELOCITY_A1],
                            s[S_VELOCITY_Z], x_rack)
    s[S_VELOCITY_Z] = z
    p_static = boost_reference(torque, v, c)
    if c[K_VEHICLE + VehicleParam.ON] > 0.5:
        f_ref = vehicle_tyre_step(s, S_VEHICLE, c, K_VEHICLE, x_rack)
    else:
        f_ref = spring_force(c, K_LOAD, x_rack)
    load_cmd = load_force_step(s, S_LOAD, c, K_LOAD, f_ref, load_force)
    if c[Param.CLOSED_CENTRE] > 0.5:
        p_ref = prefilter_step(s, S_PREFILTER, c, K_PREFILTER, table, p_static, torque)
        pr_ref = c[Param.OFFSET] + (p_ref if p_ref > 0.0 else 0.0)
        pl_ref = c[Param.OFFSET] + (-p_ref if p_ref < 0.0 else 0.0)
        ri, ro = chamber_pressure_step(s, S_RIGHT, c, K_CHAMBER, pr_ref, p_right)
        li, lo = chamber_pressure_step(s, S_LEFT, c, K_CHAMBER, pl_ref, p_left)
    else:       # the hydromechanical valve works; the assistance servo valves stay shut
        p_ref = pr_ref = pl_ref = 0.0
        ri = ro = li = lo = 0.0
    out[Out.RIGHT_METER_IN_VALVE_FRAC] = ri
    out[Out.RIGHT_METER_OUT_VALVE_FRAC] = ro
    out[Out.LEFT_METER_IN_VALVE_FRAC] = li
    out[Out.LEFT_METER_OUT_VALVE_FRAC] = lo
    out[Out.LOAD_VALVE_FRAC] = load_cmd
    out[Out.BOOST_PRESSURE_PA] = p_static
    out[Out.REFERENCE_LOAD_PRESSURE_PA] = p_ref
    out[Out.REFERENCE_RIGHT_PRESSURE_PA] = pr_ref
    out[Out.REFERENCE_LEFT_PRESSURE_PA] = pl_ref
    out[Out.KQ_HAT_RIGHT_M3_S] = s[S_RIGHT + ChamberState.KQ]
    out[Out.KC_HAT_RIGHT_M3_S_PA] = s[S_RIGHT + ChamberState.KC]
    out[Out.KQ_HAT_LEFT_M3_S] = s[S_LEFT + ChamberState.KQ]
    out[Out.KC_HAT_LEFT_M3_S_PA] = s[S_LEFT + ChamberState.KC]
    out[Out.RACK_VELOCITY_M_S] = v
    out[Out.LOAD_FORCE_REFERENCE_N] = s[S_LOAD + LoadState.FORCE_REF]
    out[Out.VEHICLE_YAW_RATE_RAD_S] = s[S_VEHICLE + VehicleState.YAW_RATE]
    out[Out.VEHICLE_LATERAL_ACCELERATION_M_S2] = s[S_VEHICLE + VehicleState.LATERAL_ACCELERATION]
    out[Out.FRONT_SLIP_ANGLE_RAD] = s[S_VEHICLE + VehicleState.FRONT_SLIP]
    out[Out.FRONT_LATERAL_FORCE_N] = s[S_VEHICLE + VehicleState.FRONT_FORCE]
    out[Out.BORE_TORQUE_NM] = s[S_VEHICLE + VehicleState.BORE_TORQUE]
    out[Out.ALIGNING_MOMENT_NM] = s[S_VEHICLE + VehicleState.ALIGNING_MOMENT]
