"""Signal measures on logged data: the oscillation and step-response measures.

Oscillation measure (used for the paper's four cases): the load pressure is high-pass
filtered at 15 Hz (4th-order Butterworth, zero phase), which removes the manoeuvre itself
(a 1 Hz sine with rate-limit corners: its content above 15 Hz is below 0.1 bar here) and
keeps the pressure-loop/steering-loop oscillations the paper shows (tens of Hz); the RMS
over consecutive 0.1 s windows (five or more periods of any oscillation above 50 Hz) is
the oscillation envelope. A run oscillates where the envelope exceeds 1 bar: about 1 % of
the 100 bar peak pressure, several times the envelope of the stable cases.
"""
import math

import numpy as np
from scipy.signal import butter, sosfiltfilt

OSCILLATION_HIGHPASS_HZ = 15.0
OSCILLATION_WINDOW_S = 0.1
OSCILLATION_THRESHOLD_BAR = 1.0

# a step response that overshoots its step by more than this (or runs the other way by as
# much) is not one: a sine or a run that returns to where it started. Second-order loops
# with damping ratios down to 0.1 overshoot 73 %; 100 % leaves room for those.
MAX_STEP_SWING = 1.0


def highpass(x, sample_rate_hz, highpass_hz=OSCILLATION_HIGHPASS_HZ):
    """4th-order Butterworth high-pass, zero phase."""
    sos = butter(4, highpass_hz, "highpass", fs=sample_rate_hz, output="sos")
    return sosfiltfilt(sos, np.asarray(x, dtype=float))


def window_starts(length, sample_rate_hz, window_s=OSCILLATION_WINDOW_S):
    """(start indices, window length) of consecutive whole windows."""
    n = max(1, int(round(window_s * sample_rate_hz)))
    return np.arange(0, length - n + 1, n), n


def _window_rms(hp, starts, n):
    return np.array([math.sqrt(float(np.mean(hp[i:i + n] ** 2))) for i in starts])


def oscillation_envelope(x, sample_rate_hz, highpass_hz=OSCILLATION_HIGHPASS_HZ,
                         window_s=OSCILLATION_WINDOW_S):
    """RMS of the high-passed signal over consecutive windows: (window start index, rms)."""
    hp = highpass(x, sample_rate_hz, highpass_hz)
    starts, n = window_starts(len(hp), sample_rate_hz, window_s)
    return starts, _window_rms(hp, starts, n)


def dominant_frequency(x, sample_rate_hz, highpass_hz=OSCILLATION_HIGHPASS_HZ):
    """Frequency of the largest spectral peak of the high-passed signal, Hz."""
    if len(x) < 16:
        return float("nan")
    hp = highpass(x, sample_rate_hz, highpass_hz) * np.hanning(len(x))
    spec = np.abs(np.fft.rfft(hp))
    freqs = np.fft.rfftfreq(len(x), 1.0 / sample_rate_hz)
    return float(freqs[int(np.argmax(spec[1:])) + 1])


def load_pressure_oscillation(log, level_field="load_pressure_pa", level_factor=1e-5):
    """Oscillation envelope of the logged load pressure: (t_s of each window, envelope in
    bar, mean |level_field| * level_factor over each window: by default |p_L| in bar)."""
    from rig.logs.reader import series
    t, cols = series(log, "/rig/sensors", tuple(dict.fromkeys(("load_pressure_pa",
                                                               level_field))))
    p = cols["load_pressure_pa"] * 1e-5
    lv = np.abs(cols[level_field]) * level_factor
    rate = (len(t) - 1) / (t[-1] - t[0])
    starts, env = oscillation_envelope(p, rate)
    _, n = window_starts(len(p), rate)
    level = np.array([float(np.mean(lv[i:i + n])) for i in starts])
    return t[starts], env, level


def oscillation_events(t, x, sample_rate_hz, threshold, highpass_hz=OSCILLATION_HIGHPASS_HZ,
                       window_s=OSCILLATION_WINDOW_S):
    """Episodes where the oscillation envelope of x exceeds threshold: a list of dicts with
    onset and end time (s), peak envelope (RMS), amplitude (peak of the high-passed signal)
    and the dominant frequency within the episode."""
    t = np.asarray(t, dtype=float)
    x = np.asarray(x, dtype=float)
    hp = highpass(x, sample_rate_hz, highpass_hz)
    starts, n = window_starts(len(hp), sample_rate_hz, window_s)
    env = _window_rms(hp, starts, n)
    events = []
    above = env > threshold
    i = 0
    while i < len(above):
        if not above[i]:
            i += 1
            continue
        j = i
        while j + 1 < len(above) and above[j + 1]:
            j += 1
        a, b = starts[i], min(len(x), starts[j] + n)
        seg = x[a:b]
        events.append({"onset_s": float(t[a]), "end_s": float(t[b - 1]),
                       "envelope_rms": float(env[i:j + 1].max()),
                       "amplitude": float(np.abs(hp[a:b]).max()),
                       "frequency_hz": dominant_frequency(seg, sample_rate_hz, highpass_hz)
                       if len(seg) >= 16 else float("nan")})
        i = j + 1
    return events


