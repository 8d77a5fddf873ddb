"""Signal measures on logged data: display units and the oscillation measure.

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

# SI field suffix -> (display suffix, factor, unit label)
DISPLAY_UNITS = {
    "_pa": ("_bar", 1e-5, "bar"),
    "_rad": ("_deg", 180.0 / math.pi, "deg"),
    "_m": ("_mm", 1e3, "mm"),
    "_rad_s": ("_deg_s", 180.0 / math.pi, "deg/s"),
    "_m_s": ("_mm_s", 1e3, "mm/s"),
    "_nm": ("_nm", 1.0, "Nm"),
    "_n": ("_n", 1.0, "N"),
    "_frac": ("_percent", 100.0, "%"),
    "_s": ("_us", 1e6, "us"),
}


def display_unit(field):
    """(factor, unit label) to show an SI field at the rig's edge units."""
    for suffix in sorted(DISPLAY_UNITS, key=len, reverse=True):
        if field.endswith(suffix):
            _, factor, unit = DISPLAY_UNITS[suffix]
            return factor, unit
    return 1.0, ""


def resolve_field(fields, name):
    """Find a field by SI name or by its display name (load_pressure_bar -> load_pressure_pa).
    Returns (field, factor, unit) or None."""
    if name in fields:
        return (name,) + display_unit(name)
    for si, (disp, factor, unit) in sorted(DISPLAY_UNITS.items(), key=lambda kv: -len(kv[0])):
        if name.endswith(disp):
            cand = name[: -len(disp)] + si
            if cand in fields:
                return cand, factor, unit
    return None


def oscillation_envelope(x, sample_rate_hz, highpass_hz=OSCILLATION_HIGHPASS_HZ,
                         window_s=OSCILLATION_WINDOW_S):
    """RMS of the high-passed signal over consecutive windows: (window start index, rms)."""
    x = np.asarray(x, dtype=float)
    sos = butter(4, highpass_hz, "highpass", fs=sample_rate_hz, output="sos")
    hp = sosfiltfilt(sos, x)
    n = max(1, int(round(window_s * sample_rate_hz)))
    starts = np.arange(0, len(hp) - n + 1, n)
    rms = np.array([math.sqrt(float(np.mean(hp[i:i + n] ** 2))) for i in starts])
    return starts, rms


def dominant_frequency(x, sample_rate_hz, highpass_hz=OSCILLATION_HIGHPASS_HZ):
    """Frequency of the largest spectral peak of the high-passed signal, Hz."""
    x = np.asarray(x, dtype=float)
    if len(x) < 16:
        return float("nan")
    sos = butter(4, highpass_hz, "highpass", fs=sample_rate_hz, output="sos")
    hp = sosfiltfilt(sos, x) * np.hanning(len(x))
    spec = np.abs(np.fft.rfft(hp))
    freqs = np.fft.rfftfreq(len(x), 1.0 / sample_rate_hz)
    return float(freqs[int(np.argmax(spec[1:])) + 1])


def load_pressure_oscillation(log):
    """Oscillation envelope of the logged load pressure: (t_s of each window, envelope in
    bar, mean |p_L| in bar over each window)."""
    sensors = log.topic("/rig/sensors")
    t = (np.array(sensors.times_ns, dtype=np.int64) - log.start_ns) * 1e-9
    p = np.array([row["load_pressure_pa"] for row in sensors.payloads]) * 1e-5
    rate = (len(t) - 1) / (t[-1] - t[0])
    starts, env = oscillation_envelope(p, rate)
    n = max(1, int(round(OSCILLATION_WINDOW_S * rate)))
    level = np.array([float(np.mean(np.abs(p[i:i + n]))) for i in starts])
    return t[starts], env, level
