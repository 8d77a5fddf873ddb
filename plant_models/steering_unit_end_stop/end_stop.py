"""Measures of the steering unit's end-stop oscillation (article steering_unit_end_stop).

The oscillation measure: the steering-wheel speed (the spool's, as the paper plots it)
high-passed at 2 Hz (4th-order Butterworth, zero phase: below the 4-6 Hz oscillation,
above the slow turning of a wheel that creeps at the stop), peak to peak over the last
second of a constant-torque hold. A swing of 1 rad/s peak to peak (about +-0.5 deg of
wheel angle at 5 Hz, a buzz a hand feels) or more is an oscillation; a free steering wheel
ringing on its centring spring after the torque step has decayed below a tenth of that by
then (the damping of plant.toml). The mean wheel speed over the same second says whether
the stop holds the wheel (end-stop feel) or the wheel keeps turning.

The mechanism (paper Sec. 5.2, Fig. 12-13) is found in the plant's own log, one cycle at a
time: the relative angle a reaches the bleed row's opening angle, A1314 opens, P2 and P2R
rise, the gear-set torque accelerates the sleeve, the sleeve's speed reverses, spool and
sleeve hit at the stop and move as one.
"""

import numpy as np

from rig.logs.reader import series
from rig.logs.signals import dominant_frequency, highpass
from rig.units import DEG

WHEEL_HIGHPASS_HZ = 2.0
WINDOW_S = 1.0
OSCILLATION_THRESHOLD_RAD_S = 1.0
HELD_SPEED_RAD_S = 0.1       # a wheel slower than 1 rpm at the stop is held


def wheel_oscillation(speed, sample_rate_hz, window_s=WINDOW_S):
    """(peak-to-peak of the high-passed speed, its dominant frequency, mean speed) over the
    last window_s."""
    speed = np.asarray(speed, dtype=float)
    n = int(round(window_s * sample_rate_hz))
    if len(speed) < 2 * n:
        raise ValueError(f"needs at least {2 * window_s:g} s of steering-wheel speed")
    hp = highpass(speed, sample_rate_hz, WHEEL_HIGHPASS_HZ)[-n:]
    freq = dominant_frequency(speed[-n:], sample_rate_hz, WHEEL_HIGHPASS_HZ)
    return float(np.ptp(hp)), freq, float(np.mean(speed[-n:]))


def hold_measures(log):
    """{amplitude_rad_s, frequency_hz, mean_speed_rad_s, oscillates, held} of a hold."""
    t, x = series(log, "/rig/sensors", ("steering_wheel_speed_rad_s",))
    rate = (len(t) - 1) / (t[-1] - t[0])
    amp, freq, mean = wheel_oscillation(x["steering_wheel_speed_rad_s"], rate)
    return {"amplitude_rad_s": amp, "frequency_hz": freq if amp >= OSCILLATION_THRESHOLD_RAD_S
            else None, "mean_speed_rad_s": mean,
            "oscillates": amp >= OSCILLATION_THRESHOLD_RAD_S,
            "held": abs(mean) < HELD_SPEED_RAD_S}


RAMP_WINDOW_S = 0.5     # 2-3 cycles of the 4-7 Hz oscillation, 0.5 Nm of a 1 Nm/s ramp


