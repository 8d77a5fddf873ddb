"""The 12-DOF mechanism of a hydraulic power steering with a variable-ratio rack and pinion
(paper: hps-variable-ratio-rack-pinion, eq 1-2 and its appendix).

Coordinates (the paper's order, eq 1):

    0 theta_SW  steering wheel        6 theta_FW-R  right road wheel (about its kingpin)
    1 theta_C   steering column       7 theta_CP-L  left contact patch
    2 theta_P   pinion                8 theta_CP-R  right contact patch
    3 x_H       cylinder housing      9 x_FW-L      left wheel, lateral
    4 x_R       rack (piston, rods)  10 x_FW-R      right wheel, lateral
    5 theta_FW-L left road wheel     11 x_V         front body, lateral

Springs (each with a damper of the same form): column K_C (SW-C), torsion bar K_B (C-P),
the rack-pinion mesh K_P, tie rods K_TR (rack - l*theta_FW), tyre torsion K_TRO (FW-CP),
the housing's mounts K_V (H-V), suspension lateral K_S (FW-V), tyre lateral K_T (FW-ground).

The variable ratio. The rack's travel per pinion angle is x_R = h(theta_P); its inverse
theta = g(x_R) has the slope G(x_R) = g'(x_R) = 1/N, the rack gain of the paper's Fig. 1
(rad/m; constant G_c about the centre, a smooth transition, constant G_e towards the ends).
The mesh is the potential V = K_P/2 * (theta_P - g(x_R))^2 (K_P the mesh's torsional
stiffness at the pinion): the torque on the pinion -K_P*d and the force on the rack
+K_P*d*G(x_R), d = theta_P - g(x_R), derived from one potential so that the mechanism
conserves energy. Linearised at d = 0 it is the paper's matrix (K_P, -K_P/N, K_P/N^2).
Re-evaluating a linear spring K_P/N^2 with the current ratio instead would make a spring
that adds or removes energy as the rack moves (tests/test_hps_variable_ratio.py shows both).

Friction, smoothed by tanh as the paper does: column bearing, rack in its guides (rack -
housing), kingpins, and the tyres' scrub at the contact patches.
"""
import math
from enum import auto

import numpy as np

from rig.kernels import Layout, compiled

N_DOF = 12
COORDINATES = ("theta_sw", "theta_c", "theta_p", "x_h", "x_r", "theta_fw_l", "theta_fw_r",
               "theta_cp_l", "theta_cp_r", "x_fw_l", "x_fw_r", "x_v")
Q_SW, Q_C, Q_P, Q_H, Q_R, Q_FWL, Q_FWR, Q_CPL, Q_CPR, Q_XFL, Q_XFR, Q_V = range(N_DOF)


class MechParam(Layout):
    """The mechanism's part of the parameter array (SI values by name: MECH_PARAMETERS)."""
    J_SW = auto()
    J_C = auto()
    J_P = auto()
    M_H = auto()
    M_R = auto()
    J_FW = auto()
    J_CP = auto()
    M_FW = auto()
    M_V = auto()
    K_C = auto()
    K_B = auto()
    K_P = auto()
    K_TR = auto()
    K_TRO = auto()
    K_V = auto()
    K_S = auto()
    K_T = auto()
    C_C = auto()
    C_B = auto()
    C_P = auto()
    C_TR = auto()
    C_TRO = auto()
    C_V = auto()
    C_S = auto()
    C_T = auto()
    ARM = auto()
    GAIN_CENTRE = auto()
    GAIN_END = auto()
    GAIN_X1 = auto()
    GAIN_X2 = auto()
    F_COLUMN = auto()
    F_RACK = auto()
    F_KINGPIN = auto()
    F_SCRUB = auto()
    FRICTION_VELOCITY = auto()
    FRICTION_VELOCITY_RACK = auto()


MECH_PARAMETERS = MechParam.names()


@compiled


def rack_gain(x, gc, ge, x1, x2):
    """G(x) = dtheta_P/dx_R (rad/m): gc for |x| <= x1, ge for |x| >= x2, a smoothstep
    (3u^2 - 2u^3) between."""
    ax = abs(x)
    if ax <= x1:
        return gc
    if ax >= x2:
        return ge
    u = (ax - x1) / (x2 - x1)
    return gc + (ge - gc) * u * u * (3.0 - 2.0 * u)


