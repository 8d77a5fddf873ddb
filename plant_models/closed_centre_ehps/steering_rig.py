"""The closed-centre EHPS test rig as a fixed-step plant (paper: Dell'Amico & Krus).

Mechanics (eq 1-2): steering wheel/column inertia J_sw on the torsion bar K_t, rack mass
M_rw through the gear ratio R_t, static column friction F_f and a pressure-dependent rack
friction (spring/hysteresis element). Hydraulics: two assistance chambers fed either by the
open-centre valve bridge from a 9 l/min pump (eq 3-7) or by four closed-centre servo valves
(meter-in and meter-out per chamber, eq 9-11) from a constant supply, each chamber with an
anti-cavitation valve from tank; the load cylinder with its own four-way servo valve pushes
on the rack. Pressures are absolute inside (the tank at its own pressure; the sensors read
gauge), and every volume's bulk modulus is the end-stop paper's eq 7 (oil with its free
air) in series with its wall's (rig_plant_models.hydraulics.oil_volume_gain). Every servo valve has second-order spool
dynamics (eq 12, 150 Hz, 0.7) inside a spool-position loop with integral trim. The driver
is a PID on steering-wheel angle.

Integration: fixed substep. Mechanics by semi-implicit (symplectic) Euler; every hydraulic
volume by a linearly implicit Euler step,
    p+ = p + h*sum(q) / (1 + h*G),  h = dt*beta/V,  G = -d(sum q)/dp,
which is unconditionally stable for the volume's own flow-pressure coefficient; for two
volumes joined by an orifice the pressure difference decays by (1-hG)/(1+hG) per step, so
the coupled network stays bounded at any step. A clamp holds p at or above 0 absolute; with
the air and the suction valves it has nothing to do (tests/test_oil_ledger.py).

The kernel is numba-compiled: state and parameters are float arrays indexed by the named
constants below. `SteeringRigPlant` wraps them as a pure object: parameters in,
`step(commands, driver_reference) -> sensors`, explicit state, no I/O, no clock.
"""
import math
from dataclasses import dataclass, fields
from enum import auto

import numpy as np

from rig.kernels import Layout, compiled, ledger_values, load_kernel, substeps_per_period
from rig_plant_models.hydraulics import (
    elastic_then_sliding,
    kept_volume_step,
    oil_volume_gain,
    open_centre_area,
    orifice_flow,
    spool_transition,
    with_suction_valve,
)

# --- state and output layouts -----------------------------------------------------------------


class State(Layout):
    """The state array; the servo valves' states follow from VALVE0: 5 valves x (spool
    position, spool velocity, spool-loop integral), valve k's from VALVE0 + 3 k."""
    THETA_SW = auto()
    OMEGA_SW = auto()
    X_RW = auto()
    V_RW = auto()
    P_RIGHT = auto()
    P_LEFT = auto()
    P_PUMP = auto()
    Z_FRICTION = auto()
    P_LOAD_A = auto()
    P_LOAD_B = auto()
    DRIVER_INTEGRAL = auto()
    VALVE0 = auto()


# the servo valves, in the command order
VALVE_RIGHT_IN, VALVE_RIGHT_OUT, VALVE_LEFT_IN, VALVE_LEFT_OUT, VALVE_LOAD = 0, 1, 2, 3, 4
N_VALVES = 5


