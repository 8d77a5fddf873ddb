"""An asymmetric, underlapped hydrostatic steering unit held against its cylinder's end
stop (paper: asymmetric-steering-unit-end-stop, eq 1-14).

Circuit (the control volumes of the paper's Fig. 4, as this model reads them):

    supply Q_in --> P1 --A2R(a)--> P2R ==gear set== PR --(cylinder, right port)
                    P1 --A2L(a)--> PL --(cylinder, left port)
                    P2R --A3R(a)--> P2 --A10--> T          (return through the gear set)
                    PL --A4L(a)--> T                        (return of a right turn)
                    P1 --A1314(a)--> P2                     (the end-stop bleed row, |a| >= 13 deg)
                    P1 --relief (eq 5)--> T;  T --check FR--> PR;  T --check FL--> PL

a = theta_SP - theta_SL is the spool-sleeve angle; positive a steers right. Right turn: oil
through the spool and sleeve, metered by the gear set into the right port; the left port
returns to tank through the spool and sleeve. Left turn: oil straight to the left port;
the return from the right port is metered by the gear set and goes to tank through A3R,
P2 and the bleed A10, which holds a back pressure on the gear set. Every edge is open at
a = 0 (underlapped: a small flow at all times, the ports pressure-balanced).

The gear set: Q_GS = D*dtheta_SL/dt + C_le*(P2R - PR) (eq 2) from P2R to PR, and the torque
D*(P2R - PR) on the sleeve (eq 9). Spool (with the steering wheel) and sleeve: eq 8-9, with
the centring spring, the cross pin's hard stop at +-15 deg (a stiff, damped contact), the
viscous spool/sleeve film (eq 10) and Stribeck friction with stiction on the sleeve and
gear set (eq 11-14). One term is added to eq 8: viscous damping of the spool body (steering
wheel, column, robot drive) to the housing, b_column; without it the steering wheel rings
on the centring spring for seconds whenever the sleeve is held, which the paper's model
does not show either (plant.toml gives the value and its reason). The pressure-dependent
effective bulk modulus of eq 7 (dissolved air)
acts in every volume. The cylinder is blocked: its ports are fixed volumes (the full
chamber on the side it stopped against, the emptied one and the hoses on the other).

Pressures are absolute inside (eq 7 needs them). Integration: fixed substep; mechanics by
semi-implicit Euler, each volume by the linearly implicit step of
rig_plant_models.hydraulics.volume_step; the stick of eq 13 by Karnopp's rule (a sleeve slower
than `stick_velocity` with the sum of torques below the break-away torque is held).
"""
import math
from enum import auto

import numpy as np

from rig.kernels import (
    Layout,
    compiled,
    ledger_values,
    load_kernel,
    parameter_array,
    substeps_per_period,
)
from rig_plant_models.hydraulics import (
    effective_bulk_modulus,
    kept_volume_step,
    orifice_flow,
    ramp_area,
)


class Param(Layout):
    """The parameter array (SI values by name: PARAMETERS)."""
    # mechanics (eq 8-14)
    J_SPOOL = auto()
    J_SLEEVE = auto()
    SPRING_STIFFNESS = auto()
    STOP_ANGLE = auto()
    STOP_STIFFNESS = auto()
    STOP_DAMPING = auto()
    B_SPOOL = auto()
    B_COLUMN = auto()
    B_SLEEVE = auto()
    TAU_COULOMB = auto()
    TAU_STICTION = auto()
    STRIBECK_VELOCITY = auto()
    STICK_VELOCITY = auto()
    # gear set (eq 2)
    DISPLACEMENT = auto()
    LEAKAGE = auto()
    # orifices: A(a) = piecewise linear in a (rad), breakpoints below; A10 constant
    A_UNDER = auto()
    A_FULL = auto()
    UNDER_ANGLE = auto()
    FULL_ANGLE = auto()
    A10 = auto()
    A1314 = auto()
    A1314_OPEN = auto()
    A1314_FULL_ANGLE = auto()
    # supply, relief (eq 5), check valves (eq 3-4)
    SUPPLY_FLOW = auto()
    RELIEF_PRESSURE = auto()
    RELIEF_GAIN = auto()
    CHECK_A1 = auto()
    CHECK_A2 = auto()
    # volumes and fluid (eq 6-7)
    V1 = auto()
    V2 = auto()
    V2R = auto()
    VR = auto()
    VL = auto()
    BETA0 = auto()
    AIR_FRACTION = auto()
    AIR_EXPONENT = auto()
    P_ATM = auto()
    RHO = auto()
    CD = auto()
    P_TRANSITION = auto()
    TANK_PRESSURE = auto()
    DT = auto()


