"""The closed-centre EHPS test rig as a fixed-step plant (paper: Dell'Amico & Krus).

Mechanics (eq 1-2): steering wheel/column inertia J_sw on the torsion bar K_t, rack mass
M_rw through the gear ratio R_t, static column friction F_f and a pressure-dependent rack
friction (spring/hysteresis element). Hydraulics: two assistance chambers fed either by the
open-centre valve bridge from a 9 l/min pump (eq 3-7) or by four closed-centre servo valves
(meter-in and meter-out per chamber, eq 9-11) from a constant supply; the load cylinder with
its own four-way servo valve pushes on the rack. Every servo valve has second-order spool
dynamics (eq 12, 150 Hz, 0.7) inside a spool-position loop with integral trim. The driver
is a PID on steering-wheel angle.

Integration: fixed substep. Mechanics by semi-implicit (symplectic) Euler; every hydraulic
volume by a linearly implicit Euler step,
    p+ = p + h*sum(q) / (1 + h*G),  h = dt*beta/V,  G = -d(sum q)/dp,
which is unconditionally stable for the volume's own flow-pressure coefficient; for two
volumes joined by an orifice the pressure difference decays by (1-hG)/(1+hG) per step, so
the coupled network stays bounded at any step. Cavitation clamps p at 0.

The kernel is numba-compiled: state and parameters are float arrays indexed by the named
constants below. `SteeringRigPlant` wraps them as a pure object: parameters in,
`step(commands, driver_reference) -> sensors`, explicit state, no I/O, no clock.
"""
from dataclasses import dataclass, fields
import math

import numpy as np

from plant_models.hydraulics import open_centre_area, orifice_flow, spool_transition
from plant_models.hydraulics import volume_step as _volume_step
from plant_models.kernel import compiled, load_kernel, substeps_per_period

# --- state indices -------------------------------------------------------------------------
S_THETA_SW, S_OMEGA_SW, S_X_RW, S_V_RW = 0, 1, 2, 3
S_P_RIGHT, S_P_LEFT, S_P_PUMP = 4, 5, 6
S_Z_FRICTION = 7
S_P_LOAD_A, S_P_LOAD_B = 8, 9
S_DRIVER_INTEGRAL = 10
# servo valves: 5 valves x (spool position, spool velocity, spool-loop integral)
VALVE_RIGHT_IN, VALVE_RIGHT_OUT, VALVE_LEFT_IN, VALVE_LEFT_OUT, VALVE_LOAD = 0, 1, 2, 3, 4
N_VALVES = 5
S_VALVE0 = 11
N_STATE = S_VALVE0 + 3 * N_VALVES

# --- sensor (output) indices ----------------------------------------------------------------
Y_TORSION_BAR_TORQUE, Y_STEERING_WHEEL_ANGLE, Y_RACK_POSITION = 0, 1, 2
Y_SUPPLY_PRESSURE, Y_RIGHT_PRESSURE, Y_LEFT_PRESSURE, Y_LOAD_FORCE = 3, 4, 5, 6
Y_DRIVER_TORQUE, Y_RACK_VELOCITY, Y_RACK_FRICTION = 7, 8, 9
N_OUT = 10

SENSOR_NAMES = (
    "torsion_bar_torque_nm", "steering_wheel_angle_rad", "rack_position_m",
    "supply_pressure_pa", "right_chamber_pressure_pa", "left_chamber_pressure_pa",
    "load_cylinder_force_n",
)
TRUTH_NAMES = SENSOR_NAMES + ("driver_torque_nm", "rack_velocity_m_s", "rack_friction_n")


@dataclass(frozen=True)
class RigParameters:
    """Physical parameters of the rig, SI units. Values and reasons live in config/plant.toml."""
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
    bulk_modulus_pa: float
    oil_density_kg_m3: float
    flow_coefficient: float
    laminar_transition_pa: float
    supply_pressure_pa: float
    tank_pressure_pa: float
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


_P = {f.name: i for i, f in enumerate(fields(RigParameters))}
P_J, P_BSW, P_KT, P_RT = _P["steering_wheel_inertia_kgm2"], _P["steering_wheel_damping_nms"], \
    _P["torsion_bar_stiffness_nm_per_rad"], _P["gear_ratio_rad_per_m"]
