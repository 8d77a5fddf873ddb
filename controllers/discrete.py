"""Tustin-discretised linear primitives: first order, second order, lead-lag, PI.

Continuous designs are turned into difference equations once, at construction, with the
bilinear transform, as the paper does: s = (2/T)(z - 1)/(z + 1) substituted into the
polynomials here (numpy only; the replay does not pay scipy.signal's 0.6 s import), tested
against scipy.signal.cont2discrete(method="bilinear").
Where a coefficient changes every sample (the adaptive pressure controller, the open-centre
pre-filter) or an integrator must stop winding up, `FirstOrderSection` applies the
closed-form bilinear transform of a first-order section, `tustin_first_order`, each sample;
the two agree (tests/test_discrete.py).
"""
import math

import numpy as np

from rig.kernels import compiled


def _bilinear_poly(coeffs, order, k):
    """sum_i c_i s^(order-i) with s = k (z-1)/(z+1), times (z+1)^order: coefficients in z,
    highest power first."""
    out = np.zeros(order + 1)
    for i, c in enumerate(coeffs):
        p = order - i                       # power of s
        term = np.array([c * k ** p])
        for _ in range(p):
            term = np.convolve(term, [1.0, -1.0])    # convolve keeps leading zeros
        for _ in range(order - p):
            term = np.convolve(term, [1.0, 1.0])
        out += term
    return out


def tustin(num, den, dt_s):
    """Bilinear discretisation of num(s)/den(s); returns (b, a) normalised to a[0] = 1."""
    num = np.atleast_1d(np.asarray(num, dtype=float))
    den = np.atleast_1d(np.asarray(den, dtype=float))
    if den[0] == 0.0:
        raise ValueError("leading denominator coefficient must be non-zero")
    if len(num) > len(den):
        raise ValueError("improper transfer function: numerator order above denominator")
    order = len(den) - 1
    num = np.concatenate((np.zeros(len(den) - len(num)), num))
    k = 2.0 / dt_s
    b = _bilinear_poly(num, order, k)
    a = _bilinear_poly(den, order, k)
    return b / a[0], a / a[0]


@compiled
def tustin_first_order(b1, b0, a1, a0, dt_s):
    """Bilinear transform of (b1*s + b0)/(a1*s + a0) in closed form: (nb0, nb1, na1), a0 = 1.

    With K = 2/dt: y[k] = nb0*u[k] + nb1*u[k-1] - na1*y[k-1].
    """
    k = 2.0 / dt_s
    d0 = a1 * k + a0
    return (b1 * k + b0) / d0, (b0 - b1 * k) / d0, (a0 - a1 * k) / d0


class FirstOrderSection:
    """(b1 s + b0)/(a1 s + a0), bilinear, with the coefficients given at every sample.

    Direct form I (last input and output kept), so the coefficients may change from one
    sample to the next. `peek` computes the output, `commit` stores the sample: between the
    two an integrator can be held against wind-up (`clamp_holding_integral`).
    """

    __slots__ = ("dt_s", "u", "y")

    def __init__(self, dt_s):
        self.dt_s = dt_s
        self.reset()

    def reset(self, u0=0.0, y0=0.0):
        self.u = u0
        self.y = y0

    def peek(self, u, b1, b0, a1, a0):
        return first_order_section(u, self.u, self.y, b1, b0, a1, a0, self.dt_s)

    def commit(self, u, y):
        self.u = u
        self.y = y

    def step(self, u, b1, b0, a1, a0):
        y = self.peek(u, b1, b0, a1, a0)
        self.commit(u, y)
        return y


@compiled
def first_order_section(u, u_last, y_last, b1, b0, a1, a0, dt_s):
    """FirstOrderSection's output for input u after (u_last, y_last): the compiled
    controllers' form of it."""
    nb0, nb1, na1 = tustin_first_order(b1, b0, a1, a0, dt_s)
    return nb0 * u + nb1 * u_last - na1 * y_last


@compiled
def first_order_df2t(b0, b1, a1, z, u):
    """One sample of a first-order DiscreteFilter (direct form II transposed) in state z:
    returns (output, next state)."""
    y = b0 * u + z
    return y, b1 * u - a1 * y


@compiled
def clamp_holding_integral(u, limit, i_new, i_old):
    """Clamp u to +-limit; while clamped, an integral moving further into the saturation is
    held at its old value (conditional integration). Returns (u, integral to keep)."""
    if u > limit or u < -limit:
        u = limit if u > 0.0 else -limit
        if (u > 0.0) == (i_new > i_old):
            i_new = i_old
    return u, i_new


class DiscreteFilter:
    """Direct form II transposed difference equation for (b, a) with a[0] = 1."""

    __slots__ = ("b", "a", "z", "order")

    def __init__(self, b, a):
        b = [float(v) for v in b]
        a = [float(v) for v in a]
        n = max(len(a), len(b))
        self.b = b + [0.0] * (n - len(b))
        self.a = a + [0.0] * (n - len(a))
        self.order = n - 1
        self.z = [0.0] * self.order

    @classmethod
    def from_continuous(cls, num, den, dt_s):
        return cls(*tustin(num, den, dt_s))

    def reset(self, u0=0.0):
        """Set the state to the steady state for a constant input u0."""
        b, a = self.b, self.a
        dc = sum(b) / sum(a) if sum(a) != 0.0 else 0.0
        y0 = dc * u0
        # steady-state DF2T state: z[i] = sum_{j>i} (b[j]*u0 - a[j]*y0)
        self.z = [sum(b[j] * u0 - a[j] * y0 for j in range(i + 1, self.order + 1))
                  for i in range(self.order)]

    def step(self, u):
        b, a, z = self.b, self.a, self.z
        if self.order == 1:
            y, z[0] = first_order_df2t(b[0], b[1], a[1], z[0], u)
            return y
        if self.order == 0:
            return b[0] * u
        y = b[0] * u + z[0]
        for i in range(self.order - 1):
            z[i] = b[i + 1] * u - a[i + 1] * y + z[i + 1]
        z[-1] = b[-1] * u - a[-1] * y
        return y


def first_order_lowpass(break_hz, dt_s):
    """1/(s/omega_b + 1)."""
    wb = 2.0 * math.pi * break_hz
    return DiscreteFilter.from_continuous([1.0], [1.0 / wb, 1.0], dt_s)


def second_order_lowpass(natural_hz, damping, dt_s):
    """1/(s^2/omega^2 + 2*delta*s/omega + 1)."""
    w = 2.0 * math.pi * natural_hz
    return DiscreteFilter.from_continuous([1.0], [1.0 / w**2, 2.0 * damping / w, 1.0], dt_s)


def lead_lag(zero_time_s, pole_time_s, dt_s, gain=1.0):
    """gain*(T_z*s + 1)/(T_p*s + 1)."""
    return DiscreteFilter.from_continuous([gain * zero_time_s, gain], [pole_time_s, 1.0], dt_s)


def pi_controller(kp, ki, dt_s):
    """kp + ki/s."""
    return DiscreteFilter.from_continuous([kp, ki], [1.0, 0.0], dt_s)


def filtered_derivative(cutoff_hz, dt_s):
    """s/(s/omega_c + 1): a derivative with a first-order roll-off (rack velocity)."""
    wc = 2.0 * math.pi * cutoff_hz
    return DiscreteFilter.from_continuous([1.0, 0.0], [1.0 / wc, 1.0], dt_s)
