"""Steering-wheel angle profiles the simulated driver follows: sine, ramp, step, table.

Pure functions of a time vector; angles in rad, rates in rad/s. A rate limit, where given,
is applied after the shape (the paper's "no faster than 150 deg/s").
"""
import math

import numpy as np


def rate_limited(theta, dt_s, max_rate_rad_s):
    """Sequential rate limiter: each sample moves at most max_rate*dt towards the shape."""
    if max_rate_rad_s is None or max_rate_rad_s <= 0.0:
        return np.asarray(theta, dtype=float)
    # over Python floats (a NumPy scalar's arithmetic costs several times theirs): the same
    # IEEE operations, the same values
    out = []
    step = max_rate_rad_s * dt_s
    prev = float(theta[0])
    for target in np.asarray(theta, dtype=float).tolist():
        d = target - prev
        if d > step:
            d = step
        elif d < -step:
            d = -step
        prev += d
        out.append(prev)
    return np.array(out)


def profile(kind, t_s, *, amplitude_rad=0.0, frequency_hz=0.0, rate_rad_s=0.0, final_rad=0.0,
            start_s=0.0, table_t_s=None, table_rad=None, frequency_end_hz=0.0, sweep_s=0.0):
    """Shape of the profile before any rate limit. A sweep is a linear chirp from
    frequency_hz to frequency_end_hz over sweep_s after start_s (its phase the integral of
    the frequency), then held at zero."""
    t = np.asarray(t_s, dtype=float)
    tau = np.maximum(t - start_s, 0.0)
    if kind == "sine":
        return amplitude_rad * np.sin(2.0 * math.pi * frequency_hz * tau)
    if kind == "sweep":
        if not sweep_s > 0.0:
            raise ValueError("a sweep needs its length, sweep_s > 0")
        phase = 2.0 * math.pi * (frequency_hz * tau
                                 + 0.5 * (frequency_end_hz - frequency_hz) / sweep_s * tau ** 2)
        return np.where(tau <= sweep_s, amplitude_rad * np.sin(phase), 0.0)
    if kind == "step":
        return np.where(t >= start_s, amplitude_rad, 0.0)
    if kind == "ramp":
        return np.sign(final_rad) * np.minimum(rate_rad_s * tau, abs(final_rad))
    if kind == "table":
        return np.interp(t, table_t_s, table_rad)
    raise ValueError(f"unknown profile kind {kind!r}")


def reference_trajectory(theta, dt_s):
    """(theta, omega) with omega the backward difference, so that the pair is consistent
    with a zero-order hold at the sample rate."""
    theta = np.asarray(theta, dtype=float)
    omega = np.empty_like(theta)
    omega[0] = 0.0
    omega[1:] = np.diff(theta) / dt_s
    return theta, omega


class ProfileDrivenPlant:
    """An article's plant as the rig's plant node drives it: `step(commands, k)` advances
    period k (the driver's reference repeated past its end) and returns the outputs with
    the period's logged reference value appended (the last name of the article's TRUTH).

    advance(commands, angle_ref, speed_ref, n_substeps=None) -> outputs array: the plant
    kernel's own step (a whole period of n_substeps_per_period, or n_substeps of it).
    advance_delayed(earlier commands, commands, n, angle_ref, speed_ref) -> outputs array,
    where the plant has it: a period whose first n substeps hold the earlier commands, in
    one call (else two calls of advance).
    """

    def __init__(self, advance, initial_outputs, angle_ref, speed_ref, logged_ref,
                 n_substeps_per_period, advance_delayed=None):
        self._advance = advance
        self._advance_delayed = advance_delayed
        self.n_substeps = n_substeps_per_period
        # Python floats, as the kernels take them (a list of NumPy scalars, as list() of an
        # array gives, is slower to make and to pass)
        self.theta = np.asarray(angle_ref, dtype=float).tolist()
        self.omega = np.asarray(speed_ref, dtype=float).tolist()
        self._logged = list(logged_ref)
        self.cycles = len(self.theta)
        self._out = list(initial_outputs) + [0.0]

    def outputs(self):
        return self._out

    def step(self, commands, k, split=None):
        """Period k; split = (earlier commands, n): its first n substeps still under the
        earlier commands (the bench's transport delay), the driver's reference held."""
        i = k % self.cycles
        theta, omega = self.theta[i], self.omega[i]
        if split is None or split[1] <= 0:
            out = self._advance(commands, theta, omega).tolist()
        elif self._advance_delayed is not None:
            out = self._advance_delayed(split[0], commands, split[1], theta, omega).tolist()
        else:
            self._advance(split[0], theta, omega, split[1])
            out = self._advance(commands, theta, omega, self.n_substeps - split[1]).tolist()
        out.append(self._logged[i])
        self._out = out
        return out