class Ledger(Layout):
    """The oil ledger, after the valves' states: the oil (m^3) through each port since the
    reset, in the direction its name gives (each orifice's flow at a substep's start, times
    the substep), and per volume the oil its pressure stored, sum V/beta dp, the inflow
    the step did not store and the oil cavitation created
    (rig_plant_models.hydraulics.kept_volume_step). For every volume its ports' oil is its
    growth plus the stored and the unstored oil less the cavitated: the balance
    tests/test_oil_ledger.py checks on replays. "Source" is the supply (closed
    centre) or the pump volume (open centre)."""
    OIL_SOURCE_TO_RIGHT = State.VALVE0 + 3 * N_VALVES
    OIL_RIGHT_TO_TANK = auto()
    OIL_SOURCE_TO_LEFT = auto()
    OIL_LEFT_TO_TANK = auto()
    OIL_PUMP = auto()                 # the pump into its volume (open centre)
    OIL_RELIEF = auto()               # the pump volume to tank, through the relief valve
    OIL_SUPPLY_TO_LOAD_A = auto()
    OIL_LOAD_A_TO_TANK = auto()
    OIL_SUPPLY_TO_LOAD_B = auto()
    OIL_LOAD_B_TO_TANK = auto()
    OIL_TANK_TO_RIGHT = auto()        # the chambers' suction valves
    OIL_TANK_TO_LEFT = auto()
    STORED_PUMP = auto()              # per volume: rig_plant_models.hydraulics.kept_volume_step
    UNSTORED_PUMP = auto()
    CAVITATED_PUMP = auto()
    STORED_RIGHT = auto()
    UNSTORED_RIGHT = auto()
    CAVITATED_RIGHT = auto()
    STORED_LEFT = auto()
    UNSTORED_LEFT = auto()
    CAVITATED_LEFT = auto()
    STORED_LOAD_A = auto()
    UNSTORED_LOAD_A = auto()
    CAVITATED_LOAD_A = auto()
    STORED_LOAD_B = auto()
    UNSTORED_LOAD_B = auto()
    CAVITATED_LOAD_B = auto()


N_STATE = Ledger.end()


class Out(Layout):
    """The output array: the sensors (SENSOR_NAMES), then the truth logged beside them."""
    TORSION_BAR_TORQUE = auto()
    STEERING_WHEEL_ANGLE = auto()
    RACK_POSITION = auto()
    SUPPLY_PRESSURE = auto()
    RIGHT_PRESSURE = auto()
    LEFT_PRESSURE = auto()
    LOAD_FORCE = auto()
    DRIVER_TORQUE = auto()
    RACK_VELOCITY = auto()
    RACK_FRICTION = auto()


N_OUT = len(Out)

SENSOR_NAMES = (
    "torsion_bar_torque_nm", "steering_wheel_angle_rad", "rack_position_m",
    "supply_pressure_pa", "right_chamber_pressure_pa", "left_chamber_pressure_pa",
    "load_cylinder_force_n",
)
TRUTH_NAMES = SENSOR_NAMES + ("driver_torque_nm", "rack_velocity_m_s", "rack_friction_n")


@dataclass(frozen=True)


class RigParameters:
    """Physical parameters of the rig, SI units, pressures absolute. Values and reasons live
    in config/plant.toml (whose pressure levels are gauge: parameters() adds the
    atmosphere)."""
    steering_wheel_inertia_kgm2: float
    steering_wheel_damping_nms: float
    torsion_bar_stiffness_nm_per_rad: float
    gear_ratio_rad_per_m: float
    column_friction_nm: float
    column_friction_velocity_rad_s: float
    rack_mass_kg: float
    rack_damping_ns_per_m: float
    rack_friction_base_n: float
    rack_friction_per_pa: float
    rack_friction_stiffness_n_per_m: float
    piston_area_m2: float
    chamber_volume_m3: float
    # the oil: eq 7's air-free modulus, free air (fraction at the atmosphere) and its
    # exponent, the atmosphere, and the wall (hoses, tubes) in series
    oil_bulk_modulus_pa: float
    air_fraction: float
    air_exponent: float
    atmospheric_pressure_pa: float
    wall_bulk_modulus_pa: float
    oil_density_kg_m3: float
    flow_coefficient: float
    laminar_transition_pa: float
    supply_pressure_pa: float
    tank_pressure_pa: float
    suction_area_m2: float
    suction_cracking_pa: float
    servo_area_gradient_m2: float
    servo_rated_stroke: float
    valve_natural_frequency_hz: float
    valve_damping: float
    spool_loop_integral_gain: float
    spool_null_bias: float
    pump_flow_m3_s: float
    pump_volume_m3: float
    relief_pressure_pa: float
    oc_area_centre_m2: float
    oc_area_min_m2: float
    oc_area_max_m2: float
    oc_closing_torque_nm: float
    oc_area_softness_m2: float
    load_piston_area_m2: float
    load_chamber_volume_m3: float
    load_valve_area_m2: float
    load_valve_leak_area_m2: float
    open_centre_mode: float
    driver_kp_nm_per_rad: float
    driver_ki_nm_per_rad_s: float
    driver_kd_nms_per_rad: float
    substep_s: float

    def as_array(self) -> np.ndarray:
        return np.array([getattr(self, f.name) for f in fields(self)], dtype=np.float64)


