"""Pre-filters that shape the pressure reference (eq 14): none, first-order low-pass, and
open-centre dynamics.

All take the static boost-curve reference p_L(T, q) and the torsion-bar torque and return
the filtered load-pressure reference, one sample at a time.
"""
from controllers.discrete import FirstOrderSection, first_order_lowpass


class NoPrefilter:
    name = "none"

    def reset(self, p0=0.0):
        pass

    def step(self, p_static_pa, torque_nm):
        return p_static_pa


class LowPassPrefilter:
    """G_filter = 1/(1 + s/omega_b), fixed break frequency (the paper's 50 Hz case)."""
    name = "lowpass"

    def __init__(self, break_hz, dt_s):
        if break_hz <= 0.0:
            raise ValueError("pre-filter break frequency must be positive")
        self.break_hz = break_hz
        self._f = first_order_lowpass(break_hz, dt_s)

    def reset(self, p0=0.0):
        self._f.reset(p0)

    def step(self, p_static_pa, torque_nm):
        return self._f.step(p_static_pa)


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
        self._n = n_points
        self.tau_table_s = [
            valve.pressure_time_constant(self._t0 + i * self._dT, load_volume_m3,
                                         pump_volume_m3, bulk_modulus_pa)
            for i in range(n_points)]
        self._section = FirstOrderSection(dt_s)

    def time_constant(self, torque_nm):
        f = (torque_nm - self._t0) / self._dT
        if f <= 0.0:
            return self.tau_table_s[0]
        if f >= self._n - 1:
            return self.tau_table_s[-1]
        i = int(f)
        r = f - i
        tab = self.tau_table_s
        return tab[i] + r * (tab[i + 1] - tab[i])

    def reset(self, p0=0.0):
        self._section.reset(p0, p0)

    def step(self, p_static_pa, torque_nm):
        return self._section.step(p_static_pa, 0.0, 1.0, self.time_constant(torque_nm), 1.0)


def make_prefilter(kind, *, break_hz, valve, load_volume_m3, pump_volume_m3,
                   bulk_modulus_pa, dt_s):
    if kind == "none":
        return NoPrefilter()
    if kind == "lowpass":
        return LowPassPrefilter(break_hz, dt_s)
    if kind == "open_centre":
        return OpenCentrePrefilter(valve, load_volume_m3, pump_volume_m3, bulk_modulus_pa, dt_s)
    raise ValueError(f"unknown pre-filter {kind!r}")
