"""Load-cylinder force controller: spring tyre model and a lead-lag on the force error.

F_ref = -C_rw * x_rw (the spring of eq 2, here produced by the load cylinder); the force
error drives the load servo valve through K_f*(1 + 1/(T_i s))*(T_z s + 1)/(T_p s + 1).
The valve-to-force path is an integrator (flow into the cylinder's hydraulic capacitance),
so the proportional part sets the crossover; the integral removes the force error caused by
rack motion. Output: load-valve spool reference, a fraction of rated stroke in [-1, 1].
"""
from controllers.discrete import lead_lag


class LoadForceController:
    def __init__(self, *, dt_s, tyre_stiffness_n_per_m, gain_per_n, integral_time_s,
                 lead_zero_time_s, lead_pole_time_s):
        if integral_time_s <= 0.0:
            raise ValueError("integral time must be positive")
        self.dt_s = dt_s
        self.stiffness = tyre_stiffness_n_per_m
        self.gain = gain_per_n
        self.ti = integral_time_s
        self._lead = lead_lag(lead_zero_time_s, lead_pole_time_s, dt_s)
        self.reset()

    def reset(self):
        self._lead.reset(0.0)
        self._i = 0.0
        self._e_prev = 0.0
        self.force_ref_n = 0.0

    def step(self, rack_position_m, load_force_n):
        f_ref = -self.stiffness * rack_position_m
        self.force_ref_n = f_ref
        e = f_ref - load_force_n
        i_new = self._i + 0.5 * self.dt_s / self.ti * (e + self._e_prev)
        u = self.gain * self._lead.step(e + i_new)
        if u > 1.0 or u < -1.0:
            u = 1.0 if u > 0.0 else -1.0
            if (u > 0.0) == (i_new > self._i):
                i_new = self._i
        self._i = i_new
        self._e_prev = e
        return u