class Param(Layout):
    """The parameter array: RigParameters' fields in their order (checked below), then the
    exact ZOH transition of the servo valves' second-order spool stage, derived from them."""
    STEERING_WHEEL_INERTIA_KGM2 = auto()
    STEERING_WHEEL_DAMPING_NMS = auto()
    TORSION_BAR_STIFFNESS_NM_PER_RAD = auto()
    GEAR_RATIO_RAD_PER_M = auto()
    COLUMN_FRICTION_NM = auto()
    COLUMN_FRICTION_VELOCITY_RAD_S = auto()
    RACK_MASS_KG = auto()
    RACK_DAMPING_NS_PER_M = auto()
    RACK_FRICTION_BASE_N = auto()
    RACK_FRICTION_PER_PA = auto()
    RACK_FRICTION_STIFFNESS_N_PER_M = auto()
    PISTON_AREA_M2 = auto()
    CHAMBER_VOLUME_M3 = auto()
    OIL_BULK_MODULUS_PA = auto()
    AIR_FRACTION = auto()
    AIR_EXPONENT = auto()
    ATMOSPHERIC_PRESSURE_PA = auto()
    WALL_BULK_MODULUS_PA = auto()
    OIL_DENSITY_KG_M3 = auto()
    FLOW_COEFFICIENT = auto()
    LAMINAR_TRANSITION_PA = auto()
    SUPPLY_PRESSURE_PA = auto()
    TANK_PRESSURE_PA = auto()
    SUCTION_AREA_M2 = auto()
    SUCTION_CRACKING_PA = auto()
    SERVO_AREA_GRADIENT_M2 = auto()
    SERVO_RATED_STROKE = auto()
    VALVE_NATURAL_FREQUENCY_HZ = auto()
    VALVE_DAMPING = auto()
    SPOOL_LOOP_INTEGRAL_GAIN = auto()
    SPOOL_NULL_BIAS = auto()
    PUMP_FLOW_M3_S = auto()
    PUMP_VOLUME_M3 = auto()
    RELIEF_PRESSURE_PA = auto()
    OC_AREA_CENTRE_M2 = auto()
    OC_AREA_MIN_M2 = auto()
    OC_AREA_MAX_M2 = auto()
    OC_CLOSING_TORQUE_NM = auto()
    OC_AREA_SOFTNESS_M2 = auto()
    LOAD_PISTON_AREA_M2 = auto()
    LOAD_CHAMBER_VOLUME_M3 = auto()
    LOAD_VALVE_AREA_M2 = auto()
    LOAD_VALVE_LEAK_AREA_M2 = auto()
    OPEN_CENTRE_MODE = auto()
    DRIVER_KP_NM_PER_RAD = auto()
    DRIVER_KI_NM_PER_RAD_S = auto()
    DRIVER_KD_NMS_PER_RAD = auto()
    SUBSTEP_S = auto()
    SPOOL_PHI11 = auto()
    SPOOL_PHI12 = auto()
    SPOOL_PHI21 = auto()
    SPOOL_PHI22 = auto()
    SPOOL_GAM1 = auto()
    SPOOL_GAM2 = auto()


if Param.names()[:Param.SPOOL_PHI11] != tuple(f.name for f in fields(RigParameters)):
    raise RuntimeError("steering_rig: layout Param out of step with RigParameters")


@compiled


def _valve_step(x, p, base, cmd, dt):
    """Advance one servo valve's spool (position, velocity, integral) by dt.

    The second-order stage of eq 12 is linear: it is advanced by its exact zero-order-hold
    transition (Phi, Gamma precomputed from the matrix exponential, Param.SPOOL_PHI*), the input
    u = reference + integral trim + null bias held over the substep.
    """
    pos = x[base]
    vel = x[base + 1]
    integ = x[base + 2] + p[Param.SPOOL_LOOP_INTEGRAL_GAIN] * (cmd - pos) * dt
    u = cmd + integ + p[Param.SPOOL_NULL_BIAS]
    x[base] = p[Param.SPOOL_PHI11] * pos + p[Param.SPOOL_PHI12] * vel + p[Param.SPOOL_GAM1] * u
    x[base + 1] = p[Param.SPOOL_PHI21] * pos + p[Param.SPOOL_PHI22] * vel + p[Param.SPOOL_GAM2] * u
    x[base + 2] = integ