@compiled


def pinion_of_rack(x, gc, ge, x1, x2):
    """g(x) = integral of G from 0 to x (odd in x), in closed form."""
    ax = abs(x)
    if ax <= x1:
        v = gc * ax
    else:
        w = x2 - x1
        u = min(ax, x2) - x1
        s = u / w
        v = gc * x1 + gc * u + (ge - gc) * w * (s ** 3 - 0.5 * s ** 4)
        if ax > x2:
            v += ge * (ax - x2)
    return v if x >= 0.0 else -v


@compiled


def mass_diagonal(p):
    m = np.empty(N_DOF)
    m[Q_SW], m[Q_C], m[Q_P] = p[MechParam.J_SW], p[MechParam.J_C], p[MechParam.J_P]
    m[Q_H], m[Q_R] = p[MechParam.M_H], p[MechParam.M_R]
    m[Q_FWL] = m[Q_FWR] = p[MechParam.J_FW]
    m[Q_CPL] = m[Q_CPR] = p[MechParam.J_CP]
    m[Q_XFL] = m[Q_XFR] = p[MechParam.M_FW]
    m[Q_V] = p[MechParam.M_V]
    return m


@compiled


def elastic_forces(q, qd, p, out):
    """Generalised spring and damper forces (on each coordinate, into out). The springs'
    potential is mesh + quadratic springs; the dampers have the springs' form."""
    for i in range(N_DOF):
        out[i] = 0.0
    # column, torsion bar
    t = p[MechParam.K_C] * (q[Q_SW] - q[Q_C]) + p[MechParam.C_C] * (qd[Q_SW] - qd[Q_C])
    out[Q_SW] -= t
    out[Q_C] += t
    t = p[MechParam.K_B] * (q[Q_C] - q[Q_P]) + p[MechParam.C_B] * (qd[Q_C] - qd[Q_P])
    out[Q_C] -= t
    out[Q_P] += t
    # mesh: V = K_P/2 d^2, d = theta_P - g(x_R); damping on d's rate
    gain = rack_gain(q[Q_R], p[MechParam.GAIN_CENTRE], p[MechParam.GAIN_END],
                     p[MechParam.GAIN_X1], p[MechParam.GAIN_X2])
    d = q[Q_P] - pinion_of_rack(q[Q_R], p[MechParam.GAIN_CENTRE], p[MechParam.GAIN_END], p[MechParam.GAIN_X1],
                                p[MechParam.GAIN_X2])
    dd = qd[Q_P] - gain * qd[Q_R]
    t = p[MechParam.K_P] * d + p[MechParam.C_P] * dd
    out[Q_P] -= t
    out[Q_R] += t * gain
    # tie rods: stretch x_R - arm * theta_FW on each side
    for fw in (Q_FWL, Q_FWR):
        s = q[Q_R] - p[MechParam.ARM] * q[fw]
        sd = qd[Q_R] - p[MechParam.ARM] * qd[fw]
        f = p[MechParam.K_TR] * s + p[MechParam.C_TR] * sd
        out[Q_R] -= f
        out[fw] += p[MechParam.ARM] * f
    # tyre torsion: road wheel - contact patch
    for fw, cp in ((Q_FWL, Q_CPL), (Q_FWR, Q_CPR)):
        t = p[MechParam.K_TRO] * (q[fw] - q[cp]) + p[MechParam.C_TRO] * (qd[fw] - qd[cp])
        out[fw] -= t
        out[cp] += t
    # housing mounts to the body; suspensions to the body; tyres laterally to the ground
    f = p[MechParam.K_V] * (q[Q_H] - q[Q_V]) + p[MechParam.C_V] * (qd[Q_H] - qd[Q_V])
    out[Q_H] -= f
    out[Q_V] += f
    for xw in (Q_XFL, Q_XFR):
        f = p[MechParam.K_S] * (q[xw] - q[Q_V]) + p[MechParam.C_S] * (qd[xw] - qd[Q_V])
        out[xw] -= f
        out[Q_V] += f
        out[xw] -= p[MechParam.K_T] * q[xw] + p[MechParam.C_T] * qd[xw]


@compiled


