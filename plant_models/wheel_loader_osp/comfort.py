"""Ride-comfort and oscillation measures for steering logs (serves `wheel_loader_osp`, and
any log whose signals it is given).

ISO 2631-1 frequency weighting W_d (horizontal, seated) from the standard's filter
definition (ISO 2631-1:1997 Annex A; ISO 8041 Table 3.1 parameters): band limiting by
second-order high- and low-pass (f1 = 0.4 Hz, f2 = 100 Hz, Q = 1/sqrt 2), and the
acceleration-velocity transition (f3 = f4 = 2 Hz, Q4 = 0.63):

    H(s) = Hh(s) Hl(s) Ht(s),   Hh = s^2 / (s^2 + w1/Q1 s + w1^2),
    Hl = w2^2 / (s^2 + w2/Q2 s + w2^2),   Ht = (1 + s/w3) / (1 + s/(Q4 w4) + s^2/w4^2).

It is applied to a sampled record by the bilinear transform with the sample rate of the
log. Weighted RMS (eq 10) over the record; the running RMS (eq 11) with tau = 1 s and its
maximum (MTVV); a damped-sine fit of an oscillation after a given time (frequency,
damping ratio).
"""
import math

import numpy as np
from scipy.optimize import curve_fit
from scipy.signal import bilinear, lfilter

WD = {"f1": 0.4, "q1": 1 / math.sqrt(2), "f2": 100.0, "q2": 1 / math.sqrt(2),
      "f3": 2.0, "f4": 2.0, "q4": 0.63}


def wd_continuous():
    """(num, den) of W_d as polynomials in s."""
    w1, w2 = 2 * math.pi * WD["f1"], 2 * math.pi * WD["f2"]
    w3, w4 = 2 * math.pi * WD["f3"], 2 * math.pi * WD["f4"]
    hh = ([1.0, 0.0, 0.0], [1.0, w1 / WD["q1"], w1 * w1])
    hl = ([w2 * w2], [1.0, w2 / WD["q2"], w2 * w2])
    ht = ([1.0 / w3, 1.0], [1.0 / (w4 * w4), 1.0 / (WD["q4"] * w4), 1.0])
    num = np.polymul(np.polymul(hh[0], hl[0]), ht[0])
    den = np.polymul(np.polymul(hh[1], hl[1]), ht[1])
    return num, den


def wd_discrete(sample_rate_hz):
    """(b, a) of W_d at a sample rate (bilinear). The low-pass band limit at 100 Hz needs
    the rate well above 200 Hz."""
    if sample_rate_hz <= 400.0:
        raise ValueError(f"{sample_rate_hz:g} Hz is too slow for W_d's 100 Hz band limit")
    num, den = wd_continuous()
    return bilinear(num, den, fs=sample_rate_hz)


def weighted(accel, sample_rate_hz):
    """The W_d-weighted acceleration a_w(t) of a record (m/s^2)."""
    b, a = wd_discrete(sample_rate_hz)
    return lfilter(b, a, np.asarray(accel, dtype=float))


def rms(x):
    """Eq 10 over the whole record."""
    x = np.asarray(x, dtype=float)
    return float(math.sqrt(np.mean(x * x))) if len(x) else float("nan")


def running_rms(x, sample_rate_hz, tau_s=1.0):
    """Eq 11: RMS over the preceding tau at every sample (the first tau averages what there
    is, over tau). Returns the array."""
    x = np.asarray(x, dtype=float)
    n = max(1, int(round(tau_s * sample_rate_hz)))
    c = np.concatenate(([0.0], np.cumsum(x * x)))
    idx = np.arange(1, len(x) + 1)
    lo = np.maximum(idx - n, 0)
    return np.sqrt((c[idx] - c[lo]) / n)


def comfort(accel, sample_rate_hz, tau_s=1.0):
    """{weighted RMS, MTVV (max running RMS), unweighted RMS} of a lateral acceleration."""
    aw = weighted(accel, sample_rate_hz)
    return {"weighted_rms_m_s2": rms(aw),
            "max_running_rms_m_s2": float(np.max(running_rms(aw, sample_rate_hz, tau_s))),
            "unweighted_rms_m_s2": rms(accel)}