@compiled("void(f8[:], f8[:], f8[:], f8, f8, i8, f8[:])")


def rig_advance(x, p, valve_cmd, theta_ref, omega_ref, n_sub, y):
    """Advance the rig state x by n_sub substeps holding valve_cmd and the driver reference.

    valve_cmd: spool position references, fractions of rated stroke: right meter-in,
    right meter-out, left meter-in, left meter-out in [0, 1]; load valve in [-1, 1].
    Writes the sensor and truth outputs at the end of the interval into y.
    """
    dt = p[Param.SUBSTEP_S]
    kt = p[Param.TORSION_BAR_STIFFNESS_NM_PER_RAD]
    rt = p[Param.GEAR_RATIO_RAD_PER_M]
    ap = p[Param.PISTON_AREA_M2]
    b0 = p[Param.OIL_BULK_MODULUS_PA]
    air = p[Param.AIR_FRACTION]
    nx = p[Param.AIR_EXPONENT]
    p0 = p[Param.ATMOSPHERIC_PRESSURE_PA]
    wall = p[Param.WALL_BULK_MODULUS_PA]
    rho = p[Param.OIL_DENSITY_KG_M3]
    cq = p[Param.FLOW_COEFFICIENT]
    ptr = p[Param.LAMINAR_TRANSITION_PA]
    ps = p[Param.SUPPLY_PRESSURE_PA]
    pt = p[Param.TANK_PRESSURE_PA]
    w_full = p[Param.SERVO_AREA_GRADIENT_M2] * p[Param.SERVO_RATED_STROKE]
    oc_mode = p[Param.OPEN_CENTRE_MODE] > 0.5
    friction = 0.0
    driver_torque = 0.0
    for _ in range(n_sub):
        theta = x[State.THETA_SW]
        omega = x[State.OMEGA_SW]
        xr = x[State.X_RW]
        vr = x[State.V_RW]
        pr = x[State.P_RIGHT]
        pl = x[State.P_LEFT]
        # driver: PID on steering-wheel angle
        err = theta_ref - theta
        x[State.DRIVER_INTEGRAL] += err * dt
        driver_torque = (p[Param.DRIVER_KP_NM_PER_RAD] * err
                         + p[Param.DRIVER_KI_NM_PER_RAD_S] * x[State.DRIVER_INTEGRAL]
                         + p[Param.DRIVER_KD_NMS_PER_RAD] * (omega_ref - omega))
        twist_torque = kt * (theta - rt * xr)
        # eq 1: column with static (smoothed Coulomb) friction
        col_fric = p[Param.COLUMN_FRICTION_NM] * math.tanh(omega / p[Param.COLUMN_FRICTION_VELOCITY_RAD_S])
        acc_sw = (driver_torque - twist_torque - p[Param.STEERING_WHEEL_DAMPING_NMS] * omega
                  - col_fric) / p[Param.STEERING_WHEEL_INERTIA_KGM2]
        # rack friction: spring/hysteresis element, break-out force rising with the chambers'
        # mean gauge pressure
        f_break = p[Param.RACK_FRICTION_BASE_N] + p[Param.RACK_FRICTION_PER_PA] * max(
            0.5 * (pr + pl) - p0, 0.0)
        z = elastic_then_sliding(x[State.Z_FRICTION], vr * dt,
                                 p[Param.RACK_FRICTION_STIFFNESS_N_PER_M], f_break)
        x[State.Z_FRICTION] = z
        friction = p[Param.RACK_FRICTION_STIFFNESS_N_PER_M] * z
        load_force = p[Param.LOAD_PISTON_AREA_M2] * (x[State.P_LOAD_A] - x[State.P_LOAD_B])
        # eq 2 with the spring C_rw*x_rw supplied by the load cylinder
        acc_rw = ((pr - pl) * ap + twist_torque * rt - p[Param.RACK_DAMPING_NS_PER_M] * vr + load_force
                  - friction) / p[Param.RACK_MASS_KG]
        omega += acc_sw * dt
        vr += acc_rw * dt
        x[State.OMEGA_SW] = omega
        x[State.V_RW] = vr
        x[State.THETA_SW] = theta + omega * dt
        x[State.X_RW] = xr + vr * dt
        xr_new = x[State.X_RW]
        # servo valve spools
        for k in range(N_VALVES):
            _valve_step(x, p, State.VALVE0 + 3 * k, valve_cmd[k], dt)
        # assistance chambers (right chamber grows with +x_rw)
        v_right = p[Param.CHAMBER_VOLUME_M3] + ap * xr_new
        v_left = p[Param.CHAMBER_VOLUME_M3] - ap * xr_new
        q_r = -ap * vr
        q_l = ap * vr
        g_r = 0.0
        g_l = 0.0
        if oc_mode:
            # eq 3-4 bridge: supply->right and left->tank open with A[-T]; supply->left and
            # right->tank close with A[T]; pump volume V_s fed by the constant-flow pump (eq 6)
            a_close = open_centre_area(twist_torque, p[Param.OC_AREA_CENTRE_M2],
                                       p[Param.OC_AREA_MIN_M2], p[Param.OC_AREA_MAX_M2],
                                       p[Param.OC_CLOSING_TORQUE_NM], p[Param.OC_AREA_SOFTNESS_M2])
            a_open = open_centre_area(-twist_torque, p[Param.OC_AREA_CENTRE_M2],
                                      p[Param.OC_AREA_MIN_M2], p[Param.OC_AREA_MAX_M2],
                                      p[Param.OC_CLOSING_TORQUE_NM], p[Param.OC_AREA_SOFTNESS_M2])
            pp = x[State.P_PUMP]
            q1, g1 = orifice_flow(a_open, pp - pr, cq, rho, ptr)    # pump -> right
            q2, g2 = orifice_flow(a_close, pr - pt, cq, rho, ptr)   # right -> tank
            q3, g3 = orifice_flow(a_close, pp - pl, cq, rho, ptr)   # pump -> left
            q4, g4 = orifice_flow(a_open, pl - pt, cq, rho, ptr)    # left -> tank
            q_r += q1 - q2
            g_r += g1 + g2
            q_l += q3 - q4
            g_l += g3 + g4
            q_pump = p[Param.PUMP_FLOW_M3_S] - q1 - q3
            g_pump = g1 + g3
            q_rel = 0.0
            if pp > p[Param.RELIEF_PRESSURE_PA]:
                # relief valve: stiff laminar characteristic above its cracking pressure
                g_rel = p[Param.PUMP_FLOW_M3_S] / 1.0e5
                q_rel = g_rel * (pp - p[Param.RELIEF_PRESSURE_PA])
                q_pump -= q_rel
                g_pump += g_rel
            kept_volume_step(x, State.P_PUMP, Ledger.STORED_PUMP, q_pump, g_pump, dt,
                             oil_volume_gain(pp, p[Param.PUMP_VOLUME_M3], dt, b0, air, nx, p0,
                                             wall))
            x[Ledger.OIL_PUMP] += dt * p[Param.PUMP_FLOW_M3_S]
            x[Ledger.OIL_RELIEF] += dt * q_rel
        else:
            # eq 9-10: meter-in from supply, meter-out to tank, per chamber
            a_ri = w_full * max(x[State.VALVE0 + 3 * VALVE_RIGHT_IN], 0.0)
            a_ro = w_full * max(x[State.VALVE0 + 3 * VALVE_RIGHT_OUT], 0.0)
            a_li = w_full * max(x[State.VALVE0 + 3 * VALVE_LEFT_IN], 0.0)
            a_lo = w_full * max(x[State.VALVE0 + 3 * VALVE_LEFT_OUT], 0.0)
            q1, g1 = orifice_flow(a_ri, ps - pr, cq, rho, ptr)
            q2, g2 = orifice_flow(a_ro, pr - pt, cq, rho, ptr)
            q3, g3 = orifice_flow(a_li, ps - pl, cq, rho, ptr)
            q4, g4 = orifice_flow(a_lo, pl - pt, cq, rho, ptr)
            q_r += q1 - q2
            g_r += g1 + g2
            q_l += q3 - q4
            g_l += g3 + g4
            x[State.P_PUMP] = ps
        x[Ledger.OIL_SOURCE_TO_RIGHT] += dt * q1
        x[Ledger.OIL_RIGHT_TO_TANK] += dt * q2
        x[Ledger.OIL_SOURCE_TO_LEFT] += dt * q3
        x[Ledger.OIL_LEFT_TO_TANK] += dt * q4
        # the chambers' anti-cavitation valves, from tank
        sa, sc = p[Param.SUCTION_AREA_M2], p[Param.SUCTION_CRACKING_PA]
        q_r, g_r = with_suction_valve(x, Ledger.OIL_TANK_TO_RIGHT, q_r, g_r, sa, pt, pr, sc, cq,
                                      rho, ptr, dt)
        q_l, g_l = with_suction_valve(x, Ledger.OIL_TANK_TO_LEFT, q_l, g_l, sa, pt, pl, sc, cq,
                                      rho, ptr, dt)
        # eq 11 per chamber, its modulus eq 7's at its pressure
        kept_volume_step(x, State.P_RIGHT, Ledger.STORED_RIGHT, q_r, g_r, dt,
                         oil_volume_gain(pr, v_right, dt, b0, air, nx, p0, wall))
        kept_volume_step(x, State.P_LEFT, Ledger.STORED_LEFT, q_l, g_l, dt,
                         oil_volume_gain(pl, v_left, dt, b0, air, nx, p0, wall))
        # load cylinder: chamber A grows with +x_rw; four-way valve with leakage at null
        pa = x[State.P_LOAD_A]
        pb = x[State.P_LOAD_B]
        u = x[State.VALVE0 + 3 * VALVE_LOAD]
        a_pos = p[Param.LOAD_VALVE_LEAK_AREA_M2] + p[Param.LOAD_VALVE_AREA_M2] * max(u, 0.0)
        a_neg = p[Param.LOAD_VALVE_LEAK_AREA_M2] + p[Param.LOAD_VALVE_AREA_M2] * max(-u, 0.0)
        qa1, ga1 = orifice_flow(a_pos, ps - pa, cq, rho, ptr)   # supply -> A
        qa2, ga2 = orifice_flow(a_neg, pa - pt, cq, rho, ptr)   # A -> tank
        qb1, gb1 = orifice_flow(a_neg, ps - pb, cq, rho, ptr)   # supply -> B
        qb2, gb2 = orifice_flow(a_pos, pb - pt, cq, rho, ptr)   # B -> tank
        al = p[Param.LOAD_PISTON_AREA_M2]
        kept_volume_step(x, State.P_LOAD_A, Ledger.STORED_LOAD_A, qa1 - qa2 - al * vr, ga1 + ga2, dt,
                         oil_volume_gain(pa, p[Param.LOAD_CHAMBER_VOLUME_M3] + al * xr_new, dt,
                                         b0, air, nx, p0, wall))
        kept_volume_step(x, State.P_LOAD_B, Ledger.STORED_LOAD_B, qb1 - qb2 + al * vr, gb1 + gb2, dt,
                         oil_volume_gain(pb, p[Param.LOAD_CHAMBER_VOLUME_M3] - al * xr_new, dt,
                                         b0, air, nx, p0, wall))
        x[Ledger.OIL_SUPPLY_TO_LOAD_A] += dt * qa1
        x[Ledger.OIL_LOAD_A_TO_TANK] += dt * qa2
        x[Ledger.OIL_SUPPLY_TO_LOAD_B] += dt * qb1
        x[Ledger.OIL_LOAD_B_TO_TANK] += dt * qb2
    y[Out.TORSION_BAR_TORQUE] = kt * (x[State.THETA_SW] - rt * x[State.X_RW])
    y[Out.STEERING_WHEEL_ANGLE] = x[State.THETA_SW]
    y[Out.RACK_POSITION] = x[State.X_RW]
    _gauge_outputs(x, p0, y)
    y[Out.LOAD_FORCE] = p[Param.LOAD_PISTON_AREA_M2] * (x[State.P_LOAD_A] - x[State.P_LOAD_B])
    y[Out.DRIVER_TORQUE] = driver_torque
    y[Out.RACK_VELOCITY] = x[State.V_RW]
    y[Out.RACK_FRICTION] = friction