def potential_energy(q, p):
    gc, ge, x1, x2 = p[MechParam.GAIN_CENTRE], p[MechParam.GAIN_END], p[MechParam.GAIN_X1], p[MechParam.GAIN_X2]
    e = 0.5 * p[MechParam.K_C] * (q[Q_SW] - q[Q_C]) ** 2 + 0.5 * p[MechParam.K_B] * (q[Q_C] - q[Q_P]) ** 2
    e += 0.5 * p[MechParam.K_P] * (q[Q_P] - pinion_of_rack(q[Q_R], gc, ge, x1, x2)) ** 2
    for fw in (Q_FWL, Q_FWR):
        e += 0.5 * p[MechParam.K_TR] * (q[Q_R] - p[MechParam.ARM] * q[fw]) ** 2
    e += 0.5 * p[MechParam.K_TRO] * ((q[Q_FWL] - q[Q_CPL]) ** 2 + (q[Q_FWR] - q[Q_CPR]) ** 2)
    e += 0.5 * p[MechParam.K_V] * (q[Q_H] - q[Q_V]) ** 2
    for xw in (Q_XFL, Q_XFR):
        e += 0.5 * p[MechParam.K_S] * (q[xw] - q[Q_V]) ** 2 + 0.5 * p[MechParam.K_T] * q[xw] ** 2
    return e


@compiled


def friction_forces(qd, p, out):
    """tanh-smoothed friction (added into out)."""
    v = p[MechParam.FRICTION_VELOCITY]
    out[Q_C] -= p[MechParam.F_COLUMN] * math.tanh(qd[Q_C] / v)
    f = p[MechParam.F_RACK] * math.tanh((qd[Q_R] - qd[Q_H]) / p[MechParam.FRICTION_VELOCITY_RACK])
    out[Q_R] -= f
    out[Q_H] += f
    for fw in (Q_FWL, Q_FWR):
        out[fw] -= p[MechParam.F_KINGPIN] * math.tanh(qd[fw] / v)
    for cp in (Q_CPL, Q_CPR):
        out[cp] -= p[MechParam.F_SCRUB] * math.tanh(qd[cp] / v)


def stiffness_matrix(p, x_rack=0.0):
    """K (12x12) linearised at a rack position with the mesh undeflected (d = 0): the
    paper's appendix with N = 1/G(x_rack)."""
    p = np.asarray(p, dtype=float)
    G = rack_gain(x_rack, p[MechParam.GAIN_CENTRE], p[MechParam.GAIN_END], p[MechParam.GAIN_X1], p[MechParam.GAIN_X2])
    return _matrix(p, G, "k")


def damping_matrix(p, x_rack=0.0):
    p = np.asarray(p, dtype=float)
    G = rack_gain(x_rack, p[MechParam.GAIN_CENTRE], p[MechParam.GAIN_END], p[MechParam.GAIN_X1], p[MechParam.GAIN_X2])
    return _matrix(p, G, "c")


def _matrix(p, G, kind):
    k = {n: p[MechParam[f"{kind}_{n}".upper()]]
         for n in ("c", "b", "p", "tr", "tro", "v", "s", "t")}
    arm = p[MechParam.ARM]
    K = np.zeros((N_DOF, N_DOF))

    def spring(i, j, kk, ci=1.0, cj=1.0):        # kk * (ci q_i - cj q_j)^2 / 2
        K[i, i] += kk * ci * ci
        if j is not None:
            K[j, j] += kk * cj * cj
            K[i, j] -= kk * ci * cj
            K[j, i] -= kk * ci * cj
    spring(Q_SW, Q_C, k["c"])
    spring(Q_C, Q_P, k["b"])
    spring(Q_P, Q_R, k["p"], 1.0, G)
    spring(Q_R, Q_FWL, k["tr"], 1.0, arm)
    spring(Q_R, Q_FWR, k["tr"], 1.0, arm)
    spring(Q_FWL, Q_CPL, k["tro"])
    spring(Q_FWR, Q_CPR, k["tro"])
    spring(Q_H, Q_V, k["v"])
    spring(Q_XFL, Q_V, k["s"])
    spring(Q_XFR, Q_V, k["s"])
    spring(Q_XFL, None, k["t"])
    spring(Q_XFR, None, k["t"])
    return K