P_FF, P_FFV = _P["column_friction_nm"], _P["column_friction_velocity_rad_s"]
P_M, P_BRW = _P["rack_mass_kg"], _P["rack_damping_ns_per_m"]
P_FR0, P_FRP, P_FRK = _P["rack_friction_base_n"], _P["rack_friction_per_pa"], \
    _P["rack_friction_stiffness_n_per_m"]
P_AP, P_VP, P_BETA, P_RHO, P_CQ, P_PTR = _P["piston_area_m2"], _P["chamber_volume_m3"], \
    _P["bulk_modulus_pa"], _P["oil_density_kg_m3"], _P["flow_coefficient"], \
    _P["laminar_transition_pa"]
P_PS, P_PT = _P["supply_pressure_pa"], _P["tank_pressure_pa"]
P_W, P_STROKE = _P["servo_area_gradient_m2"], _P["servo_rated_stroke"]
P_WV, P_DV, P_KI_SPOOL, P_NULL = _P["valve_natural_frequency_hz"], _P["valve_damping"], \
    _P["spool_loop_integral_gain"], _P["spool_null_bias"]
P_QP, P_VPUMP, P_RELIEF = _P["pump_flow_m3_s"], _P["pump_volume_m3"], _P["relief_pressure_pa"]
P_OCA0, P_OCAMIN, P_OCAMAX, P_OCW, P_OCS = _P["oc_area_centre_m2"], _P["oc_area_min_m2"], \
    _P["oc_area_max_m2"], _P["oc_closing_torque_nm"], _P["oc_area_softness_m2"]
P_AL, P_VL, P_ALV, P_ALEAK = _P["load_piston_area_m2"], _P["load_chamber_volume_m3"], \
    _P["load_valve_area_m2"], _P["load_valve_leak_area_m2"]
P_OCMODE = _P["open_centre_mode"]
P_DKP, P_DKI, P_DKD = _P["driver_kp_nm_per_rad"], _P["driver_ki_nm_per_rad_s"], \
    _P["driver_kd_nms_per_rad"]
P_DT = _P["substep_s"]
# derived: exact ZOH transition of the spool's second-order stage, appended to the array
P_PHI11, P_PHI12, P_PHI21, P_PHI22, P_GAM1, P_GAM2 = range(len(_P), len(_P) + 6)


@compiled
def _valve_step(x, p, base, cmd, dt):
    """Advance one servo valve's spool (position, velocity, integral) by dt.

    The second-order stage of eq 12 is linear: it is advanced by its exact zero-order-hold
    transition (Phi, Gamma precomputed from the matrix exponential, P_PHI*), the input
    u = reference + integral trim + null bias held over the substep.
    """
    pos = x[base]
    vel = x[base + 1]
    integ = x[base + 2] + p[P_KI_SPOOL] * (cmd - pos) * dt
    u = cmd + integ + p[P_NULL]
    x[base] = p[P_PHI11] * pos + p[P_PHI12] * vel + p[P_GAM1] * u
    x[base + 1] = p[P_PHI21] * pos + p[P_PHI22] * vel + p[P_GAM2] * u
    x[base + 2] = integ


