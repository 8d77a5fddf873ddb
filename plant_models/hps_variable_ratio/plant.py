"""The hydraulic power steering with a variable-ratio rack at parking: the 12-DOF mechanism
(plant_models/hps_variable_ratio/mechanics.py), the supply line (plant_models/hps_variable_ratio/supply_line.py), the
open-centre rotary valve (eq 10-12, its closing area eq 14) and the load pressure (eq 13)
acting on the rack and, as reaction, on the cylinder housing.

The valve's twist is the torsion bar's, phi = theta_C - theta_P. For phi > 0 the closing
orifice A2 = A_c(phi) narrows and the opening one A1 = A_c(-phi) widens:

    eq 14  A_c(phi) = A*W + (A2 - R phi)*W2     phi <= phi_key = A2/R
                    = (A + A2 - R phi)*W        phi > phi_key     (never below the leak area)

A and A2 are the gaps of the short and the long edge, W and W2 their widths, R the spool's
radius; the opening side is the same law at -phi, up to its full opening.

Integration: fixed substep; mechanics by semi-implicit Euler, the line's branch flows by
semi-implicit Euler with their resistance implicit, every node and the load pressure by the
linearly implicit step (the valve's orifices make them stiff).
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
from rig_plant_models.hps_variable_ratio.mechanics import (
    COORDINATES,
    MECH_PARAMETERS,
    N_DOF,
    Q_C,
    Q_FWL,
    Q_H,
    Q_P,
    Q_R,
    Q_SW,
    MechParam,
    elastic_forces,
    friction_forces,
    mass_diagonal,
    rack_gain,
)


class HydParam(Layout):
    """The valve's, line's and cylinder's part of the parameter array, after the mechanism's (M)."""
    VALVE_RADIUS = MechParam.end()
    SHORT_GAP = auto()
    LONG_GAP = auto()
    SHORT_WIDTH = auto()
    LONG_WIDTH = auto()
    LEAK_AREA = auto()
    OPEN_LIMIT = auto()
    CD = auto()
    RHO = auto()
    BETA = auto()
    V_HALF = auto()
    PISTON_AREA = auto()
    PUMP_FLOW = auto()
    RELIEF_PRESSURE = auto()
    RELIEF_GAIN = auto()
    DT = auto()


HYD_PARAMETERS = HydParam.names()
PARAMETERS = MECH_PARAMETERS + HYD_PARAMETERS

I_Q, I_QD, I_PL = 0, N_DOF, 2 * N_DOF


class Ledger(Layout):
    """The oil ledger, after the load pressure: the oil (m^3) through each of the circuit's
    ports since the reset (each flow as the substep uses it, times the substep). The
    line's nodes and the load's differential volume are balanced against these from their
    pressures (tests/test_oil_ledger.py); the line's nodes and branch flows follow."""
    OIL_PUMP = 2 * N_DOF + 1          # the pump into the line's first node
    OIL_RELIEF = auto()               # the first node to tank
    OIL_TO_VALVE = auto()             # the last node into the rotary valve's bridge
    OIL_TO_LOAD = auto()              # the bridge into the cylinder (its differential flow)


I_NODES = Ledger.end()

SENSORS = ("steering_wheel_angle_rad", "steering_wheel_speed_rad_s", "pinion_angle_rad",
           "rack_position_m", "road_wheel_angle_rad", "load_pressure_pa", "supply_pressure_pa",
           "steering_wheel_torque_nm")
TRUTH = ("boost_force_n", "torsion_bar_twist_rad", "pump_pressure_pa", "valve_flow_m3_s",
         "rack_gain_rad_per_m") + tuple(
             f"q_{c}_{'rad' if c.startswith('theta') else 'm'}" for c in COORDINATES)
N_OUT = len(SENSORS) + len(TRUTH)


@compiled


