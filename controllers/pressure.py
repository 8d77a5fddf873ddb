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
"""
import math

from controllers.discrete import FirstOrderSection, clamp_holding_integral, lead_lag


class ChamberPressureController:
    def __init__(self, *, dt_s, crossover_hz, gamma, alpha, valve_natural_hz, chamber_volume_m3,
                 bulk_modulus_pa, supply_pressure_pa, flow_coefficient, oil_density_kg_m3,
                 valve_area_m2, valve_bias):
        if not 0.0 <= gamma < 1.0:
            raise ValueError("gamma must be in [0, 1)")
        if not 0.0 < alpha <= 1.0:
            raise ValueError("alpha must be in (0, 1]")
        self.kp0 = 2.0 * math.pi * crossover_hz * chamber_volume_m3 / bulk_modulus_pa
        self.gamma = gamma
        self.cap_m3_per_pa = chamber_volume_m3 / bulk_modulus_pa
        self.ps = supply_pressure_pa
        self.k_flow = flow_coefficient * valve_area_m2 * math.sqrt(2.0 / oil_density_kg_m3)
        self.bias = valve_bias
        self.x_limit = 1.0 - valve_bias
        wv = 2.0 * math.pi * valve_natural_hz
        self._lead = lead_lag(1.0 / wv, alpha / wv, dt_s)
        self._section = FirstOrderSection(dt_s)
        self._p_floor = 1.0e4
        self.reset()

    def reset(self):
        self._lead.reset(0.0)
        self._section.reset()
        self.x_in = self.bias
        self.x_out = self.bias
        self.kq_hat = 0.0
        self.kc_hat = 0.0

    def estimates(self, p_pa, x_in, x_out):
        """Eq 30-35 at chamber pressure p and openings (x_in, x_out): (K_q, K_c)."""
        p = min(max(p_pa, self._p_floor), self.ps - self._p_floor)
        r_in = math.sqrt(self.ps - p)
        r_out = math.sqrt(p)
        kq = self.k_flow * (r_in + r_out)                                       # (30)+(31)
        kc = self.k_flow * (max(x_in, 0.0) / (2.0 * r_in) + max(x_out, 0.0) / (2.0 * r_out))
        return kq, kc                                                            # (34), (35)

    def step(self, p_ref_pa, p_meas_pa):
        """One sample: returns (meter-in, meter-out) openings as fractions of rated stroke."""
        kq, kc = self.estimates(p_meas_pa, self.x_in, self.x_out)
        self.kq_hat, self.kc_hat = kq, kc
        e = p_ref_pa - p_meas_pa
        g = self.gamma
        tau_c = self.cap_m3_per_pa / max(kc, 1e-16)
        # (tau_c s + 1)/(tau_c s + gamma) = 1 + (1 - gamma)/(tau_c s + gamma)
        sec = self._section
        i_new = sec.peek(e, 0.0, 1.0 - g, tau_c, g)
        u, i_new = clamp_holding_integral(self.kp0 / kq * self._lead.step(e + i_new),
                                          self.x_limit, i_new, sec.y)
        sec.commit(e, i_new)
        self.x_in = max(self.bias + u, 0.0)
        self.x_out = max(self.bias - u, 0.0)
        return self.x_in, self.x_out
