"""Load-cylinder force controller: spring tyre model and a lead-lag on the force error.

F_ref = -C_rw * x_rw (the spring of eq 2, here produced by the load cylinder); the force
error drives the load servo valve through K_f*(1 + 1/(T_i s))*(T_z s + 1)/(T_p s + 1).
The valve-to-force path is an integrator (flow into the cylinder's hydraulic capacitance),
so the proportional part sets the crossover; the integral removes the force error caused by
rack motion. Output: load-valve spool reference, a fraction of rated stroke in [-1, 1].
"""
from controllers.discrete import FirstOrderSection, clamp_holding_integral, lead_lag


class LoadForceController:
    def __init__(self, *, dt_s, tyre_stiffness_n_per_m, gain_per_n, integral_time_s,
                 lead_zero_time_s, lead_pole_time_s):
        if integral_time_s <= 0.0:
            raise ValueError("integral time must be positive")
        self.stiffness = tyre_stiffness_n_per_m
        self.gain = gain_per_n
        self.ti = integral_time_s
        self._lead = lead_lag(lead_zero_time_s, lead_pole_time_s, dt_s)
        self._integral = FirstOrderSection(dt_s)        # 1/(T_i s)
        self.reset()

    def reset(self):
        self._lead.reset(0.0)
        self._integral.reset()
        self.force_ref_n = 0.0

    def step(self, rack_position_m, load_force_n):
        f_ref = -self.stiffness * rack_position_m
        self.force_ref_n = f_ref
        e = f_ref - load_force_n
        sec = self._integral
        i_new = sec.peek(e, 0.0, 1.0, self.ti, 0.0)
        u, i_new = clamp_holding_integral(self.gain * self._lead.step(e + i_new), 1.0, i_new,
                                          sec.y)
        sec.commit(e, i_new)
        return u