@compiled("void(f8[:], f8[:], f8[:], f8, f8, i8, f8[:])")
def rig_advance(x, p, valve_cmd, theta_ref, omega_ref, n_sub, y):
    """Advance the rig state x by n_sub substeps holding valve_cmd and the driver reference.

    valve_cmd: spool position references, fractions of rated stroke: right meter-in,
    right meter-out, left meter-in, left meter-out in [0, 1]; load valve in [-1, 1].
    Writes the sensor and truth outputs at the end of the interval into y.
    """
    dt = p[P_DT]
    kt = p[P_KT]
    rt = p[P_RT]
    ap = p[P_AP]
    beta = p[P_BETA]
    rho = p[P_RHO]
    cq = p[P_CQ]
    ptr = p[P_PTR]
    ps = p[P_PS]
    pt = p[P_PT]
    w_full = p[P_W] * p[P_STROKE]
    oc_mode = p[P_OCMODE] > 0.5
    friction = 0.0
    driver_torque = 0.0
    for _ in range(n_sub):
        theta = x[S_THETA_SW]
        omega = x[S_OMEGA_SW]
        xr = x[S_X_RW]
        vr = x[S_V_RW]
        pr = x[S_P_RIGHT]
        pl = x[S_P_LEFT]
        # driver: PID on steering-wheel angle
        err = theta_ref - theta
        x[S_DRIVER_INTEGRAL] += err * dt
        driver_torque = (p[P_DKP] * err + p[P_DKI] * x[S_DRIVER_INTEGRAL]
                         + p[P_DKD] * (omega_ref - omega))
        twist_torque = kt * (theta - rt * xr)
        # eq 1: column with static (smoothed Coulomb) friction
        col_fric = p[P_FF] * math.tanh(omega / p[P_FFV])
        acc_sw = (driver_torque - twist_torque - p[P_BSW] * omega - col_fric) / p[P_J]
        # rack friction: spring/hysteresis element, break-out force rising with pressure
        f_break = p[P_FR0] + p[P_FRP] * 0.5 * (pr + pl)
        z = x[S_Z_FRICTION] + vr * dt
        zmax = f_break / p[P_FRK]
        if z > zmax:
            z = zmax
        elif z < -zmax:
            z = -zmax
        x[S_Z_FRICTION] = z
        friction = p[P_FRK] * z
        load_force = p[P_AL] * (x[S_P_LOAD_A] - x[S_P_LOAD_B])
        # eq 2 with the spring C_rw*x_rw supplied by the load cylinder
        acc_rw = ((pr - pl) * ap + twist_torque * rt - p[P_BRW] * vr + load_force
                  - friction) / p[P_M]
        omega += acc_sw * dt
        vr += acc_rw * dt
        x[S_OMEGA_SW] = omega
        x[S_V_RW] = vr
        x[S_THETA_SW] = theta + omega * dt
        x[S_X_RW] = xr + vr * dt
        xr_new = x[S_X_RW]
        # servo valve spools
        for k in range(N_VALVES):
            _valve_step(x, p, S_VALVE0 + 3 * k, valve_cmd[k], dt)
        # assistance chambers (right chamber grows with +x_rw)
        v_right = p[P_VP] + ap * xr_new
        v_left = p[P_VP] - ap * xr_new
        q_r = -ap * vr
        q_l = ap * vr
        g_r = 0.0
        g_l = 0.0
        if oc_mode:
            # eq 3-4 bridge: supply->right and left->tank open with A[-T]; supply->left and
            # right->tank close with A[T]; pump volume V_s fed by the constant-flow pump (eq 6)
            a_close = open_centre_area(twist_torque, p[P_OCA0], p[P_OCAMIN], p[P_OCAMAX],
                                       p[P_OCW], p[P_OCS])
            a_open = open_centre_area(-twist_torque, p[P_OCA0], p[P_OCAMIN], p[P_OCAMAX],
                                      p[P_OCW], p[P_OCS])
            pp = x[S_P_PUMP]
            q1, g1 = orifice_flow(a_open, pp - pr, cq, rho, ptr)    # pump -> right
            q2, g2 = orifice_flow(a_close, pr - pt, cq, rho, ptr)   # right -> tank
            q3, g3 = orifice_flow(a_close, pp - pl, cq, rho, ptr)   # pump -> left
            q4, g4 = orifice_flow(a_open, pl - pt, cq, rho, ptr)    # left -> tank
            q_r += q1 - q2
            g_r += g1 + g2
            q_l += q3 - q4
            g_l += g3 + g4
            q_pump = p[P_QP] - q1 - q3
            g_pump = g1 + g3
            if pp > p[P_RELIEF]:
                # relief valve: stiff laminar characteristic above its cracking pressure
                g_rel = p[P_QP] / 1.0e5
                q_pump -= g_rel * (pp - p[P_RELIEF])
                g_pump += g_rel
            x[S_P_PUMP] = _volume_step(pp, q_pump, g_pump, dt * beta / p[P_VPUMP])
        else:
            # eq 9-10: meter-in from supply, meter-out to tank, per chamber
            a_ri = w_full * max(x[S_VALVE0 + 3 * VALVE_RIGHT_IN], 0.0)
            a_ro = w_full * max(x[S_VALVE0 + 3 * VALVE_RIGHT_OUT], 0.0)
            a_li = w_full * max(x[S_VALVE0 + 3 * VALVE_LEFT_IN], 0.0)
            a_lo = w_full * max(x[S_VALVE0 + 3 * VALVE_LEFT_OUT], 0.0)
            q1, g1 = orifice_flow(a_ri, ps - pr, cq, rho, ptr)
            q2, g2 = orifice_flow(a_ro, pr - pt, cq, rho, ptr)
            q3, g3 = orifice_flow(a_li, ps - pl, cq, rho, ptr)
            q4, g4 = orifice_flow(a_lo, pl - pt, cq, rho, ptr)
            q_r += q1 - q2
            g_r += g1 + g2
            q_l += q3 - q4
            g_l += g3 + g4
            x[S_P_PUMP] = ps
        # eq 11 / eq 7 per chamber
        x[S_P_RIGHT] = _volume_step(pr, q_r, g_r, dt * beta / v_right)
        x[S_P_LEFT] = _volume_step(pl, q_l, g_l, dt * beta / v_left)
        # load cylinder: chamber A grows with +x_rw; four-way valve with leakage at null
        pa = x[S_P_LOAD_A]
        pb = x[S_P_LOAD_B]
        u = x[S_VALVE0 + 3 * VALVE_LOAD]
        a_pos = p[P_ALEAK] + p[P_ALV] * max(u, 0.0)
        a_neg = p[P_ALEAK] + p[P_ALV] * max(-u, 0.0)
        qa1, ga1 = orifice_flow(a_pos, ps - pa, cq, rho, ptr)   # supply -> A
        qa2, ga2 = orifice_flow(a_neg, pa - pt, cq, rho, ptr)   # A -> tank
        qb1, gb1 = orifice_flow(a_neg, ps - pb, cq, rho, ptr)   # supply -> B
        qb2, gb2 = orifice_flow(a_pos, pb - pt, cq, rho, ptr)   # B -> tank
        al = p[P_AL]
        x[S_P_LOAD_A] = _volume_step(pa, qa1 - qa2 - al * vr, ga1 + ga2,
                                     dt * beta / (p[P_VL] + al * xr_new))
        x[S_P_LOAD_B] = _volume_step(pb, qb1 - qb2 + al * vr, gb1 + gb2,
                                     dt * beta / (p[P_VL] - al * xr_new))
    y[Y_TORSION_BAR_TORQUE] = kt * (x[S_THETA_SW] - rt * x[S_X_RW])
    y[Y_STEERING_WHEEL_ANGLE] = x[S_THETA_SW]
    y[Y_RACK_POSITION] = x[S_X_RW]
    y[Y_SUPPLY_PRESSURE] = x[S_P_PUMP]
    y[Y_RIGHT_PRESSURE] = x[S_P_RIGHT]
    y[Y_LEFT_PRESSURE] = x[S_P_LEFT]
    y[Y_LOAD_FORCE] = p[P_AL] * (x[S_P_LOAD_A] - x[S_P_LOAD_B])
    y[Y_DRIVER_TORQUE] = driver_torque
    y[Y_RACK_VELOCITY] = x[S_V_RW]
    y[Y_RACK_FRICTION] = friction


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
        self.reset()
        load_kernel(rig_advance, self.state, self._p, self._cmd, 0.0, 0.0, 1, self._y)

    def reset(self):
        """Rig at rest, centred, chambers and load cylinder at half supply / tank."""
        p = self.params
        self.state[:] = 0.0
        self.state[S_P_PUMP] = p.supply_pressure_pa if not p.open_centre_mode else 0.0
        self.state[S_P_LOAD_A] = 0.5 * p.supply_pressure_pa
        self.state[S_P_LOAD_B] = 0.5 * p.supply_pressure_pa
        self._y[:] = 0.0
        self._y[Y_SUPPLY_PRESSURE] = self.state[S_P_PUMP]
        self._y[Y_LOAD_FORCE] = 0.0

    def step(self, valve_cmd, theta_ref_rad: float, omega_ref_rad_s: float,
             n_substeps=None) -> np.ndarray:
        """Hold valve_cmd (5 spool references) over one period (or n_substeps of it); return
        the outputs at its end (indices Y_*; names TRUTH_NAMES). The returned array is
        reused: copy to keep it."""
        self._cmd[:] = valve_cmd
        rig_advance(self.state, self._p, self._cmd, theta_ref_rad, omega_ref_rad_s,
                    self.n_substeps if n_substeps is None else n_substeps, self._y)
        return self._y

    def outputs(self) -> np.ndarray:
        return self._y