PARAMETERS = Param.names()


class State(Layout):
    """The state array: spool and sleeve angles and speeds, the five pressures."""
    THETA_SP = auto()
    OMEGA_SP = auto()
    THETA_SL = auto()
    OMEGA_SL = auto()
    P1 = auto()
    P2 = auto()
    P2R = auto()
    PR = auto()
    PL = auto()


class Ledger(Layout):
    """The oil ledger, after the state: the oil (m^3) through each port since the reset, in
    the direction its name gives (its flow at each substep's start, times the substep), and
    per volume the oil its pressure stored, sum V/beta_eff dp, the inflow the step did not
    store and the oil cavitation created (rig_plant_models.hydraulics.kept_volume_step). For
    every volume its ports' oil is the stored and the unstored oil less the cavitated: the
    balance tests/test_oil_ledger.py checks on replays."""
    OIL_SUPPLY_TO_P1 = State.end()
    OIL_P1_TO_P2R = auto()            # A2R
    OIL_P1_TO_PL = auto()             # A2L
    OIL_P2R_TO_P2 = auto()            # A3R
    OIL_PL_TO_TANK = auto()           # A4L
    OIL_P1_TO_P2 = auto()             # A13-14, the end-stop bleed row
    OIL_P2_TO_TANK = auto()           # A10
    OIL_RELIEF = auto()               # P1 to tank
    OIL_TANK_TO_PR = auto()           # check valve FR
    OIL_TANK_TO_PL = auto()           # check valve FL
    OIL_GEAR_SET = auto()             # P2R to PR: displacement and leakage (eq 2)
    STORED_P1 = auto()                # per volume: rig_plant_models.hydraulics.kept_volume_step
    UNSTORED_P1 = auto()
    CAVITATED_P1 = auto()
    STORED_P2 = auto()
    UNSTORED_P2 = auto()
    CAVITATED_P2 = auto()
    STORED_P2R = auto()
    UNSTORED_P2R = auto()
    CAVITATED_P2R = auto()
    STORED_PR = auto()
    UNSTORED_PR = auto()
    CAVITATED_PR = auto()
    STORED_PL = auto()
    UNSTORED_PL = auto()
    CAVITATED_PL = auto()


STATE = State.names() + Ledger.names()

SENSORS = ("steering_wheel_torque_nm", "steering_wheel_angle_rad", "steering_wheel_speed_rad_s",
           "inlet_pressure_pa", "p2_pressure_pa", "p2r_pressure_pa", "right_port_pressure_pa",
           "left_port_pressure_pa")
TRUTH = ("spool_angle_rad", "spool_speed_rad_s", "sleeve_angle_rad", "sleeve_speed_rad_s",
         "relative_angle_rad", "p1_pa", "p2_pa", "p2r_pa", "pr_pa", "pl_pa",
         "a1314_area_m2", "gear_set_torque_nm", "spring_torque_nm", "stop_torque_nm",
         "sleeve_friction_nm", "q_a1314_m3_s", "q_a10_m3_s", "q_gear_set_m3_s",
         "q_relief_m3_s", "q_check_r_m3_s", "sleeve_stuck")
N_OUT = len(TRUTH)


@compiled


def edge_area(a, sign, a_under, a_full, under_angle, full_angle):
    """An underlapped metering edge: open by a_under at a = 0, closed at a = -sign*under_angle,
    a_full at a = sign*full_angle (linear between, constant beyond)."""
    x = sign * a
    if x <= -under_angle:
        return 0.0
    if x <= 0.0:
        return a_under * (x + under_angle) / under_angle
    if x >= full_angle:
        return a_full
    return a_under + (a_full - a_under) * x / full_angle


@compiled


def check_flow(p_tank, p_port, a1, a2):
    """Eq 3-4: flow from tank into a port below tank pressure; (q, dq/dp_port)."""
    d = p_tank - p_port
    if d <= 0.0:
        return 0.0, 0.0
    return a1 * d * d + a2 * d, 2.0 * a1 * d + a2


@compiled("void(f8[:], f8[:], f8, i8, f8[:])")