def closing_area(phi, p):
    """Eq 14 for the closing side (phi > 0 closes); the opening side is closing_area(-phi)."""
    r, a, a2 = p[HydParam.VALVE_RADIUS], p[HydParam.SHORT_GAP], p[HydParam.LONG_GAP]
    w, w2 = p[HydParam.SHORT_WIDTH], p[HydParam.LONG_WIDTH]
    if phi < -p[HydParam.OPEN_LIMIT]:
        phi = -p[HydParam.OPEN_LIMIT]
    if r * phi <= a2:
        area = a * w + (a2 - r * phi) * w2
    else:
        area = (a + a2 - r * phi) * w
    return area if area > p[HydParam.LEAK_AREA] else p[HydParam.LEAK_AREA]


@compiled


def _root(x):
    return math.sqrt(x) if x > 0.0 else 0.0


@compiled


def valve_flows(phi, ps, pl, p):
    """Eq 11-12: (Q_s, Q_L, dQ_s/dP_s, dQ_L/dP_L) of the open-centre bridge."""
    a1, a2 = closing_area(-phi, p), closing_area(phi, p)
    k = p[HydParam.CD] / math.sqrt(p[HydParam.RHO])
    r1, r2 = _root(ps - pl), _root(ps + pl)
    floor = math.sqrt(2.0e4)                        # laminar below 0.2 bar across an edge
    q1, q2 = k * a1 * r1, k * a2 * r2
    d1 = 0.5 * k * a1 / (r1 if r1 > floor else floor)
    d2 = 0.5 * k * a2 / (r2 if r2 > floor else floor)
    return q1 + q2, q1 - q2, d1 + d2, -d1 - d2


@compiled


def ladder_step(nodes, flows, caps, rs, ls, q_in, g_in, q_out, g_out, h):
    """One substep of the supply line's ladder: branch flows by semi-implicit Euler (their
    resistance implicit), then every node by the linearly implicit step. q_in/g_in: the flow
    into the first node and its conductance (d q_in/d p, e.g. a relief valve, as a
    positive number for a flow that falls with the pressure); q_out/g_out likewise out of
    the last node (the valve)."""
    n = caps.shape[0]
    for i in range(n - 1):
        flows[i] = (flows[i] + h * (nodes[i] - nodes[i + 1]) / ls[i]) / (1.0 + h * rs[i] / ls[i])
    for i in range(n):
        inflow = q_in if i == 0 else flows[i - 1]
        outflow = flows[i] if i < n - 1 else q_out
        g = (g_in if i == 0 else 0.0) + (g_out if i == n - 1 else 0.0)
        hc = h / caps[i]
        nodes[i] = nodes[i] + hc * (inflow - outflow) / (1.0 + hc * g)
        if nodes[i] < 0.0:
            nodes[i] = 0.0


@compiled("void(f8[:], f8[:], f8[:], f8[:], f8[:], f8, i8, f8[:])")


