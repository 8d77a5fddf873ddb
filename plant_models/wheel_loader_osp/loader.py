"""An articulated wheel loader steered through an orbital steering unit (OSP), with an
electrohydraulic (EHi) 4/3 valve beside it (paper: osp-active-damping-wheel-loader).

Circuit (Fig. 5 of the paper): a load-sensing pump feeds a static priority valve; its CF
port supplies the OSP, its EF port the working hydraulics. In the OSP the spool turns with
the steering wheel (eq 6), the sleeve with the gerotor (eq 7); their relative angle
phi = theta - theta_1, held by the spring package, opens the metering orifices:
P -> gerotor inlet, gerotor outlet -> cylinder port, other cylinder port -> tank, and the
LS signal. The gerotor meters the flow (q = D * dtheta_1/dt) and feels the pressure drop
across it as torque on the sleeve (tau_M = D * (p_G1 - p_G2)). The two steering cylinders
are lumped into one symmetric cylinder (as the paper does) acting on the articulation
angle alpha through the frames' kinematics (eq 8, one generalised coordinate); the tyres
resist with a hysteresis torque (elastic, then sliding: Fig. 11). The EHi valve, driven by
the rig computer, trims the flow between the steering supply, the cylinder ports and tank.

Integration: fixed substep; mechanics by semi-implicit Euler, every volume by the linearly
implicit step of rig_plant_models.hydraulics.volume_step, the EHi spool by its exact ZOH
transition. Numba-compiled: parameters and state are float arrays indexed by the layouts Param
and State below (rig.kernels.Layout).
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
    check_valve_flow,
    elastic_then_sliding,
    kept_volume_step,
    oil_volume_gain,
    orifice_flow,
    ramp_area,
    smooth_coulomb,
    spool_transition,
    with_suction_valve,
)

# --- parameters ------------------------------------------------------------------------------


class Param(Layout):
    """The parameter array (SI values by name: PARAMETERS)."""
    # driver: the steering robot (position servo with a torque limit)
    ROBOT_KP = auto()
    ROBOT_KD = auto()
    ROBOT_TORQUE_LIMIT = auto()
    # OSP mechanics (eq 6-7)
    J_SPOOL = auto()
    J_SLEEVE = auto()
    SPRING_STIFFNESS = auto()
    SPRING_PRELOAD = auto()
    STOP_ANGLE = auto()
    STOP_STIFFNESS = auto()
    STOP_DAMPING = auto()
    SPOOL_DAMPING = auto()
    SLEEVE_DAMPING = auto()
    SLEEVE_COULOMB = auto()
    COULOMB_VELOCITY = auto()
    # OSP orifices against phi (rad): opening angle, full-open angle, full area
    IN_OPEN = auto()
    IN_FULL = auto()
    IN_AREA = auto()
    OUT_OPEN = auto()
    OUT_FULL = auto()
    OUT_AREA = auto()
    RET_OPEN = auto()
    RET_FULL = auto()
    RET_AREA = auto()
    LS_AREA = auto()
    LS_DRAIN_AREA = auto()
    # gerotor
    DISPLACEMENT = auto()
    GEROTOR_LEAK = auto()
    # pump and priority valve
    PUMP_FLOW_MAX = auto()
    PUMP_MARGIN = auto()
    PUMP_BAND = auto()
    PUMP_MAX_PRESSURE = auto()
    STANDBY_FLOW = auto()
    PV_MASS = auto()
    PV_AREA = auto()
    PV_STIFFNESS = auto()
    PV_PRELOAD = auto()
    PV_DAMPING = auto()
    PV_STROKE = auto()
    PV_CF_AREA = auto()
    PV_EF_AREA = auto()
    EF_PRESSURE = auto()
    # volumes
    V_PUMP = auto()
    V_CF = auto()
    V_LS = auto()
    V_GEROTOR = auto()
    V_CYLINDER_CENTRE = auto()
    # the oil (absolute pressures): eq 7's air-free modulus, air fraction and exponent, the
    # atmosphere, and the lines' and hoses' wall in series; every pressure level below
    # absolute (plant.toml's gauge ones with the atmosphere added)
    OIL_BULK_MODULUS = auto()
    AIR_FRACTION = auto()
    AIR_EXPONENT = auto()
    P_ATM = auto()
    WALL_BULK_MODULUS = auto()
    RHO = auto()
    CQ = auto()
    P_TRANSITION = auto()
    TANK_PRESSURE = auto()
    # the OSP's anti-cavitation valves, tank to each cylinder port
    SUCTION_AREA = auto()
    SUCTION_CRACKING = auto()
    # cylinder and kinematics
    CYL_AREA = auto()
    CYL_FRICTION = auto()
    CYL_FRICTION_VELOCITY = auto()
    LEVER_FRONT = auto()
    LEVER_REAR = auto()
    CYL_ANGLE0 = auto()
    ALPHA_MAX = auto()
    END_STIFFNESS = auto()
    # vehicle
    J_ARTICULATION = auto()
    ARTICULATION_DAMPING = auto()
    TYRE_STIFFNESS = auto()
    TYRE_SLIDE_TORQUE = auto()
    # seat (lateral acceleration)
    SEAT_X = auto()
    SEAT_Y = auto()
    REAR_SHARE = auto()
    # EHi valve
    EHI_AREA = auto()
    EHI_OVERLAP = auto()
    EHI_LS_AREA = auto()
    # ZOH transition of the EHi spool (filled in from its frequency and damping)
    EHI_PHI11 = auto()
    EHI_PHI12 = auto()
    EHI_PHI21 = auto()
    EHI_PHI22 = auto()
    EHI_GAM1 = auto()
    EHI_GAM2 = auto()
    DT = auto()


PARAMETERS = Param.names()

# --- state -----------------------------------------------------------------------------------


class State(Layout):
    """The state array."""
    THETA = auto()
    OMEGA = auto()
    THETA1 = auto()
    OMEGA1 = auto()
    ALPHA = auto()
    ALPHA_DOT = auto()
    TYRE_Z = auto()
    PV_X = auto()
    PV_V = auto()
    EHI_X = auto()
    EHI_V = auto()
    P_PUMP = auto()
    P_CF = auto()
    P_LS = auto()
    P_G1 = auto()
    P_G2 = auto()
    P_RIGHT = auto()
    P_LEFT = auto()
    ALPHA_DDOT = auto()
    ROBOT_TORQUE = auto()


class Ledger(Layout):
    """The oil ledger, after the state: the oil (m^3) through each port since the reset, in
    the direction its name gives (its flow at each substep's start, times the substep), and
    per volume the oil its pressure stored, sum V/beta dp, the inflow the step did not
    store and the oil cavitation created (rig_plant_models.hydraulics.kept_volume_step). For
    every volume its ports' oil is its growth plus the stored and the unstored oil less the
    cavitated: the balance tests/test_oil_ledger.py checks on replays. The OSP's edges are
    named by the turn that opens them (right: CF to G1, G2 to the right port, the left
    port to tank, G1 to LS; left: mirrored)."""
    OIL_PUMP = State.end()                # the pump into its outlet volume
    OIL_PUMP_TO_CF = auto()           # the priority valve's CF edge
    OIL_PUMP_TO_EF = auto()           # its EF edge
    OIL_CF_TO_G1 = auto()
    OIL_CF_TO_G2 = auto()
    OIL_G2_TO_RIGHT = auto()
    OIL_G1_TO_LEFT = auto()
    OIL_LEFT_TO_TANK = auto()         # through the OSP
    OIL_RIGHT_TO_TANK = auto()
    OIL_G1_TO_LS = auto()
    OIL_G2_TO_LS = auto()
    OIL_GEROTOR = auto()              # G1 to G2: displacement and leakage
    OIL_LS_TO_TANK = auto()           # the LS drain
    OIL_CF_TO_RIGHT_EHI = auto()
    OIL_CF_TO_LEFT_EHI = auto()
    OIL_LEFT_TO_TANK_EHI = auto()
    OIL_RIGHT_TO_TANK_EHI = auto()
    OIL_RIGHT_TO_LS_EHI = auto()
    OIL_LEFT_TO_LS_EHI = auto()
    OIL_TANK_TO_RIGHT = auto()        # the anti-cavitation valves
    OIL_TANK_TO_LEFT = auto()
    STORED_PUMP = auto()             # per volume: rig_plant_models.hydraulics.kept_volume_step
    UNSTORED_PUMP = auto()
    CAVITATED_PUMP = auto()
    STORED_CF = auto()
    UNSTORED_CF = auto()
    CAVITATED_CF = auto()
    STORED_LS = auto()
    UNSTORED_LS = auto()
    CAVITATED_LS = auto()
    STORED_G1 = auto()
    UNSTORED_G1 = auto()
    CAVITATED_G1 = auto()
    STORED_G2 = auto()
    UNSTORED_G2 = auto()
    CAVITATED_G2 = auto()
    STORED_RIGHT = auto()
    UNSTORED_RIGHT = auto()
    CAVITATED_RIGHT = auto()
    STORED_LEFT = auto()
    UNSTORED_LEFT = auto()
    CAVITATED_LEFT = auto()


STATE = State.names() + Ledger.names()

# --- outputs ---------------------------------------------------------------------------------
SENSORS = ("right_cylinder_pressure_pa", "left_cylinder_pressure_pa", "pump_pressure_pa",
           "load_sensing_pressure_pa", "articulation_angle_rad", "steering_wheel_angle_rad",
           "steering_wheel_torque_nm")
TRUTH = SENSORS + ("steering_wheel_speed_rad_s", "osp_deflection_rad", "articulation_rate_rad_s",
                   "articulation_acceleration_rad_s2", "seat_lateral_acceleration_m_s2",
                   "tyre_torque_nm", "ehi_spool_frac", "priority_valve_position_m",
                   "cylinder_position_m")
N_OUT = len(TRUTH)


@compiled


def _osp_edges(a_in, a_out, a_ret, a_ls, p_cf, p_in, p_out, p_feed, p_ret, p_ls, pt, cq, rho,
               ptr):
    """The OSP's open edges for one turning direction: P -> the gerotor's inlet side, its
    outlet side -> the fed cylinder port, the other port -> tank, the LS signal from the
    inlet side (through a check). Returns net inflow and conductance of (P, inlet side,
    outlet side, fed port, return port, LS line), pairwise."""
    q1, g1 = orifice_flow(a_in, p_cf - p_in, cq, rho, ptr)
    q2, g2 = orifice_flow(a_out, p_out - p_feed, cq, rho, ptr)
    q3, g3 = orifice_flow(a_ret, p_ret - pt, cq, rho, ptr)
    q4, g4 = check_valve_flow(a_ls, p_in - p_ls, cq, rho, ptr)
    return -q1, g1, q1 - q4, g1, -q2, g2, q2, g2, -q3, g3, q4, g4


@compiled


def _ehi_edges(a_e, a_ls, p_cf, p_feed, p_drain, p_ls, pt, cq, rho, ptr):
    """The EHi valve's open edges for one direction: P -> the fed port through its load
    check (no flow back into the supply), the other port -> tank, its LS port asking the
    pump for the fed port's pressure (the LS line's oil from the fed port). Returns the
    changes of net inflow and conductance of (P, fed port, drained port, LS line),
    pairwise."""
    q1, g1 = check_valve_flow(a_e, p_cf - p_feed, cq, rho, ptr)
    q2, g2 = orifice_flow(a_e, p_drain - pt, cq, rho, ptr)
    q3, g3 = check_valve_flow(a_ls, p_feed - p_ls, cq, rho, ptr)
    return -q1, g1, q1 - q3, g1 + g3, -q2, g2, q3, g3


@compiled


def cylinder_kinematics(alpha, lever_front, lever_rear, angle0):
    """Lumped cylinder length and its lever dL/dalpha: the cylinder joins a point on the
    front frame (lever_front from the articulation joint) to one on the rear frame
    (lever_rear), the frames' lines at angle0 + alpha (law of cosines)."""
    g = angle0 + alpha
    length = math.sqrt(lever_front ** 2 + lever_rear ** 2
                       - 2.0 * lever_front * lever_rear * math.cos(g))
    return length, lever_front * lever_rear * math.sin(g) / length