def end_stop_advance(x, p, tau_ext, n_sub, y):
    """n_sub substeps with the external (robot) torque tau_ext held; outputs into y."""
    h = p[Param.DT]
    cd, rho, pt = p[Param.CD], p[Param.RHO], p[Param.TANK_PRESSURE]
    ptr = p[Param.P_TRANSITION]
    for _ in range(n_sub):
        th_sp, w_sp, th_sl, w_sl = x[State.THETA_SP], x[State.OMEGA_SP], x[State.THETA_SL], x[State.OMEGA_SL]
        p1, p2, p2r, pr, pl = x[State.P1], x[State.P2], x[State.P2R], x[State.PR], x[State.PL]
        a = th_sp - th_sl
        # orifices (eq 1)
        au, af, ua, fa = p[Param.A_UNDER], p[Param.A_FULL], p[Param.UNDER_ANGLE], p[Param.FULL_ANGLE]
        a2r = edge_area(a, 1.0, au, af, ua, fa)
        a4l = edge_area(a, 1.0, au, af, ua, fa)
        a2l = edge_area(a, -1.0, au, af, ua, fa)
        a3r = edge_area(a, -1.0, au, af, ua, fa)
        a1314 = ramp_area(a, p[Param.A1314_OPEN], p[Param.A1314_FULL_ANGLE], p[Param.A1314])
        q2r, g2r = orifice_flow(a2r, p1 - p2r, cd, rho, ptr)
        q2l, g2l = orifice_flow(a2l, p1 - pl, cd, rho, ptr)
        q3r, g3r = orifice_flow(a3r, p2r - p2, cd, rho, ptr)
        q4l, g4l = orifice_flow(a4l, pl - pt, cd, rho, ptr)
        q13, g13 = orifice_flow(a1314, p1 - p2, cd, rho, ptr)
        q10, g10 = orifice_flow(p[Param.A10], p2 - pt, cd, rho, ptr)
        # relief (eq 5) and check valves (eq 3-4)
        qrf, grf = 0.0, 0.0
        if p1 - pt >= p[Param.RELIEF_PRESSURE]:
            qrf = p[Param.RELIEF_GAIN] * (p1 - pt - p[Param.RELIEF_PRESSURE])
            grf = p[Param.RELIEF_GAIN]
        qfr, gfr = check_flow(pt, pr, p[Param.CHECK_A1], p[Param.CHECK_A2])
        qfl, gfl = check_flow(pt, pl, p[Param.CHECK_A1], p[Param.CHECK_A2])
        # gear set (eq 2): P2R -> PR
        qgs = p[Param.DISPLACEMENT] * w_sl + p[Param.LEAKAGE] * (p2r - pr)
        tau_gs = p[Param.DISPLACEMENT] * (p2r - pr)
        # continuity (eq 6) with eq 7 in each volume
        b0, air, nx, p0 = p[Param.BETA0], p[Param.AIR_FRACTION], p[Param.AIR_EXPONENT], p[Param.P_ATM]
        gl = p[Param.LEAKAGE]
        q_1 = p[Param.SUPPLY_FLOW] - q2r - q2l - q13 - qrf
        q_2 = q3r + q13 - q10
        q_2r = q2r - q3r - qgs
        q_r = qgs + qfr
        q_l = q2l - q4l + qfl
        h1 = h * effective_bulk_modulus(p1, b0, air, nx, p0) / p[Param.V1]
        h2 = h * effective_bulk_modulus(p2, b0, air, nx, p0) / p[Param.V2]
        h2r = h * effective_bulk_modulus(p2r, b0, air, nx, p0) / p[Param.V2R]
        hr = h * effective_bulk_modulus(pr, b0, air, nx, p0) / p[Param.VR]
        hl = h * effective_bulk_modulus(pl, b0, air, nx, p0) / p[Param.VL]
        kept_volume_step(x, State.P1, Ledger.STORED_P1, q_1, g2r + g2l + g13 + grf, h, h1)
        kept_volume_step(x, State.P2, Ledger.STORED_P2, q_2, g3r + g13 + g10, h, h2)
        kept_volume_step(x, State.P2R, Ledger.STORED_P2R, q_2r, g2r + g3r + gl, h, h2r)
        kept_volume_step(x, State.PR, Ledger.STORED_PR, q_r, gl + gfr, h, hr)
        kept_volume_step(x, State.PL, Ledger.STORED_PL, q_l, g2l + g4l + gfl, h, hl)
        # the oil ledger
        x[Ledger.OIL_SUPPLY_TO_P1] += h * p[Param.SUPPLY_FLOW]
        x[Ledger.OIL_P1_TO_P2R] += h * q2r
        x[Ledger.OIL_P1_TO_PL] += h * q2l
        x[Ledger.OIL_P2R_TO_P2] += h * q3r
        x[Ledger.OIL_PL_TO_TANK] += h * q4l
        x[Ledger.OIL_P1_TO_P2] += h * q13
        x[Ledger.OIL_P2_TO_TANK] += h * q10
        x[Ledger.OIL_RELIEF] += h * qrf
        x[Ledger.OIL_TANK_TO_PR] += h * qfr
        x[Ledger.OIL_TANK_TO_PL] += h * qfl
        x[Ledger.OIL_GEAR_SET] += h * qgs
        # spring, cross-pin stop, spool/sleeve film (eq 8, 10)
        w_rel = w_sp - w_sl
        tau_spring = p[Param.SPRING_STIFFNESS] * a
        tau_stop = 0.0
        over = abs(a) - p[Param.STOP_ANGLE]
        if over > 0.0:
            s = 1.0 if a > 0.0 else -1.0
            tau_stop = s * p[Param.STOP_STIFFNESS] * over + p[Param.STOP_DAMPING] * w_rel
        tau_film = p[Param.B_SPOOL] * w_rel
        coupling = tau_spring + tau_stop + tau_film       # spool -> sleeve
        # sleeve friction (eq 11-14), stick by Karnopp's rule
        tau_sum = coupling + tau_gs
        brk = p[Param.TAU_COULOMB] + p[Param.TAU_STICTION]
        stuck = 0.0
        if abs(w_sl) < p[Param.STICK_VELOCITY] and abs(tau_sum) < brk:
            tau_f = tau_sum                               # eq 13, |tau_sum| < tau_c + tau_s
            stuck = 1.0
        else:
            ts = p[Param.TAU_STICTION] * math.exp(-abs(w_sl) / p[Param.STRIBECK_VELOCITY])   # eq 12
            sgn = 1.0 if w_sl > 0.0 else (-1.0 if w_sl < 0.0 else (1.0 if tau_sum > 0 else -1.0))
            mag = math.tanh(abs(w_sl) * 10.0) if w_sl != 0.0 else 1.0
            tau_f = p[Param.B_SLEEVE] * w_sl + mag * sgn * (p[Param.TAU_COULOMB] + ts)     # eq 11
        # eq 8-9, semi-implicit Euler
        w_sp = w_sp + h * (tau_ext - coupling - p[Param.B_COLUMN] * w_sp) / p[Param.J_SPOOL]
        if stuck > 0.0:
            w_sl = 0.0
        else:
            w_sl_new = w_sl + h * (tau_sum - tau_f) / p[Param.J_SLEEVE]
            # friction never reverses the sleeve within a step (it stops it, eq 13 holds it)
            if w_sl != 0.0 and w_sl_new * w_sl < 0.0 and abs(tau_sum) < brk:
                w_sl_new = 0.0
            w_sl = w_sl_new
        x[State.OMEGA_SP] = w_sp
        x[State.OMEGA_SL] = w_sl
        x[State.THETA_SP] = th_sp + h * w_sp
        x[State.THETA_SL] = th_sl + h * w_sl
    y[0], y[1], y[2], y[3] = x[State.THETA_SP], x[State.OMEGA_SP], x[State.THETA_SL], x[State.OMEGA_SL]
    y[4] = x[State.THETA_SP] - x[State.THETA_SL]
    y[5], y[6], y[7], y[8], y[9] = x[State.P1], x[State.P2], x[State.P2R], x[State.PR], x[State.PL]
    y[10] = a1314
    y[11], y[12], y[13], y[14] = tau_gs, tau_spring, tau_stop, tau_f
    y[15], y[16], y[17], y[18], y[19] = q13, q10, qgs, qrf, qfr
    y[20] = stuck