def hps_advance(x, p, caps, rs, ls, t_sw, n_sub, y):
    """n_sub substeps with the steering-wheel torque t_sw held; outputs into y."""
    h = p[HydParam.DT]
    m = mass_diagonal(p)
    q = x[I_Q:I_Q + N_DOF]
    qd = x[I_QD:I_QD + N_DOF]
    n_nodes = caps.shape[0]
    nodes = x[I_NODES:I_NODES + n_nodes]
    flows = x[I_NODES + n_nodes:I_NODES + 2 * n_nodes - 1]
    f = np.zeros(N_DOF)
    qs = 0.0
    for _ in range(n_sub):
        # mechanics
        elastic_forces(q, qd, p, f)
        friction_forces(qd, p, f)
        fb = p[HydParam.PISTON_AREA] * x[I_PL]
        f[Q_SW] += t_sw
        f[Q_R] += fb
        f[Q_H] -= fb
        for i in range(N_DOF):
            qd[i] += h * f[i] / m[i]
            q[i] += h * qd[i]
        # supply line (the valve's flow out of its last node)
        phi = q[Q_C] - q[Q_P]
        ps, pl = nodes[n_nodes - 1], x[I_PL]
        qs, ql, dqs, dql = valve_flows(phi, ps, pl, p)
        qrf, grf = 0.0, 0.0
        if nodes[0] > p[HydParam.RELIEF_PRESSURE]:
            qrf = p[HydParam.RELIEF_GAIN] * (nodes[0] - p[HydParam.RELIEF_PRESSURE])
            grf = p[HydParam.RELIEF_GAIN]
        ladder_step(nodes, flows, caps, rs, ls, p[HydParam.PUMP_FLOW] - qrf, grf, qs, dqs, h)
        x[Ledger.OIL_PUMP] += h * p[HydParam.PUMP_FLOW]
        x[Ledger.OIL_RELIEF] += h * qrf
        x[Ledger.OIL_TO_VALVE] += h * qs
        x[Ledger.OIL_TO_LOAD] += h * ql
        # load pressure, eq 13
        hl = h * 2.0 * p[HydParam.BETA] / p[HydParam.V_HALF]
        x[I_PL] = pl + hl * (ql - p[HydParam.PISTON_AREA] * (qd[Q_R] - qd[Q_H])) / (1.0 - hl * dql)
    y[0], y[1], y[2], y[3], y[4] = q[Q_SW], qd[Q_SW], q[Q_P], q[Q_R], q[Q_FWL]
    y[5], y[6], y[7] = x[I_PL], nodes[n_nodes - 1], t_sw
    y[8] = p[HydParam.PISTON_AREA] * x[I_PL]
    y[9] = q[Q_C] - q[Q_P]
    y[10] = nodes[0]
    y[11] = qs
    y[12] = rack_gain(q[Q_R], p[MechParam.GAIN_CENTRE], p[MechParam.GAIN_END],
                      p[MechParam.GAIN_X1], p[MechParam.GAIN_X2])
    for i in range(N_DOF):
        y[13 + i] = q[i]


class HpsPlant:
    """The steering at parking as a pure discrete-time object: `step(t_sw)`."""

    def __init__(self, values, period_s, substep_s, elements, viscosity_pa_s, valve_volume_m3):
        from rig_plant_models.hps_variable_ratio.supply_line import ladder
        self.n_substeps = substeps_per_period(period_s, substep_s)
        self._p = parameter_array(PARAMETERS, dict(values, dt=substep_s), "power steering")
        self.caps, self.rs, self.ls = ladder(elements, viscosity_pa_s, values["rho"],
                                             valve_volume_m3, values["beta"])
        self.n_nodes = len(self.caps)
        self.state = np.zeros(I_NODES + 2 * self.n_nodes - 1)
        self._y = np.zeros(N_OUT)
        self.reset()
        load_kernel(hps_advance, self.state, self._p, self.caps, self.rs, self.ls, 0.0, 1,
                    self._y)

    def reset(self):
        """At rest in neutral, the line at the open-centre stand-by pressure."""
        self.state[:] = 0.0
        ps = self.standby_pressure()
        self.state[I_NODES:I_NODES + self.n_nodes] = ps
        q0 = self._p[HydParam.PUMP_FLOW]
        self.state[I_NODES + self.n_nodes:] = q0
        # the line's pressure drop at the pump flow, so that it starts in equilibrium
        drop = np.concatenate(([0.0], np.cumsum(self.rs * q0)))
        self.state[I_NODES:I_NODES + self.n_nodes] += drop[-1] - drop
        self._y[:] = 0.0
        self._y[6] = ps
        self._y[10] = self.state[I_NODES]

    def standby_pressure(self):
        """The valve's inlet pressure at centre with the pump flow (eq 11, P_L = 0)."""
        p = self._p
        a = closing_area(0.0, p)
        return p[HydParam.RHO] * (p[HydParam.PUMP_FLOW] / (2.0 * p[HydParam.CD] * a)) ** 2

    def step(self, t_sw, n_substeps=None):
        hps_advance(self.state, self._p, self.caps, self.rs, self.ls, float(t_sw),
                    self.n_substeps if n_substeps is None else n_substeps, self._y)
        return self._y

    def outputs(self):
        return self._y

    def oil_ledger(self):
        """The oil ledger since the reset (L's slots by name, m^3)."""
        return ledger_values(self.state, Ledger)