@compiled


def tyre_hysteresis(z, dalpha, stiffness, slide_torque):
    """Elastic tyre deflection z (rad of articulation) after a change dalpha: elastic while
    |k z| < slide torque, then sliding (z held at the limit). Returns (z, torque)."""
    z = elastic_then_sliding(z, dalpha, stiffness, slide_torque)
    return z, stiffness * z


@compiled("void(f8[:], f8[:], f8, f8, f8, i8, f8[:])")


def loader_advance(x, p, ehi_cmd, theta_ref, omega_ref, n_sub, y):
    """Advance the loader by n_sub substeps holding the EHi command (spool reference in
    [-1, 1]) and the steering robot's reference (angle, speed). Outputs into y."""
    dt = p[Param.DT]
    b0, air, nx, p0 = p[Param.OIL_BULK_MODULUS], p[Param.AIR_FRACTION], p[Param.AIR_EXPONENT], \
        p[Param.P_ATM]
    wall = p[Param.WALL_BULK_MODULUS]
    rho = p[Param.RHO]
    cq = p[Param.CQ]
    ptr = p[Param.P_TRANSITION]
    pt = p[Param.TANK_PRESSURE]
    disp = p[Param.DISPLACEMENT]
    area = p[Param.CYL_AREA]
    tyre_torque = 0.0
    lf, lr, a0 = p[Param.LEVER_FRONT], p[Param.LEVER_REAR], p[Param.CYL_ANGLE0]
    length0, _ = cylinder_kinematics(0.0, lf, lr, a0)      # straight ahead
    length, lever = cylinder_kinematics(x[State.ALPHA], lf, lr, a0)
    for _ in range(n_sub):
        th, om = x[State.THETA], x[State.OMEGA]
        th1, om1 = x[State.THETA1], x[State.OMEGA1]
        al, ald = x[State.ALPHA], x[State.ALPHA_DOT]
        pp, pcf, pls = x[State.P_PUMP], x[State.P_CF], x[State.P_LS]
        pg1, pg2, pr, pl = x[State.P_G1], x[State.P_G2], x[State.P_RIGHT], x[State.P_LEFT]

        # --- steering robot: position servo on the wheel with a torque limit ---------------
        tau = p[Param.ROBOT_KP] * (theta_ref - th) + p[Param.ROBOT_KD] * (omega_ref - om)
        lim = p[Param.ROBOT_TORQUE_LIMIT]
        tau = lim if tau > lim else (-lim if tau < -lim else tau)

        # --- OSP spring package and its cross-pin stop (eq 6-7) ------------------------------
        phi = th - th1
        spring = p[Param.SPRING_STIFFNESS] * phi
        if phi > 0.0:
            spring += p[Param.SPRING_PRELOAD]
        elif phi < 0.0:
            spring -= p[Param.SPRING_PRELOAD]
        over = abs(phi) - p[Param.STOP_ANGLE]
        if over > 0.0:
            sgn = 1.0 if phi > 0.0 else -1.0
            spring += sgn * p[Param.STOP_STIFFNESS] * over + p[Param.STOP_DAMPING] * (om - om1)
        tau_motor = disp * (pg1 - pg2)
        tau_mu = p[Param.SLEEVE_DAMPING] * om1 + smooth_coulomb(p[Param.SLEEVE_COULOMB], om1,
                                                            p[Param.COULOMB_VELOCITY])
        om = om + dt * (tau - spring - p[Param.SPOOL_DAMPING] * om) / p[Param.J_SPOOL]
        om1 = om1 + dt * (tau_motor - tau_mu + spring) / p[Param.J_SLEEVE]
        th = th + dt * om
        th1 = th1 + dt * om1

        # --- OSP orifices: right turn (phi > 0) P -> G1, G2 -> R, L -> T; left mirrored ------
        a_in = ramp_area(phi, p[Param.IN_OPEN], p[Param.IN_FULL], p[Param.IN_AREA])
        a_out = ramp_area(phi, p[Param.OUT_OPEN], p[Param.OUT_FULL], p[Param.OUT_AREA])
        a_ret = ramp_area(phi, p[Param.RET_OPEN], p[Param.RET_FULL], p[Param.RET_AREA])
        # the LS signal opens over the first degree of the inlet's travel
        a_ls = ramp_area(phi, p[Param.IN_OPEN], p[Param.IN_OPEN] + 0.01745, p[Param.LS_AREA])
        if phi >= 0.0:
            (q_cf, g_cf, q_g1, g_g1, q_g2, g_g2, q_r, g_r, q_l, g_l, q_ls, g_ls) = _osp_edges(
                a_in, a_out, a_ret, a_ls, pcf, pg1, pg2, pr, pl, pls, pt, cq, rho, ptr)
            x[Ledger.OIL_CF_TO_G1] -= dt * q_cf          # each edge's flow, from one of its ends
            x[Ledger.OIL_G2_TO_RIGHT] += dt * q_r
            x[Ledger.OIL_LEFT_TO_TANK] -= dt * q_l
            x[Ledger.OIL_G1_TO_LS] += dt * q_ls
        else:
            (q_cf, g_cf, q_g2, g_g2, q_g1, g_g1, q_l, g_l, q_r, g_r, q_ls, g_ls) = _osp_edges(
                a_in, a_out, a_ret, a_ls, pcf, pg2, pg1, pl, pr, pls, pt, cq, rho, ptr)
            x[Ledger.OIL_CF_TO_G2] -= dt * q_cf
            x[Ledger.OIL_G1_TO_LEFT] += dt * q_l
            x[Ledger.OIL_RIGHT_TO_TANK] -= dt * q_r
            x[Ledger.OIL_G2_TO_LS] += dt * q_ls
        q, g = orifice_flow(p[Param.LS_DRAIN_AREA], pls - pt, cq, rho, ptr)  # LS drain (neutral)
        q_ls -= q
        g_ls += g
        x[Ledger.OIL_LS_TO_TANK] += dt * q
        # gerotor: meters G1 -> G2 at D*omega1, leaks laminar between its sides
        q_gear = disp * om1
        leak = p[Param.GEROTOR_LEAK]
        q_g1 -= q_gear + leak * (pg1 - pg2)
        q_g2 += q_gear + leak * (pg1 - pg2)
        x[Ledger.OIL_GEROTOR] += dt * (q_gear + leak * (pg1 - pg2))
        g_g1 += leak
        g_g2 += leak

        # --- EHi 4/3 valve between the steering supply, the cylinder ports and tank ---------
        xe = x[State.EHI_X]
        ve = x[State.EHI_V]
        u = ehi_cmd
        x[State.EHI_X] = p[Param.EHI_PHI11] * xe + p[Param.EHI_PHI12] * ve + p[Param.EHI_GAM1] * u
        x[State.EHI_V] = p[Param.EHI_PHI21] * xe + p[Param.EHI_PHI22] * ve + p[Param.EHI_GAM2] * u
        xe = x[State.EHI_X]
        open_frac = abs(xe) - p[Param.EHI_OVERLAP]
        if open_frac > 0.0:
            a_e = p[Param.EHI_AREA] * open_frac / (1.0 - p[Param.EHI_OVERLAP])
            a_els = p[Param.EHI_LS_AREA] * (1.0 if open_frac > 0.05 else open_frac / 0.05)
            if xe > 0.0:       # P -> R, L -> T
                dq_cf, dg_cf, dq_r, dg_r, dq_l, dg_l, dq_ls, dg_ls = _ehi_edges(
                    a_e, a_els, pcf, pr, pl, pls, pt, cq, rho, ptr)
                x[Ledger.OIL_CF_TO_RIGHT_EHI] -= dt * dq_cf
                x[Ledger.OIL_LEFT_TO_TANK_EHI] -= dt * dq_l
                x[Ledger.OIL_RIGHT_TO_LS_EHI] += dt * dq_ls
            else:              # P -> L, R -> T
                dq_cf, dg_cf, dq_l, dg_l, dq_r, dg_r, dq_ls, dg_ls = _ehi_edges(
                    a_e, a_els, pcf, pl, pr, pls, pt, cq, rho, ptr)
                x[Ledger.OIL_CF_TO_LEFT_EHI] -= dt * dq_cf
                x[Ledger.OIL_RIGHT_TO_TANK_EHI] -= dt * dq_r
                x[Ledger.OIL_LEFT_TO_LS_EHI] += dt * dq_ls
            q_cf += dq_cf
            g_cf += dg_cf
            q_r += dq_r
            g_r += dg_r
            q_l += dq_l
            g_l += dg_l
            q_ls += dq_ls
            g_ls += dg_ls

        # --- LS pump: a pressure-compensated flow source at LS + margin --------------------
        setpoint = pls + p[Param.PUMP_MARGIN]
        if setpoint > p[Param.PUMP_MAX_PRESSURE]:
            setpoint = p[Param.PUMP_MAX_PRESSURE]
        frac = (setpoint - pp) / p[Param.PUMP_BAND]
        frac = 0.0 if frac < 0.0 else (1.0 if frac > 1.0 else frac)
        q_pump = p[Param.STANDBY_FLOW] + (p[Param.PUMP_FLOW_MAX] - p[Param.STANDBY_FLOW]) * frac
        g_pump = (p[Param.PUMP_FLOW_MAX] - p[Param.STANDBY_FLOW]) / p[Param.PUMP_BAND] \
            if 0.0 < frac < 1.0 else 0.0

        # --- priority valve (eq 5): spool between CF pressure and LS + margin spring --------
        xv, vv = x[State.PV_X], x[State.PV_V]
        force = p[Param.PV_AREA] * (pcf - pls) - p[Param.PV_PRELOAD] - p[Param.PV_STIFFNESS] * xv \
            - p[Param.PV_DAMPING] * vv
        vv = vv + dt * force / p[Param.PV_MASS]
        xv = xv + dt * vv
        stroke = p[Param.PV_STROKE]
        if xv < 0.0:
            xv, vv = 0.0, 0.0
        elif xv > stroke:
            xv, vv = stroke, 0.0
        x[State.PV_X], x[State.PV_V] = xv, vv
        s_frac = xv / stroke
        q, g = orifice_flow(p[Param.PV_CF_AREA] * (1.0 - s_frac), pp - pcf, cq, rho, ptr)  # P -> CF
        q_pp = q_pump - q
        g_pp = g_pump + g
        q_cf += q
        g_cf += g
        x[Ledger.OIL_PUMP] += dt * q_pump
        x[Ledger.OIL_PUMP_TO_CF] += dt * q
        q, g = orifice_flow(p[Param.PV_EF_AREA] * s_frac, pp - p[Param.EF_PRESSURE], cq, rho, ptr)
        q_pp -= q
        g_pp += g
        x[Ledger.OIL_PUMP_TO_EF] += dt * q

        # --- cylinder, kinematics, vehicle (eq 8) -----------------------------------------
        vc = lever * ald                              # extension rate: steers right
        force = area * (pr - pl) - smooth_coulomb(p[Param.CYL_FRICTION], vc,
                                                  p[Param.CYL_FRICTION_VELOCITY])
        x[State.TYRE_Z], tyre_torque = tyre_hysteresis(x[State.TYRE_Z], ald * dt, p[Param.TYRE_STIFFNESS],
                                                   p[Param.TYRE_SLIDE_TORQUE])
        end = 0.0
        if abs(al) > p[Param.ALPHA_MAX]:      # the frames' end stops: stiff, critically damped
            end = -p[Param.END_STIFFNESS] * (al - math.copysign(p[Param.ALPHA_MAX], al)) \
                - 2.0 * math.sqrt(p[Param.END_STIFFNESS] * p[Param.J_ARTICULATION]) * ald
        acc = (force * lever - tyre_torque - p[Param.ARTICULATION_DAMPING] * ald + end) \
            / p[Param.J_ARTICULATION]
        ald = ald + dt * acc
        al = al + dt * ald
        # the right chamber grows as the cylinder extends: its displacement over the
        # substep is the geometry's (so that the chambers' oil follows their volumes
        # exactly), the volumes those at the substep's end (and its length and lever the
        # next substep's)
        length_new, lever = cylinder_kinematics(al, lf, lr, a0)
        q_r -= area * (length_new - length) / dt
        q_l += area * (length_new - length) / dt
        v_r = p[Param.V_CYLINDER_CENTRE] + area * (length_new - length0)
        v_l = p[Param.V_CYLINDER_CENTRE] - area * (length_new - length0)
        length = length_new

        # --- the OSP's anti-cavitation valves: tank into a cylinder port drawn below it ----
        sa, sc = p[Param.SUCTION_AREA], p[Param.SUCTION_CRACKING]
        q_r, g_r = with_suction_valve(x, Ledger.OIL_TANK_TO_RIGHT, q_r, g_r, sa, pt, pr, sc, cq,
                                      rho, ptr, dt)
        q_l, g_l = with_suction_valve(x, Ledger.OIL_TANK_TO_LEFT, q_l, g_l, sa, pt, pl, sc, cq,
                                      rho, ptr, dt)

        # --- volumes: each at its own pressure's bulk modulus (eq 7 with the wall) ----------
        kept_volume_step(x, State.P_PUMP, Ledger.STORED_PUMP, q_pp, g_pp, dt,
                         oil_volume_gain(pp, p[Param.V_PUMP], dt, b0, air, nx, p0, wall))
        kept_volume_step(x, State.P_CF, Ledger.STORED_CF, q_cf, g_cf, dt,
                         oil_volume_gain(pcf, p[Param.V_CF], dt, b0, air, nx, p0, wall))
        kept_volume_step(x, State.P_LS, Ledger.STORED_LS, q_ls, g_ls, dt,
                         oil_volume_gain(pls, p[Param.V_LS], dt, b0, air, nx, p0, wall))
        kept_volume_step(x, State.P_G1, Ledger.STORED_G1, q_g1, g_g1, dt,
                         oil_volume_gain(pg1, p[Param.V_GEROTOR], dt, b0, air, nx, p0, wall))
        kept_volume_step(x, State.P_G2, Ledger.STORED_G2, q_g2, g_g2, dt,
                         oil_volume_gain(pg2, p[Param.V_GEROTOR], dt, b0, air, nx, p0, wall))
        kept_volume_step(x, State.P_RIGHT, Ledger.STORED_RIGHT, q_r, g_r, dt,
                         oil_volume_gain(pr, v_r, dt, b0, air, nx, p0, wall))
        kept_volume_step(x, State.P_LEFT, Ledger.STORED_LEFT, q_l, g_l, dt,
                         oil_volume_gain(pl, v_l, dt, b0, air, nx, p0, wall))
        x[State.THETA], x[State.OMEGA], x[State.THETA1], x[State.OMEGA1] = th, om, th1, om1
        x[State.ALPHA], x[State.ALPHA_DOT], x[State.ALPHA_DDOT] = al, ald, acc
        x[State.ROBOT_TORQUE] = tau

    # --- outputs ---------------------------------------------------------------------------
    al, ald, acc = x[State.ALPHA], x[State.ALPHA_DOT], x[State.ALPHA_DDOT]
    share = p[Param.REAR_SHARE]          # the rear frame's part of the articulation (its yaw)
    # the pressure sensors read gauge
    y[0] = x[State.P_RIGHT] - p[Param.P_ATM]
    y[1] = x[State.P_LEFT] - p[Param.P_ATM]
    y[2] = x[State.P_PUMP] - p[Param.P_ATM]
    y[3] = x[State.P_LS] - p[Param.P_ATM]
    y[4] = al
    y[5] = x[State.THETA]
    y[6] = x[State.ROBOT_TORQUE]
    y[7] = x[State.OMEGA]
    y[8] = x[State.THETA] - x[State.THETA1]
    y[9] = ald
    y[10] = acc
    # seat at (seat_x, seat_y) from the rear frame's centre of rotation: lateral component
    # of psi'' x r - psi'^2 r, psi = share * alpha
    y[11] = share * acc * p[Param.SEAT_X] - (share * ald) ** 2 * p[Param.SEAT_Y]
    y[12] = tyre_torque
    y[13] = x[State.EHI_X]
    y[14] = x[State.PV_X]
    y[15] = length - length0


