"""Load-cylinder force controller: spring tyre model and a lead-lag on the force error.

F_ref = -C_rw * x_rw (the spring of eq 2, here produced by the load cylinder); the force
error drives the load servo valve through K_f*(1 + 1/(T_i s))*(T_z s + 1)/(T_p s + 1).
The valve-to-force path is an integrator (flow into the cylinder's hydraulic capacitance),
so the proportional part sets the crossover; the integral removes the force error caused by
rack motion. Output: load-valve spool reference, a fraction of rated stroke in [-1, 1].

The class is the controller's design (constants, state at reset); `load_force_step` is its
per-sample law, compiled into the rig controller's kernel (controllers/closed_centre_ehps/rig_controller.py).
"""
from rig.kernels import compiled
from rig_controllers.discrete import (
    clamp_holding_integral,
    first_order_df2t,
    first_order_section,
    lead_lag,
)

# its state and parameters, from their offsets in the controller's arrays
L_LEAD_Z, L_INTEGRAL_U, L_INTEGRAL_Y, L_FORCE_REF = range(4)
N_LOAD_STATE = 4
L_STIFFNESS, L_GAIN, L_INTEGRAL_TIME, L_LEAD_B0, L_LEAD_B1, L_LEAD_A1, L_DT = range(7)
N_LOAD_PARAMETERS = 7


class LoadForceController:
    def __init__(self, *, dt_s, tyre_stiffness_n_per_m, gain_per_n, integral_time_s,
                 lead_zero_time_s, lead_pole_time_s):
        if integral_time_s <= 0.0:
            raise ValueError("integral time must be positive")
        self.stiffness = tyre_stiffness_n_per_m
        self.gain = gain_per_n
        self.ti = integral_time_s
        self.dt_s = dt_s
        self._lead = lead_lag(lead_zero_time_s, lead_pole_time_s, dt_s)

    def parameters(self):
        """The constants in the order L_* of the kernel's parameter array."""
        lead = self._lead
        return [self.stiffness, self.gain, self.ti, lead.b[0], lead.b[1], lead.a[1], self.dt_s]

    def initial_state(self):
        """The state at reset, in the order L_*: everything at rest."""
        self._lead.reset(0.0)
        return [self._lead.z[0], 0.0, 0.0, 0.0]


@compiled
def load_force_step(s, o, c, q, rack_position_m, load_force_n):
    """One sample with state s[o:] and parameters c[q:]: the load valve's spool reference."""
    f_ref = -c[q + L_STIFFNESS] * rack_position_m
    s[o + L_FORCE_REF] = f_ref
    e = f_ref - load_force_n
    # the integral 1/(T_i s)
    i_new = first_order_section(e, s[o + L_INTEGRAL_U], s[o + L_INTEGRAL_Y], 0.0, 1.0,
                                c[q + L_INTEGRAL_TIME], 0.0, c[q + L_DT])
    lead, z = first_order_df2t(c[q + L_LEAD_B0], c[q + L_LEAD_B1], c[q + L_LEAD_A1],
                               s[o + L_LEAD_Z], e + i_new)
    s[o + L_LEAD_Z] = z
    u, i_new = clamp_holding_integral(c[q + L_GAIN] * lead, 1.0, i_new, s[o + L_INTEGRAL_Y])
    s[o + L_INTEGRAL_U] = e
    s[o + L_INTEGRAL_Y] = i_new
    return u