class EndStopPlant:
    """The unit at its end stop as a pure discrete-time object: `step(tau_ext)`."""

    def __init__(self, values, period_s, substep_s):
        self.n_substeps = substeps_per_period(period_s, substep_s)
        self._p = parameter_array(PARAMETERS, dict(values, dt=substep_s), "end-stop unit")
        self.state = np.zeros(len(STATE))
        self._y = np.zeros(N_OUT)
        self.reset()
        load_kernel(end_stop_advance, self.state, self._p, 0.0, 1, self._y)

    def reset(self):
        """At rest in neutral, every volume at tank pressure; the supply fills P1 from t = 0."""
        p = self._p
        self.state[:] = 0.0
        for i in (State.P1, State.P2, State.P2R, State.PR, State.PL):
            self.state[i] = p[Param.TANK_PRESSURE]
        self._y[:] = 0.0
        for i in range(5, 10):
            self._y[i] = p[Param.TANK_PRESSURE]

    def step(self, tau_ext_nm, n_substeps=None):
        end_stop_advance(self.state, self._p, float(tau_ext_nm),
                         self.n_substeps if n_substeps is None else n_substeps, self._y)
        return self._y

    def outputs(self):
        return self._y

    def oil_ledger(self):
        """The oil ledger since the reset (L's slots by name, m^3)."""
        return ledger_values(self.state, Ledger)