class LoaderPlant:
    """The loader as a pure discrete-time object: `step(ehi_cmd, theta_ref, omega_ref)`."""

    def __init__(self, values, period_s, substep_s, ehi_natural_hz, ehi_damping):
        """values: {parameter name: SI value} for every PARAMETERS entry but the EHi
        transition and dt, which come from the last three arguments."""
        self.n_substeps = substeps_per_period(period_s, substep_s)
        phi, gam = spool_transition(ehi_natural_hz, ehi_damping, substep_s)
        values = dict(values, ehi_phi11=phi[0, 0], ehi_phi12=phi[0, 1], ehi_phi21=phi[1, 0],
                      ehi_phi22=phi[1, 1], ehi_gam1=gam[0], ehi_gam2=gam[1], dt=substep_s)
        self._p = parameter_array(PARAMETERS, values, "loader")
        self.state = np.zeros(len(STATE))
        self._y = np.zeros(N_OUT)
        self.reset()
        load_kernel(loader_advance, self.state, self._p, 0.0, 0.0, 0.0, 1, self._y)

    def reset(self):
        """At rest, straight ahead; the pump at stand-by, the cylinder at a holding pressure."""
        p = self._p
        self.state[:] = 0.0
        atm = p[Param.P_ATM]
        self.state[State.P_PUMP] = atm + p[Param.PUMP_MARGIN]
        self.state[State.P_CF] = atm + p[Param.PUMP_MARGIN]
        self.state[State.P_LS] = atm
        self.state[State.P_G1] = self.state[State.P_G2] = p[Param.TANK_PRESSURE]
        self.state[State.P_RIGHT] = self.state[State.P_LEFT] = atm + 10.0e5
        self._y[:] = 0.0
        self._y[0] = self._y[1] = 10.0e5
        self._y[2] = p[Param.PUMP_MARGIN]

    def step(self, ehi_cmd, theta_ref_rad, omega_ref_rad_s, n_substeps=None):
        loader_advance(self.state, self._p, float(ehi_cmd), theta_ref_rad, omega_ref_rad_s,
                       self.n_substeps if n_substeps is None else n_substeps, self._y)
        return self._y

    def outputs(self):
        return self._y

    def oil_ledger(self):
        """The oil ledger since the reset (L's slots by name, m^3)."""
        return ledger_values(self.state, Ledger)
