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
implicit step of plant_models.hydraulics.volume_step, the EHi spool by its exact ZOH
transition. Numba-compiled: parameters and state are float arrays indexed by the named
constants below.
"""
import math

import numpy as np

from plant_models.hydraulics import (check_valve_flow, orifice_flow, ramp_area,
                                     smooth_coulomb, spool_transition, volume_step)
from plant_models.kernel import compiled, load_kernel, parameter_array, substeps_per_period

# --- parameters ------------------------------------------------------------------------------
PARAMETERS = (
    # driver: the steering robot (position servo with a torque limit)
    "robot_kp", "robot_kd", "robot_torque_limit",
    # OSP mechanics (eq 6-7)
    "j_spool", "j_sleeve", "spring_stiffness", "spring_preload", "stop_angle", "stop_stiffness",
    "stop_damping", "spool_damping", "sleeve_damping", "sleeve_coulomb", "coulomb_velocity",
    # OSP orifices against phi (rad): opening angle, full-open angle, full area
    "in_open", "in_full", "in_area", "out_open", "out_full", "out_area",
    "ret_open", "ret_full", "ret_area", "ls_area", "ls_drain_area",
    # gerotor
    "displacement", "gerotor_leak",
    # pump and priority valve
    "pump_flow_max", "pump_margin", "pump_band", "pump_max_pressure", "standby_flow",
    "pv_mass", "pv_area", "pv_stiffness", "pv_preload", "pv_damping", "pv_stroke",
    "pv_cf_area", "pv_ef_area", "ef_pressure",
    # volumes
    "v_pump", "v_cf", "v_ls", "v_gerotor", "v_cylinder_centre", "bulk_modulus",
    "rho", "cq", "p_transition", "tank_pressure",
    # cylinder and kinematics
    "cyl_area", "cyl_friction", "cyl_friction_velocity", "lever_front", "lever_rear",
    "cyl_angle0", "alpha_max", "end_stiffness",
    # vehicle
    "j_articulation", "articulation_damping", "tyre_stiffness", "tyre_slide_torque",
    # seat (lateral acceleration)
    "seat_x", "seat_y", "rear_share",
    # EHi valve
    "ehi_area", "ehi_overlap", "ehi_ls_area",
    # ZOH transition of the EHi spool (filled in from its frequency and damping)
    "ehi_phi11", "ehi_phi12", "ehi_phi21", "ehi_phi22", "ehi_gam1", "ehi_gam2",
    "dt",
)
P = {name: i for i, name in enumerate(PARAMETERS)}
globals().update({f"P_{name.upper()}": i for name, i in P.items()})

# --- state -----------------------------------------------------------------------------------
STATE = ("theta", "omega", "theta1", "omega1", "alpha", "alpha_dot", "tyre_z",
         "pv_x", "pv_v", "ehi_x", "ehi_v",
         "p_pump", "p_cf", "p_ls", "p_g1", "p_g2", "p_right", "p_left", "alpha_ddot",
         "robot_torque")
S = {name: i for i, name in enumerate(STATE)}
globals().update({f"S_{name.upper()}": i for name, i in S.items()})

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
    pump for the fed port's pressure. Returns the changes of net inflow and conductance of
    (P, fed port, drained port, LS line), pairwise."""
    q1, g1 = check_valve_flow(a_e, p_cf - p_feed, cq, rho, ptr)
    q2, g2 = orifice_flow(a_e, p_drain - pt, cq, rho, ptr)
    q3, g3 = check_valve_flow(a_ls, p_feed - p_ls, cq, rho, ptr)
    return -q1, g1, q1, g1, -q2, g2, q3, g3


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
    z = z + dalpha
    z_max = slide_torque / stiffness
    if z > z_max:
        z = z_max
    elif z < -z_max:
        z = -z_max
    return z, stiffness * z