def step_response(t, y, t_step=None):
    """Rise time (10-90 %), overshoot (% of the step) and 2 % settling time of y after a
    step at t_step (default: where y first leaves its initial value by 2 % of the step).
    Initial value: y at t_step; final value: mean of the last 10 % of the record."""
    t = np.asarray(t, dtype=float)
    y = np.asarray(y, dtype=float)
    if len(y) < 10:
        raise ValueError(f"{len(y)} samples are too few for step-response figures")
    if not np.isfinite(y).all():
        raise ValueError("the signal has undefined (null) samples")
    if t_step is not None and not t[0] <= t_step < t[int(0.9 * len(t))]:
        raise ValueError(f"step time {t_step:g} s is not inside the record before its last "
                         f"10 % ({t[0]:g} .. {t[int(0.9 * len(t))]:g} s)")
    final = float(np.mean(y[int(0.9 * len(y)):]))
    if t_step is None:
        idx = np.flatnonzero(np.abs(y - y[0]) > 0.02 * abs(final - y[0]))
        k0 = max(int(idx[0]) - 1, 0) if len(idx) else 0
    else:
        k0 = int(np.searchsorted(t, t_step))
    y0 = float(y[k0])
    step = final - y0
    if step == 0.0:
        raise ValueError("the signal does not step")
    rel = (y[k0:] - y0) / step
    if rel.max() > 1.0 + MAX_STEP_SWING or rel.min() < -MAX_STEP_SWING:
        raise ValueError(f"not a step response: after {t[k0]:g} s the signal swings "
                         f"{100 * max(rel.max() - 1.0, -rel.min()):.0f} % of its step "
                         f"({step:.4g}) beyond it (a step's overshoot or undershoot stays "
                         f"within {100 * MAX_STEP_SWING:.0f} %)")
    tt = t[k0:]
    i10 = np.flatnonzero(rel >= 0.1)
    i90 = np.flatnonzero(rel >= 0.9)
    rise = float(tt[i90[0]] - tt[i10[0]]) if len(i10) and len(i90) else None
    overshoot = float(max(0.0, rel.max() - 1.0) * 100.0)
    outside = np.flatnonzero(np.abs(rel - 1.0) > 0.02)
    settle = float(tt[outside[-1] + 1] - tt[0]) if len(outside) and outside[-1] + 1 < len(tt) \
        else (0.0 if not len(outside) else None)
    out = {"step_start_s": float(t[k0]), "initial": y0, "final": final,
           "rise_time_s": rise, "overshoot_percent": overshoot, "settling_time_s": settle}
    if rise is None:
        out["rise_time_reason"] = "the signal never crosses both 10 % and 90 % of the step"
    if settle is None:
        out["settling_time_reason"] = "the signal has not settled within 2 % by the record's end"
    return out


BRANCH_SMOOTH_S = 0.011     # the crossing signal's centred moving average: 11 ms, a few
#                             noise periods of a bench sensor, far below a manoeuvre's


def value_at_crossing(t, x, y, x0, branch, smooth_s=BRANCH_SMOOTH_S):
    """y where x passes x0 on one branch (rising: x going up through x0; falling: down),
    interpolated linearly between the two samples either side; the median over every such
    pass (a manoeuvre that passes x0 several times, a noisy x that jitters across it). x
    is smoothed first by a centred moving average of smooth_s. ValueError where x never
    passes x0 on that branch."""
    t, x, y = (np.asarray(a, dtype=float) for a in (t, x, y))
    if len(t) < 3:
        raise ValueError("fewer than three samples")
    n = max(1, int(round(smooth_s / ((t[-1] - t[0]) / (len(t) - 1))))) if t[-1] > t[0] else 1
    if n > 1:
        n += (n + 1) % 2                                # odd: centred
        pad = n // 2
        xs = np.convolve(np.pad(x, pad, mode="edge"), np.ones(n) / n, mode="valid")
    else:
        xs = x
    a, b = xs[:-1] - x0, xs[1:] - x0
    idx = np.nonzero((a < 0.0) & (b >= 0.0))[0] if branch == "rising" else \
        np.nonzero((a > 0.0) & (b <= 0.0))[0]
    if not len(idx):
        raise ValueError(f"never passes {x0:g} on its {branch} branch "
                         f"(range {float(xs.min()):.4g} .. {float(xs.max()):.4g})")
    w = -a[idx] / (b[idx] - a[idx])
    return float(np.median(y[idx] + w * (y[idx + 1] - y[idx])))
