"""Active damping of a hydrostatic steering circuit by pressure-gradient feedback (paper:
osp-active-damping-wheel-loader, eq 1, 2 and 9).

The load-pressure difference dp = p_R - p_L is fed back through a gradient filter G(s) to a
flow command q (m^3/s) that the EHi valve adds to the metered flow:

    eq 9  (paper's controller):  G_c(s) = K * omega * s / (s + omega)
    eq 1  (high-pass form):      G_f(s) = K_f * s / (tau_f * s + 1)
    eq 2  (band-pass form):      G_f(s) = K_f * s / (tau_f * s + 1)^2

K is in m^3/Pa: the filters are derivatives of a pressure (Pa/s) rolled off above omega, so
q = K * omega * dp at high frequency: a leakage across the piston (flow from the side whose
pressure rises to the other), which is what damps a hydraulic spring-mass, but only while
the pressure moves: the high-pass takes the static part out, so the holding pressure is not
bled away. The EHi command is -q over its rated flow (positive command: P -> R, L -> T).
"""
import math

from rig_controllers.discrete import DiscreteFilter


def gradient_filter(form, gain_m3_per_pa, break_hz, dt_s):
    """The discretised (Tustin) feedback filter dp -> q of eq 9, 1 or 2."""
    w = 2.0 * math.pi * break_hz
    if form == "eq9":
        num, den = [gain_m3_per_pa * w, 0.0], [1.0, w]
    elif form == "highpass":               # eq 1 with tau_f = 1/omega
        num, den = [gain_m3_per_pa, 0.0], [1.0 / w, 1.0]
    elif form == "bandpass":               # eq 2 with tau_f = 1/omega
        num, den = [gain_m3_per_pa, 0.0], [1.0 / w**2, 2.0 / w, 1.0]
    else:
        raise ValueError(f"unknown filter form {form!r}")
    return DiscreteFilter.from_continuous(num, den, dt_s)


class ActiveDampingController:
    """dp -> EHi command. `enabled=False`: the EHi valve held at null (no damping)."""

    INTERNALS = ("load_pressure_pa", "damping_flow_m3_s", "ehi_command_unclipped_frac")

    def __init__(self, *, enabled, form, gain_m3_per_pa, break_hz, rated_flow_m3_s, dt_s):
        self.enabled = enabled
        self.rated_flow = rated_flow_m3_s
        self.filter = gradient_filter(form, gain_m3_per_pa, break_hz, dt_s)
        self.internals = [0.0, 0.0, 0.0]
        self.mode_code = 1 if enabled else 0
        self._first = True

    def reset(self):
        self._first = True

    def step(self, m):
        dp = m["right_cylinder_pressure_pa"] - m["left_cylinder_pressure_pa"]
        if self._first:                      # start from the present pressure, no kick
            self.filter.reset(dp)
            self._first = False
        q = self.filter.step(dp)
        u = -q / self.rated_flow if self.enabled else 0.0
        it = self.internals
        it[0] = dp
        it[1] = q
        it[2] = u
        return (u,)