def ramp_band(t, speed, torque, window_s=RAMP_WINDOW_S):
    """The band along a torque ramp up and back down (the paper's sensitivity input): the
    steering-wheel speed high-passed at 2 Hz over the whole record, its peak to peak in
    windows of window_s every fifth of a window, each window placed at its mean |torque| and on the
    branch it lies on (up before the ramp's peak, down after). Returns {amplitude_rad_s:
    the largest window's peak to peak, onset_nm / end_nm: the |torque| of the first and
    last oscillating window on the way up, down_onset_nm / down_end_nm: the same on the way
    down, windows: [(time, |torque|, branch, peak to peak)]}; None where nothing
    oscillates."""
    t = np.asarray(t, dtype=float)
    speed = np.asarray(speed, dtype=float)
    mag = np.abs(np.asarray(torque, dtype=float))
    rate = (len(t) - 1) / (t[-1] - t[0])
    hp = highpass(speed, rate, WHEEL_HIGHPASS_HZ)
    n = int(round(window_s * rate))
    if len(t) < 4 * n:
        raise ValueError(f"needs at least {4 * window_s:g} s of a ramp")
    t_peak = t[int(np.argmax(mag))]
    windows = []
    for i in range(0, len(t) - n + 1, max(1, n // 5)):   # hop a fifth: 0.1 Nm on the ramp
        w = slice(i, i + n)
        mid = 0.5 * (t[i] + t[i + n - 1])
        windows.append((float(mid), float(mag[w].mean()), "up" if mid <= t_peak else "down",
                        float(np.ptp(hp[w]))))
    out = {"amplitude_rad_s": max(w[3] for w in windows), "windows": windows}
    for branch, first, last in (("up", "onset_nm", "end_nm"),
                                ("down", "down_onset_nm", "down_end_nm")):
        hit = [w[1] for w in windows if w[2] == branch and w[3] >= OSCILLATION_THRESHOLD_RAD_S]
        out[first] = hit[0] if hit else None
        out[last] = hit[-1] if hit else None
    return out


TRUTH_FIELDS = ("relative_angle_rad", "a1314_area_m2", "p2_pa", "p2r_pa", "gear_set_torque_nm",
                "sleeve_speed_rad_s", "stop_torque_nm", "spool_speed_rad_s")


RISE_PA = 0.25e5
RISE_NM = 0.25


def mechanism(log, open_deg=13.0, stop_deg=15.0, after_s=1.0):
    """The events of the first oscillation cycles after after_s, each cycle as a dict of
    event -> time (s), in the paper's order, found in /plant/truth (left end stop: a < 0).

    A cycle starts when |a| rises through open_deg: a_reaches_open (that crossing),
    a1314_opens (area > 0), p2_rises / p2r_rises (the pressure's first sample RISE_PA above
    its value at the crossing: a quarter of a bar, against the 20 bar the cycle reaches),
    gear_torque_rises (likewise, RISE_NM), sleeve_reverses (the
    sleeve's speed turns positive, against the turning direction), impact (the stop
    torque's first non-zero sample), as_one (the first sample after the impact where spool
    and sleeve speeds agree within 0.2 rad/s)."""
    t, x = series(log, "/plant/truth", TRUTH_FIELDS)
    a = -x["relative_angle_rad"] / DEG             # left stop: |a| = -a
    ups = np.flatnonzero((a[1:] >= open_deg) & (a[:-1] < open_deg)) + 1
    ups = ups[t[ups] > after_s]
    cycles = []
    for i0, i1 in zip(ups, list(ups[1:]) + [len(t)]):
        seg = slice(i0, i1)

        def first(cond, start=i0, i0=i0):
            idx = np.flatnonzero(cond[start - i0:])
            return float(t[start + idx[0]]) if len(idx) else None

        ev = {"a_reaches_open": float(t[i0])}
        ev["a1314_opens"] = first(x["a1314_area_m2"][seg] > 0.0)
        ev["p2_rises"] = first(x["p2_pa"][seg] > x["p2_pa"][i0] + RISE_PA)
        ev["p2r_rises"] = first(x["p2r_pa"][seg] > x["p2r_pa"][i0] + RISE_PA)
        ev["gear_torque_rises"] = first(x["gear_set_torque_nm"][seg] >
                                        x["gear_set_torque_nm"][i0] + RISE_NM)
        ev["sleeve_reverses"] = first(x["sleeve_speed_rad_s"][seg] > 0.0)
        ev["impact"] = first(np.abs(x["stop_torque_nm"][seg]) > 0.0)
        if ev["impact"] is not None:
            k = int(np.searchsorted(t, ev["impact"]))
            same = np.abs(x["spool_speed_rad_s"][seg] - x["sleeve_speed_rad_s"][seg]) < 0.2
            ev["as_one"] = first(same, start=k + 1) if k + 1 < i1 else None
        else:
            ev["as_one"] = None
        cycles.append(ev)
    return cycles


PAPER_ORDER = ("a_reaches_open", "a1314_opens", "p2_rises", "p2r_rises", "gear_torque_rises",
               "sleeve_reverses", "impact", "as_one")


def in_paper_order(ev):
    """True when every event happened, in PAPER_ORDER (P2 and P2R, and the gear-set torque
    that follows P2R, may share a sample)."""
    times = [ev[k] for k in PAPER_ORDER]
    return all(v is not None for v in times) and all(a <= b for a, b in zip(times, times[1:]))


# --- the article's measures of a run (MEASURES in the package) -----------------------------
def wheel_oscillation_rad_s(log, result):
    return hold_measures(log)["amplitude_rad_s"]


def wheel_oscillation_hz(log, result):
    return hold_measures(log)["frequency_hz"]


def wheel_mean_speed_rad_s(log, result):
    return hold_measures(log)["mean_speed_rad_s"]