@compiled("void(f8[:], f8[:], f8, f8, f8, i8, f8[:])")
def loader_advance(x, p, ehi_cmd, theta_ref, omega_ref, n_sub, y):
    """Advance the loader by n_sub substeps holding the EHi command (spool reference in
    [-1, 1]) and the steering robot's reference (angle, speed). Outputs into y."""
    dt = p[P_DT]
    beta = p[P_BULK_MODULUS]
    rho = p[P_RHO]
    cq = p[P_CQ]
    ptr = p[P_P_TRANSITION]
    pt = p[P_TANK_PRESSURE]
    disp = p[P_DISPLACEMENT]
    area = p[P_CYL_AREA]
    tyre_torque = 0.0
    for _ in range(n_sub):
        th, om = x[S_THETA], x[S_OMEGA]
        th1, om1 = x[S_THETA1], x[S_OMEGA1]
        al, ald = x[S_ALPHA], x[S_ALPHA_DOT]
        pp, pcf, pls = x[S_P_PUMP], x[S_P_CF], x[S_P_LS]
        pg1, pg2, pr, pl = x[S_P_G1], x[S_P_G2], x[S_P_RIGHT], x[S_P_LEFT]

        # --- steering robot: position servo on the wheel with a torque limit ---------------
        tau = p[P_ROBOT_KP] * (theta_ref - th) + p[P_ROBOT_KD] * (omega_ref - om)
        lim = p[P_ROBOT_TORQUE_LIMIT]
        tau = lim if tau > lim else (-lim if tau < -lim else tau)

        # --- OSP spring package and its cross-pin stop (eq 6-7) ------------------------------
        phi = th - th1
        spring = p[P_SPRING_STIFFNESS] * phi
        if phi > 0.0:
            spring += p[P_SPRING_PRELOAD]
        elif phi < 0.0:
            spring -= p[P_SPRING_PRELOAD]
        over = abs(phi) - p[P_STOP_ANGLE]
        if over > 0.0:
            sgn = 1.0 if phi > 0.0 else -1.0
            spring += sgn * p[P_STOP_STIFFNESS] * over + p[P_STOP_DAMPING] * (om - om1)
        tau_motor = disp * (pg1 - pg2)
        tau_mu = p[P_SLEEVE_DAMPING] * om1 + smooth_coulomb(p[P_SLEEVE_COULOMB], om1,
                                                            p[P_COULOMB_VELOCITY])
        om = om + dt * (tau - spring - p[P_SPOOL_DAMPING] * om) / p[P_J_SPOOL]
        om1 = om1 + dt * (tau_motor - tau_mu + spring) / p[P_J_SLEEVE]
        th = th + dt * om
        th1 = th1 + dt * om1

        # --- OSP orifices: right turn (phi > 0) P -> G1, G2 -> R, L -> T; left mirrored ------
        a_in = ramp_area(phi, p[P_IN_OPEN], p[P_IN_FULL], p[P_IN_AREA])
        a_out = ramp_area(phi, p[P_OUT_OPEN], p[P_OUT_FULL], p[P_OUT_AREA])
        a_ret = ramp_area(phi, p[P_RET_OPEN], p[P_RET_FULL], p[P_RET_AREA])
        # the LS signal opens over the first degree of the inlet's travel
        a_ls = ramp_area(phi, p[P_IN_OPEN], p[P_IN_OPEN] + 0.01745, p[P_LS_AREA])
        if phi >= 0.0:
            (q_cf, g_cf, q_g1, g_g1, q_g2, g_g2, q_r, g_r, q_l, g_l, q_ls, g_ls) = _osp_edges(
                a_in, a_out, a_ret, a_ls, pcf, pg1, pg2, pr, pl, pls, pt, cq, rho, ptr)
        else:
            (q_cf, g_cf, q_g2, g_g2, q_g1, g_g1, q_l, g_l, q_r, g_r, q_ls, g_ls) = _osp_edges(
                a_in, a_out, a_ret, a_ls, pcf, pg2, pg1, pl, pr, pls, pt, cq, rho, ptr)
        q, g = orifice_flow(p[P_LS_DRAIN_AREA], pls - pt, cq, rho, ptr)  # LS drain (neutral)
        q_ls -= q; g_ls += g
        # gerotor: meters G1 -> G2 at D*omega1, leaks laminar between its sides
        q_gear = disp * om1
        leak = p[P_GEROTOR_LEAK]
        q_g1 -= q_gear + leak * (pg1 - pg2)
        q_g2 += q_gear + leak * (pg1 - pg2)
        g_g1 += leak
        g_g2 += leak

        # --- EHi 4/3 valve between the steering supply, the cylinder ports and tank ---------
        xe = x[S_EHI_X]
        ve = x[S_EHI_V]
        u = ehi_cmd
        x[S_EHI_X] = p[P_EHI_PHI11] * xe + p[P_EHI_PHI12] * ve + p[P_EHI_GAM1] * u
        x[S_EHI_V] = p[P_EHI_PHI21] * xe + p[P_EHI_PHI22] * ve + p[P_EHI_GAM2] * u
        xe = x[S_EHI_X]
        open_frac = abs(xe) - p[P_EHI_OVERLAP]
        if open_frac > 0.0:
            a_e = p[P_EHI_AREA] * open_frac / (1.0 - p[P_EHI_OVERLAP])
            a_els = p[P_EHI_LS_AREA] * (1.0 if open_frac > 0.05 else open_frac / 0.05)
            if xe > 0.0:       # P -> R, L -> T
                dq_cf, dg_cf, dq_r, dg_r, dq_l, dg_l, dq_ls, dg_ls = _ehi_edges(
                    a_e, a_els, pcf, pr, pl, pls, pt, cq, rho, ptr)
            else:              # P -> L, R -> T
                dq_cf, dg_cf, dq_l, dg_l, dq_r, dg_r, dq_ls, dg_ls = _ehi_edges(
                    a_e, a_els, pcf, pl, pr, pls, pt, cq, rho, ptr)
            q_cf += dq_cf; g_cf += dg_cf; q_r += dq_r; g_r += dg_r
            q_l += dq_l; g_l += dg_l; q_ls += dq_ls; g_ls += dg_ls

        # --- LS pump: a pressure-compensated flow source at LS + margin --------------------
        setpoint = pls + p[P_PUMP_MARGIN]
        if setpoint > p[P_PUMP_MAX_PRESSURE]:
            setpoint = p[P_PUMP_MAX_PRESSURE]
        frac = (setpoint - pp) / p[P_PUMP_BAND]
        frac = 0.0 if frac < 0.0 else (1.0 if frac > 1.0 else frac)
        q_pump = p[P_STANDBY_FLOW] + (p[P_PUMP_FLOW_MAX] - p[P_STANDBY_FLOW]) * frac
        g_pump = (p[P_PUMP_FLOW_MAX] - p[P_STANDBY_FLOW]) / p[P_PUMP_BAND] \
            if 0.0 < frac < 1.0 else 0.0

        # --- priority valve (eq 5): spool between CF pressure and LS + margin spring --------
        xv, vv = x[S_PV_X], x[S_PV_V]
        force = p[P_PV_AREA] * (pcf - pls) - p[P_PV_PRELOAD] - p[P_PV_STIFFNESS] * xv \
            - p[P_PV_DAMPING] * vv
        vv = vv + dt * force / p[P_PV_MASS]
        xv = xv + dt * vv
        stroke = p[P_PV_STROKE]
        if xv < 0.0:
            xv, vv = 0.0, 0.0
        elif xv > stroke:
            xv, vv = stroke, 0.0
        x[S_PV_X], x[S_PV_V] = xv, vv
        s_frac = xv / stroke
        q, g = orifice_flow(p[P_PV_CF_AREA] * (1.0 - s_frac), pp - pcf, cq, rho, ptr)  # P -> CF
        q_pp = q_pump - q
        g_pp = g_pump + g
        q_cf += q
        g_cf += g
        q, g = orifice_flow(p[P_PV_EF_AREA] * s_frac, pp - p[P_EF_PRESSURE], cq, rho, ptr)
        q_pp -= q
        g_pp += g

        # --- cylinder, kinematics, vehicle (eq 8) -----------------------------------------
        length, lever = cylinder_kinematics(al, p[P_LEVER_FRONT], p[P_LEVER_REAR],
                                            p[P_CYL_ANGLE0])
        length0, _ = cylinder_kinematics(0.0, p[P_LEVER_FRONT], p[P_LEVER_REAR], p[P_CYL_ANGLE0])
        xc = length - length0                         # extension: steers right (alpha > 0)
        vc = lever * ald
        force = area * (pr - pl) - smooth_coulomb(p[P_CYL_FRICTION], vc,
                                                  p[P_CYL_FRICTION_VELOCITY])
        x[S_TYRE_Z], tyre_torque = tyre_hysteresis(x[S_TYRE_Z], ald * dt, p[P_TYRE_STIFFNESS],
                                                   p[P_TYRE_SLIDE_TORQUE])
        end = 0.0
        if abs(al) > p[P_ALPHA_MAX]:      # the frames' end stops: stiff, critically damped
            end = -p[P_END_STIFFNESS] * (al - math.copysign(p[P_ALPHA_MAX], al)) \
                - 2.0 * math.sqrt(p[P_END_STIFFNESS] * p[P_J_ARTICULATION]) * ald
        acc = (force * lever - tyre_torque - p[P_ARTICULATION_DAMPING] * ald + end) \
            / p[P_J_ARTICULATION]
        ald = ald + dt * acc
        al = al + dt * ald
        q_r -= area * vc                              # the right chamber grows as it extends
        q_l += area * vc
        v_r = p[P_V_CYLINDER_CENTRE] + area * xc
        v_l = p[P_V_CYLINDER_CENTRE] - area * xc

        # --- volumes ----------------------------------------------------------------------
        x[S_P_PUMP] = volume_step(pp, q_pp, g_pp, dt * beta / p[P_V_PUMP])
        x[S_P_CF] = volume_step(pcf, q_cf, g_cf, dt * beta / p[P_V_CF])
        x[S_P_LS] = volume_step(pls, q_ls, g_ls, dt * beta / p[P_V_LS])
        x[S_P_G1] = volume_step(pg1, q_g1, g_g1, dt * beta / p[P_V_GEROTOR])
        x[S_P_G2] = volume_step(pg2, q_g2, g_g2, dt * beta / p[P_V_GEROTOR])
        x[S_P_RIGHT] = volume_step(pr, q_r, g_r, dt * beta / v_r)
        x[S_P_LEFT] = volume_step(pl, q_l, g_l, dt * beta / v_l)
        x[S_THETA], x[S_OMEGA], x[S_THETA1], x[S_OMEGA1] = th, om, th1, om1
        x[S_ALPHA], x[S_ALPHA_DOT], x[S_ALPHA_DDOT] = al, ald, acc
        x[S_ROBOT_TORQUE] = tau

    # --- outputs ---------------------------------------------------------------------------
    al, ald, acc = x[S_ALPHA], x[S_ALPHA_DOT], x[S_ALPHA_DDOT]
    share = p[P_REAR_SHARE]          # the rear frame's part of the articulation (its yaw)
    length, _ = cylinder_kinematics(al, p[P_LEVER_FRONT], p[P_LEVER_REAR], p[P_CYL_ANGLE0])
    length0, _ = cylinder_kinematics(0.0, p[P_LEVER_FRONT], p[P_LEVER_REAR], p[P_CYL_ANGLE0])
    y[0] = x[S_P_RIGHT]
    y[1] = x[S_P_LEFT]
    y[2] = x[S_P_PUMP]
    y[3] = x[S_P_LS]
    y[4] = al
    y[5] = x[S_THETA]
    y[6] = x[S_ROBOT_TORQUE]
    y[7] = x[S_OMEGA]
    y[8] = x[S_THETA] - x[S_THETA1]
    y[9] = ald
    y[10] = acc
    # seat at (seat_x, seat_y) from the rear frame's centre of rotation: lateral component
    # of psi'' x r - psi'^2 r, psi = share * alpha
    y[11] = share * acc * p[P_SEAT_X] - (share * ald) ** 2 * p[P_SEAT_Y]
    y[12] = tyre_torque
    y[13] = x[S_EHI_X]
    y[14] = x[S_PV_X]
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
        self.state[S_P_PUMP] = p[P_PUMP_MARGIN]
        self.state[S_P_CF] = p[P_PUMP_MARGIN]
        self.state[S_P_G1] = self.state[S_P_G2] = p[P_TANK_PRESSURE]
        self.state[S_P_RIGHT] = self.state[S_P_LEFT] = 10.0e5
        self._y[:] = 0.0
        self._y[0] = self._y[1] = 10.0e5
        self._y[2] = p[P_PUMP_MARGIN]

    def step(self, ehi_cmd, theta_ref_rad, omega_ref_rad_s, n_substeps=None):
        loader_advance(self.state, self._p, float(ehi_cmd), theta_ref_rad, omega_ref_rad_s,
                       self.n_substeps if n_substeps is None else n_substeps, self._y)
        return self._y

    def outputs(self):
        return self._y
