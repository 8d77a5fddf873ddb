"""Load-cylinder force controller: spring tyre model and a lead-lag on the force error.

F_ref = -C_rw * x_rw (the spring of eq 2, here produced by the load cylinder), or the
vehicle-tyre model's rack force (rig_controllers.vehicle_tyre) where the scenario drives a
vehicle; the force error drives the load servo valve through
K_f*(1 + 1/(T_i s))*(T_z s + 1)/(T_p s + 1). The valve-to-force path is an integrator
(flow into the cylinder's hydraulic capacitance), so the proportional part sets the
crossover; the integral removes the force error caused by rack motion. Output: load-valve
spool reference, a fraction of rated stroke in [-1, 1].

The class is the controller's design (constants, state at reset); `load_force_step` is its
per-sample law, compiled into the rig controller's kernel (controllers/closed_centre_ehps/rig_controller.py).
"""
from enum import auto

from rig.kernels import Layout, compiled
from rig_controllers.discrete import (
    clamp_holding_integral,
    first_order_df2t,
    first_order_section,
    lead_lag,
)


class LoadState(Layout):
    """The load-force loop's state, from its offset in the controller's state array."""
    LEAD_Z = auto()
    INTEGRAL_U = auto()
    INTEGRAL_Y = auto()
    FORCE_REF = auto()


N_LOAD_STATE = len(LoadState)


class LoadParam(Layout):
    """The load-force loop's parameters, from their offset in the controller's parameter
    array."""
    STIFFNESS = auto()
    GAIN = auto()
    INTEGRAL_TIME = auto()
    LEAD_B0 = auto()
    LEAD_B1 = auto()
    LEAD_A1 = auto()
    DT = auto()


N_LOAD_PARAMETERS = len(LoadParam)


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
def spring_force(c, q, rack_position_m):
    """The spring tyre's force reference -C_rw x_rw (eq 2)."""
    return -c[q + LoadParam.STIFFNESS] * rack_position_m


@compiled
def load_force_step(s, o, c, q, f_ref, load_force_n):
    """One sample with state s[o:] and parameters c[q:]: the load valve's spool reference
    for the force reference f_ref (the spring's, or the vehicle-tyre model's)."""
    s[o + LoadState.FORCE_REF] = f_ref
    e = f_ref - load_force_n
    # the integral 1/(T_i s)
    i_new = first_order_section(e, s[o + LoadState.INTEGRAL_U], s[o + LoadState.INTEGRAL_Y], 0.0, 1.0,
                                c[q + LoadParam.INTEGRAL_TIME], 0.0, c[q + LoadParam.DT])
    lead, z = first_order_df2t(c[q + LoadParam.LEAD_B0], c[q + LoadParam.LEAD_B1], c[q + LoadParam.LEAD_A1],
                               s[o + LoadState.LEAD_Z], e + i_new)
    s[o + LoadState.LEAD_Z] = z
    u, i_new = clamp_holding_integral(c[q + LoadParam.GAIN] * lead, 1.0, i_new, s[o + LoadState.INTEGRAL_Y])
    s[o + LoadState.INTEGRAL_U] = e
    s[o + LoadState.INTEGRAL_Y] = i_new
    return u


def _tracking_error(log):
    """The load cylinder's force less the controller's reference, cycle by cycle (N)."""
    import numpy as np

    from rig.studies.measures import series_of
    t_ref, ref = series_of(log, "/rig/controller", "load_force_reference_n")
    t_f, force = series_of(log, "/rig/sensors", "load_cylinder_force_n")
    if len(t_ref) != len(t_f) or not np.array_equal(t_ref, t_f):
        raise LookupError("the controller's and the sensors' records are not of the same cycles")
    return force - ref


def load_force_tracking_rms_n(log, result):
    """RMS of the load cylinder's force against its reference over the run."""
    import numpy as np
    err = _tracking_error(log)
    return float(np.sqrt(np.mean(err * err)))


def load_force_tracking_max_n(log, result):
    """Largest |force - reference| of the load cylinder over the run."""
    import numpy as np
    return float(np.max(np.abs(_tracking_error(log))))