@compiled("void(f8[:], f8[:], f8[:], i8, f8, f8, i8, f8[:])")


def rig_advance_delayed(x, p, cmds, n_earlier, theta_ref, omega_ref, n_sub, y):
    """rig_advance over n_sub substeps of which the first n_earlier still hold the earlier
    commands (the bench's transport delay), the rest the present ones: cmds is the earlier
    5 spool references, then the present 5. One call from Python for a delayed period, not
    two; the same substeps, so the same state to the bit."""
    rig_advance(x, p, cmds[:N_VALVES], theta_ref, omega_ref, n_earlier, y)
    rig_advance(x, p, cmds[N_VALVES:], theta_ref, omega_ref, n_sub - n_earlier, y)


@compiled


def _gauge_outputs(x, p0, y):
    """The pressure transducers read gauge."""
    y[Out.SUPPLY_PRESSURE] = x[State.P_PUMP] - p0
    y[Out.RIGHT_PRESSURE] = x[State.P_RIGHT] - p0
    y[Out.LEFT_PRESSURE] = x[State.P_LEFT] - p0


class SteeringRigPlant:
    """The rig as a pure discrete-time object: one `step` per control period."""

    def __init__(self, params: RigParameters, period_s: float):
        self.params = params
        self.n_substeps = substeps_per_period(period_s, params.substep_s)
        phi, gam = spool_transition(params.valve_natural_frequency_hz, params.valve_damping,
                                    params.substep_s)
        self._p = np.concatenate([params.as_array(), phi.ravel(), gam])
        self.state = np.zeros(N_STATE)
        self._y = np.zeros(N_OUT)
        self._cmd = np.zeros(N_VALVES)
        self._cmds = np.zeros(2 * N_VALVES)     # a delayed period's earlier and present
        self.reset()
        load_kernel(rig_advance, self.state, self._p, self._cmd, 0.0, 0.0, 1, self._y)
        load_kernel(rig_advance_delayed, self.state, self._p, self._cmds, 0, 0.0, 0.0, 1,
                    self._y)

    def reset(self):
        """Rig at rest, centred: the chambers at tank pressure, the supply at its own (the
        pump volume at tank in open centre), the load cylinder's chambers half-way between
        supply and tank (where its valve's equal null leakages hold them)."""
        p = self.params
        self.state[:] = 0.0
        self.state[State.P_PUMP] = p.supply_pressure_pa if not p.open_centre_mode \
            else p.tank_pressure_pa
        self.state[State.P_RIGHT] = p.tank_pressure_pa
        self.state[State.P_LEFT] = p.tank_pressure_pa
        self.state[State.P_LOAD_A] = 0.5 * (p.supply_pressure_pa + p.tank_pressure_pa)
        self.state[State.P_LOAD_B] = self.state[State.P_LOAD_A]
        self._y[:] = 0.0
        _gauge_outputs(self.state, p.atmospheric_pressure_pa, self._y)

    def step(self, valve_cmd, theta_ref_rad: float, omega_ref_rad_s: float,
             n_substeps=None) -> np.ndarray:
        """Hold valve_cmd (5 spool references) over one period (or n_substeps of it); return
        the outputs at its end (indices Y_*; names TRUTH_NAMES). The returned array is
        reused: copy to keep it."""
        self._cmd[:] = valve_cmd
        rig_advance(self.state, self._p, self._cmd, theta_ref_rad, omega_ref_rad_s,
                    self.n_substeps if n_substeps is None else n_substeps, self._y)
        return self._y

    def step_delayed(self, earlier_cmd, valve_cmd, n_earlier, theta_ref_rad: float,
                     omega_ref_rad_s: float) -> np.ndarray:
        """One period whose first n_earlier substeps still hold earlier_cmd (the bench's
        transport delay, rig.sim.plant_node) and the rest valve_cmd: as step(earlier_cmd,
        ..., n_earlier) then step(valve_cmd, ..., the rest), in one kernel call."""
        self._cmds[:] = [*earlier_cmd, *valve_cmd]
        rig_advance_delayed(self.state, self._p, self._cmds, n_earlier, theta_ref_rad,
                            omega_ref_rad_s, self.n_substeps, self._y)
        return self._y

    def outputs(self) -> np.ndarray:
        return self._y

    def oil_ledger(self):
        """The oil ledger since the reset (L's slots by name, m^3)."""
        return ledger_values(self.state, Ledger)
