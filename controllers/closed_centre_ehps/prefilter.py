"""Pre-filters that shape the pressure reference (eq 14): none, first-order low-pass, and
open-centre dynamics.

All take the static boost-curve reference p_L(T, q) and the torsion-bar torque and give
the filtered load-pressure reference, one sample at a time. Each class is a filter's design
(its kind, constants and state at reset); `prefilter_step` is the per-sample law of all
three, compiled into the rig controller's kernel (controllers/closed_centre_ehps/rig_controller.py).
"""
from enum import auto

import numpy as np

from rig.kernels import Layout, compiled
from rig_controllers.discrete import first_order_df2t, first_order_lowpass, first_order_section

KIND_NONE, KIND_LOWPASS, KIND_OPEN_CENTRE = 0.0, 1.0, 2.0


class PrefilterParam(Layout):
    """The pre-filter's parameters, from their offset in the controller's parameter array."""
    KIND = auto()
    B0 = auto()
    B1 = auto()
    A1 = auto()
    TORQUE0 = auto()
    TORQUE_STEP = auto()
    DT = auto()


N_PREFILTER_PARAMETERS = len(PrefilterParam)


class PrefilterState(Layout):
    """The pre-filter's state, from its offset in the controller's state array: the
    low-pass filter's, or the open-centre section's last input and output."""
    Z = auto()
    U = auto()
    Y = auto()


N_PREFILTER_STATE = len(PrefilterState)


class NoPrefilter:
    name = "none"
    table = np.zeros(1)

    def parameters(self):
        return [KIND_NONE, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]

    def initial_state(self, p0=0.0):
        return [0.0, 0.0, 0.0]


class LowPassPrefilter:
    """G_filter = 1/(1 + s/omega_b), fixed break frequency (the paper's 50 Hz case)."""
    name = "lowpass"
    table = np.zeros(1)

    def __init__(self, break_hz, dt_s):
        if break_hz <= 0.0:
            raise ValueError("pre-filter break frequency must be positive")
        self.break_hz = break_hz
        self._f = first_order_lowpass(break_hz, dt_s)

    def parameters(self):
        f = self._f
        return [KIND_LOWPASS, f.b[0], f.b[1], f.a[1], 0.0, 0.0, 0.0]

    def initial_state(self, p0=0.0):
        """In steady state at p0."""
        self._f.reset(p0)
        return [self._f.z[0], 0.0, 0.0]


class OpenCentrePrefilter:
    """First-order low-pass whose time constant is that of the open-centre valve at the
    present torque: tau(T) = (V_0 + V_s (K_c2/K_c1)^2)/(beta K_c(T)) (eq 8, dominant pole).

    Small torque: the valve is wide open, K_c is large and the filter fast; high torque: the
    closing edges make K_c small and the filter slow, which is how the open-centre system
    trades bandwidth for boost gain. tau(T) is tabulated at construction.
    """
    name = "open_centre"

    def __init__(self, valve, load_volume_m3, pump_volume_m3, bulk_modulus_pa, dt_s,
                 torque_span_nm=20.0, n_points=801):
        self._t0 = -torque_span_nm
        self._dT = 2.0 * torque_span_nm / (n_points - 1)
        self.dt_s = dt_s
        self.table = np.array([          # tau(T) in s at T = t0, t0 + dT, ...
            valve.pressure_time_constant(self._t0 + i * self._dT, load_volume_m3,
                                         pump_volume_m3, bulk_modulus_pa)
            for i in range(n_points)])

    def time_constant(self, torque_nm):
        return table_lookup(self.table, self._t0, self._dT, torque_nm)

    def parameters(self):
        return [KIND_OPEN_CENTRE, 0.0, 0.0, 0.0, self._t0, self._dT, self.dt_s]

    def initial_state(self, p0=0.0):
        """In steady state at p0."""
        return [0.0, p0, p0]


@compiled
def table_lookup(table, x0, dx, x):
    """Linear interpolation in a table of values at x0, x0 + dx, ...; its end values beyond."""
    f = (x - x0) / dx
    n = table.shape[0]
    if f <= 0.0:
        return table[0]
    if f >= n - 1:
        return table[n - 1]
    i = int(f)
    r = f - i
    return table[i] + r * (table[i + 1] - table[i])


@compiled
def prefilter_step(s, o, c, q, table, p_static_pa, torque_nm):
    """One sample of the pre-filter with state s[o:], parameters c[q:] and (open-centre)
    the time-constant table: the filtered load-pressure reference."""
    kind = c[q + PrefilterParam.KIND]
    if kind == KIND_NONE:
        return p_static_pa
    if kind == KIND_LOWPASS:
        y, z = first_order_df2t(c[q + PrefilterParam.B0], c[q + PrefilterParam.B1],
                                c[q + PrefilterParam.A1], s[o + PrefilterState.Z], p_static_pa)
        s[o + PrefilterState.Z] = z
        return y
    tau = table_lookup(table, c[q + PrefilterParam.TORQUE0], c[q + PrefilterParam.TORQUE_STEP], torque_nm)
    y = first_order_section(p_static_pa, s[o + PrefilterState.U], s[o + PrefilterState.Y], 0.0, 1.0, tau, 1.0,
                            c[q + PrefilterParam.DT])
    s[o + PrefilterState.U] = p_static_pa
    s[o + PrefilterState.Y] = y
    return y


def make_prefilter(kind, *, break_hz, valve, load_volume_m3, pump_volume_m3,
                   bulk_modulus_pa, dt_s):
    if kind == "none":
        return NoPrefilter()
    if kind == "lowpass":
        return LowPassPrefilter(break_hz, dt_s)
    if kind == "open_centre":
        return OpenCentrePrefilter(valve, load_volume_m3, pump_volume_m3, bulk_modulus_pa, dt_s)
    raise ValueError(f"unknown pre-filter {kind!r}")
