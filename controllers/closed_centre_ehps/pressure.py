"""Closed-centre chamber pressure controller: lead-lag of eq 13 with adaptive K_q, K_c.

    G_ctrl(s) = K_p0/K^_q * (tau_c s + 1)/(tau_c s + gamma) * (s/omega_v + 1)/(alpha s/omega_v + 1)
    tau_c = V/(beta K^_c)

K^_q and K^_c are re-estimated every sample from eq 30-35 at the measured chamber pressure
and the present meter-in/meter-out openings, so the first section cancels the chamber pole
(K_c + C_s s) of eq 29 wherever the operating point is, and the loop gain
K_p0*beta/(V s) is independent of it. K_p0 is set from a crossover frequency:
K_p0 = 2*pi*f_c*V/beta. Meter-in and meter-out valves move together (eq 28) about a small
bias opening. The first section is a FirstOrderSection, held against wind-up while the
valves saturate.

The class is the loop's design (its constants, checked, and its state at reset);
`chamber_pressure_step` is its per-sample law, compiled into the rig controller's kernel
(controllers/closed_centre_ehps/rig_controller.py) and working on that kernel's state and parameter arrays.
"""
import math
from enum import auto

from rig.kernels import Layout, compiled
from rig_controllers.discrete import (
    clamp_holding_integral,
    first_order_df2t,
    first_order_section,
    lead_lag,
)


class ChamberState(Layout):
    """One chamber loop's state, from its offset in the controller's state array."""
    LEAD_Z = auto()
    SECTION_U = auto()
    SECTION_Y = auto()
    X_IN = auto()
    X_OUT = auto()
    KQ = auto()
    KC = auto()


N_CHAMBER_STATE = len(ChamberState)


class ChamberParam(Layout):
    """One chamber loop's parameters, from their offset in the controller's parameter
    array (one set for both chambers)."""
    KP0 = auto()
    GAMMA = auto()
    CAPACITANCE = auto()
    SUPPLY = auto()
    K_FLOW = auto()
    BIAS = auto()
    X_LIMIT = auto()
    P_FLOOR = auto()
    LEAD_B0 = auto()
    LEAD_B1 = auto()
    LEAD_A1 = auto()
    DT = auto()


def pressure_loop_gain(crossover_hz, chamber_volume_m3, bulk_modulus_pa):
    """K_p0 of eq 13, from the crossover frequency the loop is designed for: with the first
    section cancelling the chamber pole, the loop gain is K_p0*beta/(V s), whose magnitude
    is 1 at omega_c = 2*pi*f_c, so K_p0 = 2*pi*f_c*V/beta (m^3/Pa per s)."""
    return 2.0 * math.pi * crossover_hz * chamber_volume_m3 / bulk_modulus_pa


class ChamberPressureController:
    def __init__(self, *, dt_s, crossover_hz, gamma, alpha, valve_natural_hz, chamber_volume_m3,
                 bulk_modulus_pa, supply_pressure_pa, flow_coefficient, oil_density_kg_m3,
                 valve_area_m2, valve_bias):
        if not 0.0 <= gamma < 1.0:
            raise ValueError("gamma must be in [0, 1)")
        if not 0.0 < alpha <= 1.0:
            raise ValueError("alpha must be in (0, 1]")
        self.kp0 = pressure_loop_gain(crossover_hz, chamber_volume_m3, bulk_modulus_pa)
        self.gamma = gamma
        self.cap_m3_per_pa = chamber_volume_m3 / bulk_modulus_pa
        self.ps = supply_pressure_pa
        self.k_flow = flow_coefficient * valve_area_m2 * math.sqrt(2.0 / oil_density_kg_m3)
        self.bias = valve_bias
        self.x_limit = 1.0 - valve_bias
        wv = 2.0 * math.pi * valve_natural_hz
        self._lead = lead_lag(1.0 / wv, alpha / wv, dt_s)
        self.dt_s = dt_s
        self._p_floor = 1.0e4

    def parameters(self):
        """The loop's constants in the order C_* of the kernel's parameter array."""
        lead = self._lead
        return [self.kp0, self.gamma, self.cap_m3_per_pa, self.ps, self.k_flow, self.bias,
                self.x_limit, self._p_floor, lead.b[0], lead.b[1], lead.a[1], self.dt_s]

    def initial_state(self):
        """The loop's state at reset, in the order C_*: lead-lag and section at rest, both
        valves at their bias opening, no estimates yet."""
        self._lead.reset(0.0)
        return [self._lead.z[0], 0.0, 0.0, self.bias, self.bias, 0.0, 0.0]


@compiled
def chamber_estimates(p_pa, x_in, x_out, ps, k_flow, p_floor):
    """Eq 30-35 at chamber pressure p and openings (x_in, x_out): (K_q, K_c)."""
    p = p_floor if p_floor > p_pa else p_pa
    top = ps - p_floor
    p = top if top < p else p
    r_in = math.sqrt(ps - p)
    r_out = math.sqrt(p)
    kq = k_flow * (r_in + r_out)                                           # (30)+(31)
    x_in = 0.0 if 0.0 > x_in else x_in
    x_out = 0.0 if 0.0 > x_out else x_out
    kc = k_flow * (x_in / (2.0 * r_in) + x_out / (2.0 * r_out))             # (34), (35)
    return kq, kc


@compiled
def chamber_pressure_step(s, o, c, q, p_ref_pa, p_meas_pa):
    """One sample of the chamber loop with state s[o:] and parameters c[q:]: returns the
    (meter-in, meter-out) openings as fractions of rated stroke."""
    kq, kc = chamber_estimates(p_meas_pa, s[o + ChamberState.X_IN], s[o + ChamberState.X_OUT],
                               c[q + ChamberParam.SUPPLY], c[q + ChamberParam.K_FLOW],
                               c[q + ChamberParam.P_FLOOR])
    s[o + ChamberState.KQ] = kq
    s[o + ChamberState.KC] = kc
    e = p_ref_pa - p_meas_pa
    g = c[q + ChamberParam.GAMMA]
    tau_c = c[q + ChamberParam.CAPACITANCE] / (1e-16 if 1e-16 > kc else kc)
    # (tau_c s + 1)/(tau_c s + gamma) = 1 + (1 - gamma)/(tau_c s + gamma)
    i_new = first_order_section(e, s[o + ChamberState.SECTION_U], s[o + ChamberState.SECTION_Y], 0.0, 1.0 - g,
                                tau_c, g, c[q + ChamberParam.DT])
    lead, z = first_order_df2t(c[q + ChamberParam.LEAD_B0], c[q + ChamberParam.LEAD_B1], c[q + ChamberParam.LEAD_A1],
                               s[o + ChamberState.LEAD_Z], e + i_new)
    s[o + ChamberState.LEAD_Z] = z
    u, i_new = clamp_holding_integral(c[q + ChamberParam.KP0] / kq * lead, c[q + ChamberParam.X_LIMIT], i_new,
                                      s[o + ChamberState.SECTION_Y])
    s[o + ChamberState.SECTION_U] = e
    s[o + ChamberState.SECTION_Y] = i_new
    x_in = c[q + ChamberParam.BIAS] + u
    x_out = c[q + ChamberParam.BIAS] - u
    x_in = 0.0 if 0.0 > x_in else x_in
    x_out = 0.0 if 0.0 > x_out else x_out
    s[o + ChamberState.X_IN] = x_in
    s[o + ChamberState.X_OUT] = x_out
    return x_in, x_out