def _damped_sine(t, amp, zeta, f, phase, offset):
    w = 2 * math.pi * f
    return amp * np.exp(-zeta * w * t) * np.cos(w * math.sqrt(max(1 - zeta * zeta, 1e-12)) * t
                                                  + phase) + offset


def frequency_guesses(tt, xm):
    """(f_lo, f_hi, [two first guesses of the frequency]) of a record xm (its mean removed)
    sampled at the times tt: the fit's bounds, 0.05 Hz to the record's Nyquist frequency,
    and the spectrum's peak with a Hann window (little leakage) and without one (a strongly
    damped oscillation is gone before the window's middle, and its unwindowed spectrum
    still peaks at the damped frequency), zero-padded eightfold (bins of 1/(8 T)), each
    kept just inside the bounds."""
    rate = (len(tt) - 1) / (tt[-1] - tt[0])
    f_lo, f_hi = 0.05, rate / 2
    n = 8 * len(xm)
    freqs = np.fft.rfftfreq(n, 1.0 / rate)
    guesses = []
    for window in (np.hanning(len(xm)), np.ones(len(xm))):
        spec = np.abs(np.fft.rfft(xm * window, n=n))
        f0 = float(freqs[1 + np.argmax(spec[1:])])          # the peak above 0 Hz
        guesses.append(min(max(f0, 1.01 * f_lo), 0.99 * f_hi))
    return f_lo, f_hi, guesses


def damped_sine_fit(t, x, t0, window_s):
    """Fit x(t) after t0 (for window_s) with A e^(-zeta w t) cos(w_d t + phi) + c. Returns
    {frequency_hz (of the oscillation, damped), damping_ratio, amplitude, rms_error} or
    raises ValueError if there is no oscillation to fit."""
    t = np.asarray(t, dtype=float)
    x = np.asarray(x, dtype=float)
    sel = (t >= t0) & (t <= t0 + window_s)
    tt, xx = t[sel] - t0, x[sel]
    if len(tt) < 20:
        raise ValueError("too few samples after the stop for a fit")
    xm = xx - np.mean(xx)
    if not np.any(xm):
        raise ValueError("the signal does not move after the stop")
    f_lo, f_hi, guesses = frequency_guesses(tt, xm)
    amp0 = float(np.max(np.abs(xm)))
    best = None
    for f0 in dict.fromkeys(guesses):
        for zeta0 in (0.05, 0.2, 0.5):
            for phase0 in (0.0, math.pi / 2, math.pi, -math.pi / 2):
                try:
                    p, _ = curve_fit(_damped_sine, tt, xx,
                                     p0=[amp0, zeta0, f0, phase0, np.mean(xx)],
                                     bounds=([0, 0, f_lo, -10, -np.inf],
                                             [np.inf, 0.99, f_hi, 10, np.inf]), maxfev=5000)
                except RuntimeError:
                    continue
                err = float(np.sqrt(np.mean((_damped_sine(tt, *p) - xx) ** 2)))
                if best is None or err < best[1]:
                    best = (p, err)
    if best is None:
        raise ValueError("no damped sine fits the record")
    p, err = best
    return {"frequency_hz": float(p[2] * math.sqrt(1 - p[1] ** 2)), "damping_ratio": float(p[1]),
            "amplitude": float(p[0]), "rms_error": err}


# --- the article's measures of a run (MEASURES in the package) -----------------------------
def _seat_comfort(log):
    from rig.studies.measures import sample_rate_hz, truth_series
    t, a = truth_series(log, "seat_lateral_acceleration_m_s2")
    return comfort(a, sample_rate_hz(t))


def weighted_lateral_rms_m_s2(log, result):
    return _seat_comfort(log)["weighted_rms_m_s2"]


def max_running_rms_m_s2(log, result):
    return _seat_comfort(log)["max_running_rms_m_s2"]
