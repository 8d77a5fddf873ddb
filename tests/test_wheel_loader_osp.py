"""Article wheel_loader_osp: comfort measures against ISO 2631-1 and analytic results, the
damping filter against python-control, the plant's parts against hand calculations, and
replays for the paper's headline figures (oscillation band, damping, static gain)."""
import math

import control
import numpy as np
import pytest

from rig.config import RigSetup, parse_overrides
from tests.conftest import ROOT

ARTICLE = ROOT / "config" / "wheel_loader_osp"
QUARTER = ARTICLE / "scenarios" / "quarter_turn_stop.toml"
SLIP = ARTICLE / "scenarios" / "slip_test.toml"

# ISO 2631-1:1997 Table 3, W_d weighting factors (x 1000) at the one-third-octave centres;
# and 0.1261 at 100 rad/s (15.915 Hz), a vendor's published value of the same weighting
ISO_WD = {0.5: 853, 0.63: 944, 0.8: 992, 1.0: 1011, 1.25: 1008, 1.6: 968, 2.0: 890,
          2.5: 776, 3.15: 642, 4.0: 512, 5.0: 409, 6.3: 323, 8.0: 253, 10.0: 202,
          12.5: 161, 16.0: 125, 20.0: 100, 31.5: 63.2}


def setup_for(scenario=QUARTER, *sets):
    return RigSetup(ARTICLE / "bench.toml", scenario, parse_overrides(list(sets)))


# --- ISO 2631-1 measures ----------------------------------------------------------------------
def test_wd_weighting_matches_the_standards_table():
    from scipy.signal import freqs

    from rig_plant_models.wheel_loader_osp.comfort import wd_continuous
    num, den = wd_continuous()
    f = np.array(list(ISO_WD))
    _, h = freqs(num, den, worN=2 * np.pi * f)
    table = np.array(list(ISO_WD.values())) / 1000.0
    assert np.allclose(np.abs(h), table, rtol=0.006)       # the table rounds to 3 digits
    # the band limit above the table: at f2 = 100 Hz the second-order Butterworth low-pass
    # (Q2 = 1/sqrt 2) is 3 dB down, times the high-pass (~1 there) and the transition
    # (1 + s/w3)/(1 + s/(Q4 w4) + s^2/w4^2), the standard's formulas evaluated here
    w = 2j * np.pi * 100.0
    w1, w3, w4 = 2 * np.pi * 0.4, 2 * np.pi * 2.0, 2 * np.pi * 2.0
    hh = w ** 2 / (w ** 2 + w1 * math.sqrt(2) * w + w1 ** 2)
    ht = (1 + w / w3) / (1 + w / (0.63 * w4) + w ** 2 / w4 ** 2)
    _, h100 = freqs(num, den, worN=[2 * np.pi * 100.0])
    assert abs(h100[0]) == pytest.approx(abs(hh * ht) / math.sqrt(2), rel=1e-9)


def test_wd_discrete_filter_weights_sines_as_the_table_says():
    """Filter sines at the loop's 500 Hz through the discrete weighting and read the gain
    from the RMS of the settled output."""
    from rig_plant_models.wheel_loader_osp.comfort import rms, weighted
    fs = 500.0
    t = np.arange(int(40 * fs)) / fs
    for f, w in ISO_WD.items():
        if f > 20.0:
            continue                       # bilinear warping grows towards the 100 Hz band limit
        y = weighted(np.sin(2 * np.pi * f * t), fs)
        gain = rms(y[len(y) // 2:]) * math.sqrt(2)
        assert gain == pytest.approx(w / 1000.0, rel=0.01), f


def test_rms_and_running_rms_of_a_sine_are_amplitude_over_root_two():
    from rig_plant_models.wheel_loader_osp.comfort import rms, running_rms
    fs, f, a = 500.0, 3.0, 2.0
    t = np.arange(int(10 * fs)) / fs
    x = a * np.sin(2 * np.pi * f * t)
    assert rms(x) == pytest.approx(a / math.sqrt(2), rel=1e-3)
    rr = running_rms(x, fs, 1.0)
    assert np.allclose(rr[int(fs):], a / math.sqrt(2), rtol=2e-3)   # whole periods in 1 s
    # a single 0.5 s burst: the running RMS peaks at sqrt(0.5) of the burst's RMS
    burst = np.where((t > 2) & (t <= 2.5), x, 0.0)
    assert running_rms(burst, fs).max() == pytest.approx(a / math.sqrt(2) * math.sqrt(0.5),
                                                         rel=0.01)


def test_damped_sine_fit_recovers_frequency_and_damping():
    from rig_plant_models.wheel_loader_osp.comfort import damped_sine_fit
    fs = 500.0
    t = np.arange(int(6 * fs)) / fs
    f, zeta = 3.2, 0.08
    wn = 2 * np.pi * f / math.sqrt(1 - zeta ** 2)
    x = 5.0 + np.where(t > 1.0, 40.0 * np.exp(-zeta * wn * (t - 1.0))
                       * np.cos(2 * np.pi * f * (t - 1.0) + 0.4), 0.0)
    x += np.random.default_rng(3).normal(0, 0.2, len(t))
    r = damped_sine_fit(t, x, 1.0, 3.0)
    assert r["frequency_hz"] == pytest.approx(f, rel=0.01)
    assert r["damping_ratio"] == pytest.approx(zeta, rel=0.05)


# --- the damping controller --------------------------------------------------------------------
@pytest.mark.parametrize("form", ["eq9", "highpass", "bandpass"])
def test_gradient_filter_matches_its_continuous_form(form):
    from rig_controllers.wheel_loader_osp.active_damping import gradient_filter
    k, fb, dt = 5e-11, 3.0, 0.002
    w = 2 * np.pi * fb
    cont = {"eq9": control.tf([k * w, 0], [1, w]),
            "highpass": control.tf([k, 0], [1 / w, 1]),
            "bandpass": control.tf([k, 0], [1 / w ** 2, 2 / w, 1])}[form]
    disc = control.c2d(cont, dt, method="tustin")
    filt = gradient_filter(form, k, fb, dt)
    # impulse response of our difference equation against python-control's discretisation
    u = np.zeros(400)
    u[0] = 1.0
    ours = np.array([filt.step(v) for v in u])
    _, ref = control.forced_response(disc, T=np.arange(400) * dt, U=u)
    # python-control discretises through state space, which carries 3e-8 (first order) to
    # 1e-4 (second order, the tail) relative rounding here; the transform is the same
    assert np.allclose(ours, ref, rtol=1e-3, atol=1e-4 * np.abs(ref).max())
    # the coefficients against the transform in exact rational arithmetic
    num, den = {"eq9": ([k * w, 0.0], [1.0, w]), "highpass": ([k, 0.0], [1 / w, 1.0]),
                "bandpass": ([k, 0.0], [1 / w ** 2, 2 / w, 1.0])}[form]
    b_exact, a_exact = exact_bilinear(num, den, dt)
    assert np.allclose(filt.b[:len(b_exact)], b_exact, rtol=1e-12, atol=0)
    assert np.allclose(filt.a[:len(a_exact)], a_exact, rtol=1e-12, atol=1e-15)
    # and its frequency response near the continuous one well below Nyquist
    for f in (0.5, 3.0, 10.0):
        z = np.exp(2j * np.pi * f * dt)
        hd = np.polyval(filt.b[::-1], 1 / z) / np.polyval(filt.a[::-1], 1 / z)
        hc = cont(2j * np.pi * f)
        assert abs(hd) == pytest.approx(abs(hc), rel=0.02, abs=0)


def exact_bilinear(num, den, dt):
    """num(s)/den(s) with s = (2/dt)(z-1)/(z+1), in fractions.Fraction: (b, a), a[0] = 1."""
    from fractions import Fraction
    n = len(den) - 1
    k = Fraction(2) / Fraction(dt)
    num = [0.0] * (len(den) - len(num)) + list(num)

    def mul(p, q):
        out = [Fraction(0)] * (len(p) + len(q) - 1)
        for i, x in enumerate(p):
            for j, y in enumerate(q):
                out[i + j] += x * y
        return out

    def poly(c):
        out = [Fraction(0)] * (n + 1)
        for i, ci in enumerate(c):
            p = n - i
            term = [Fraction(ci) * k ** p]
            for _ in range(p):
                term = mul(term, [Fraction(1), Fraction(-1)])
            for _ in range(n - p):
                term = mul(term, [Fraction(1), Fraction(1)])
            out = [x + y for x, y in zip(out, term)]
        return out
    b, a = poly(num), poly(den)
    return [float(x / a[0]) for x in b], [float(x / a[0]) for x in a]


def test_damping_controller_has_no_static_gain_and_bleeds_the_rising_side():
    from rig_controllers.wheel_loader_osp.active_damping import ActiveDampingController
    c = ActiveDampingController(enabled=True, form="eq9", gain_m3_per_pa=1e-12, break_hz=3.0,
                                rated_flow_m3_s=3.3e-4, dt_s=0.002)
    m = {"right_cylinder_pressure_pa": 50e5, "left_cylinder_pressure_pa": 10e5}
    assert c.step(m) == (0.0,)                      # starts from the present pressure
    m["right_cylinder_pressure_pa"] = 60e5          # dp rises: bleed the right side (u < 0)
    u1 = c.step(m)[0]
    assert u1 < 0
    for _ in range(2000):                           # held: the command decays to nothing
        u = c.step(m)[0]
    assert abs(u) < 1e-6 * abs(u1)
    off = ActiveDampingController(enabled=False, form="eq9", gain_m3_per_pa=1e-12,
                                  break_hz=3.0, rated_flow_m3_s=3.3e-4, dt_s=0.002)
    assert off.step(m) == (0.0,) and off.step({**m, "right_cylinder_pressure_pa": 90e5}) == (0.0,)


def test_table1_presets_are_the_papers_settings_in_either_reading_of_k():
    """settings() is (the derivative gain of eq 9 in m^3/Pa, omega in Hz). Read as the gain
    above the break (the default), Table 1's K is K*omega of eq 9: the derivative gain is
    K/omega; read as the derivative gain it is K itself."""
    from rig_controllers.wheel_loader_osp import settings
    s = setup_for(QUARTER, 'damping.preset="test14"')
    assert s.bench.damping.gain_reading == "above_break"
    assert settings(s.bench) == (7.5e-11 / (2 * math.pi * 5.0), 5.0)
    s = setup_for(QUARTER, 'damping.preset="test14"', 'damping.gain_reading="derivative"')
    assert settings(s.bench) == (7.5e-11, 5.0)
    s = setup_for(QUARTER, 'damping.preset="none"', "damping.gain_m3_per_pa=1e-12",
                  "damping.break_hz=2.0")
    assert settings(s.bench) == (1e-12, 2.0)
    s = setup_for(QUARTER, "damping.gain_m3_per_s_pa=3e-11", "damping.break_hz=2.0")
    assert settings(s.bench) == (3e-11 / (2 * math.pi * 2.0), 2.0)
    # the filter's gain far above the break is the gain above the break
    from rig_controllers.wheel_loader_osp.active_damping import gradient_filter
    k, f = settings(s.bench)
    filt = gradient_filter("eq9", k, f, 0.002)
    w = 2 * math.pi * 100.0
    z = complex(math.cos(w * 0.002), math.sin(w * 0.002))
    # H(z) = sum b_k z^-k / sum a_k z^-k; at 100 Hz, 33 times the break: |H| = K w / |jw +
    # omega_b| within 0.05 %, and Tustin's warping at a fifth of Nyquist moves it < 0.1 %
    h = np.polyval(filt.b, z) / np.polyval(filt.a, z)
    assert abs(h) == pytest.approx(3e-11, rel=0.005, abs=0)


def test_a_gain_in_both_readings_at_once_is_refused(tmp_path, capsys):
    from rig.cli import main
    argv = ["replay", str(QUARTER), "--out", str(tmp_path / "x.mcap"), "--set",
            "damping.gain_m3_per_pa=1e-12", "--set", "damping.gain_m3_per_s_pa=3e-11"]
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "not both" in err[0], err


# --- plant parts -----------------------------------------------------------------------------
def test_cylinder_lever_is_the_derivative_of_its_length():
    from rig_plant_models.wheel_loader_osp.loader import cylinder_kinematics
    a, b, g0 = 0.6, 0.8, math.radians(80)
    for alpha in np.radians([-40, -10, 0, 15, 40]):
        length, lever = cylinder_kinematics(alpha, a, b, g0)
        h = 1e-6
        num = (cylinder_kinematics(alpha + h, a, b, g0)[0]
               - cylinder_kinematics(alpha - h, a, b, g0)[0]) / (2 * h)
        assert lever == pytest.approx(num, rel=1e-6)
        assert length == pytest.approx(math.dist((a, 0), (b * math.cos(g0 + alpha),
                                                           b * math.sin(g0 + alpha))), rel=1e-12)


def test_tyre_hysteresis_follows_the_four_steps_of_fig_11():
    from rig_plant_models.wheel_loader_osp.loader import tyre_hysteresis
    k, slide = 2e6, 45e3
    z, torques = 0.0, []
    path = [1e-4] * 400 + [-1e-4] * 800            # right 2.3 deg, then left 4.6 deg
    for d in path:
        z, tau = tyre_hysteresis(z, d, k, slide)
        torques.append(tau)
    torques = np.array(torques)
    z_slide = slide / k                            # 1.29 deg of elastic deflection
    n1 = int(round(z_slide / 1e-4))
    assert np.allclose(torques[:n1 - 1], k * 1e-4 * np.arange(1, n1))     # 1: elastic
    assert np.all(torques[n1:400] == slide)                                # 2: sliding
    n3 = 400 + int(round(2 * z_slide / 1e-4))
    assert np.allclose(np.diff(torques[401:n3 - 1]), -k * 1e-4)            # 3: relieved, reversed
    assert np.all(torques[n3 + 1:] == -slide)                              # 4: sliding left


def test_hydraulic_natural_frequency_of_the_locked_cylinder():
    """The oscillation after a stop is the locked cylinder's oil springs (beta A^2 (1/V_R +
    1/V_L)) through the lever, plus the tyres' elastic stiffness, on the articulated mass:
    compare the replay's undamped frequency with that estimate (the damping ratio is small,
    so damped and natural frequencies agree to within it)."""
    from rig_plant_models.wheel_loader_osp.comfort import damped_sine_fit
    for load in ("empty", "loaded"):
        s = setup_for(QUARTER, f"plant.vehicle.load_case={load}", "damping.enabled=false")
        t, c = replay_columns(s)
        p = s.plant
        from rig_plant_models.wheel_loader_osp.loader import cylinder_kinematics
        alpha = c["articulation_angle_rad"][-1]
        length, lever = cylinder_kinematics(alpha, p.cylinder.lever_front_m,
                                            p.cylinder.lever_rear_m,
                                            math.radians(p.cylinder.angle_at_centre_deg))
        xc = c["cylinder_position_m"][-1]
        a, v0 = p.cylinder.area_m2, p.cylinder.chamber_volume_at_centre_m3
        k_oil = p.fluid.bulk_modulus_pa * a * a * (1 / (v0 + a * xc) + 1 / (v0 - a * xc))
        case = getattr(p.vehicle, load)
        k = k_oil * lever ** 2 + case.tyre_stiffness_nm_per_rad
        f_est = math.sqrt(k / case.articulation_inertia_kgm2) / (2 * math.pi)
        dp = c["right_cylinder_pressure_pa"] - c["left_cylinder_pressure_pa"]
        fit = damped_sine_fit(t, dp, 0.5 + 0.2727 + 0.05, 3.0)
        assert fit["frequency_hz"] == pytest.approx(f_est, rel=0.1), load


def replay_columns(setup, tmp=None):
    import tempfile
    from pathlib import Path

    from rig.logs.reader import read_log
    from rig.sim.replay import replay
    with tempfile.TemporaryDirectory() as d:
        out = Path(d) / "r.mcap"
        replay(setup, out)
        log = read_log(out)
    tr = log.topic("/plant/truth")
    t = (np.array(tr.times_ns) - log.start_ns) * 1e-9
    return t, {f: np.array([p[f] for p in tr.payloads]) for f in tr.fields}


# --- the paper's figures ---------------------------------------------------------------------
@pytest.fixture(scope="module")
def quarter_turns():
    out = {}
    for load in ("empty", "loaded"):
        for damping in ("off", "test3", "low_gain"):
            sets = [f"plant.vehicle.load_case={load}"]
            if damping == "off":
                sets.append("damping.enabled=false")
            elif damping == "test3":
                sets += ["damping.enabled=true", 'damping.preset="test3"']
            else:
                sets += ["damping.enabled=true", "damping.gain_m3_per_pa=1e-12"]
            out[load, damping] = replay_columns(setup_for(QUARTER, *sets))
    return out


def test_undamped_oscillation_after_the_stop_lies_in_the_papers_band(quarter_turns):
    from rig_plant_models.wheel_loader_osp.comfort import damped_sine_fit
    f = {}
    for load in ("empty", "loaded"):
        t, c = quarter_turns[load, "off"]
        dp = c["right_cylinder_pressure_pa"] - c["left_cylinder_pressure_pa"]
        f[load] = damped_sine_fit(t, dp, 0.5 + 0.2727 + 0.05, 3.0)["frequency_hz"]
    assert 2.5 <= f["loaded"] < f["empty"] <= 4.0, f


def test_damping_lowers_the_weighted_lateral_acceleration(quarter_turns):
    from rig_plant_models.wheel_loader_osp.comfort import comfort
    for load in ("empty", "loaded"):
        base = comfort(quarter_turns[load, "off"][1]["seat_lateral_acceleration_m_s2"], 500.0)
        for damping in ("test3", "low_gain"):
            c = comfort(quarter_turns[load, damping][1]["seat_lateral_acceleration_m_s2"], 500.0)
            assert c["weighted_rms_m_s2"] < 0.7 * base["weighted_rms_m_s2"], (load, damping)
            assert c["max_running_rms_m_s2"] < base["max_running_rms_m_s2"]


def test_static_gain_kept_at_low_gain_and_what_table1_gains_cost():
    """Slip test, loaded: the articulation after the first full turn with damping against
    without. The low gain keeps it within 0.5 deg, and so does the paper's test-3 gain read
    as the gain above the break (the default reading); read as the derivative gain (m^3/Pa)
    it bleeds the steering flow while the load pressure ramps: recorded, not hidden."""
    angle = {}
    for name, sets in (("off", ["damping.enabled=false"]),
                       ("low_gain", ["damping.enabled=true", "damping.gain_m3_per_pa=1e-12"]),
                       ("test3_above_break", ["damping.enabled=true", 'damping.preset="test3"']),
                       ("test3", ["damping.enabled=true", 'damping.preset="test3"',
                                  'damping.gain_reading="derivative"'])):
        s = setup_for(SLIP, "plant.vehicle.load_case=loaded", *sets)
        t, c = replay_columns(s)
        i = int(np.searchsorted(t, 0.5 + 2.0 + 4.0)) - 1      # end of the pause
        angle[name] = math.degrees(c["articulation_angle_rad"][i])
    assert angle["off"] > 5.0                                # one turn steers ~11 deg
    assert abs(angle["low_gain"] - angle["off"]) < 0.5
    assert abs(angle["test3_above_break"] - angle["off"]) < 0.5
    assert angle["test3"] < 0.5 * angle["off"]               # the cost of the other reading


def test_a_replay_of_every_scenario_is_a_valid_log_read_by_inspect(tmp_path, capsys):
    import json

    from rig.cli import main
    for sc in sorted((ARTICLE / "scenarios").glob("*.toml")):
        out = tmp_path / f"{sc.stem}.mcap"
        assert main(["replay", str(sc), "--out", str(out), "--no-progress",
                     "--set", "scenario.duration_s=1.0"]) == 0
        capsys.readouterr()
        assert main(["inspect", str(out), "--json"]) == 0
        s = json.loads(capsys.readouterr().out)
        assert s["finished"] and s["run"]["article"] == "wheel_loader_osp"
        assert s["rx_frames_by_id"] == {"0x050": 500, "0x120": 500, "0x121": 500,
                                        "0x122": 500}          # the safety frame too
        assert s["fault_events"] == {}


def test_faults_and_bad_input_behave_as_for_the_first_article(tmp_path, capsys):
    from rig.cli import main
    from rig.logs.reader import read_log
    from rig.sim.replay import replay
    # a sensor frame lost: timeout, safe, the EHi at null
    drop = lambda fid, data, t: None if fid == 0x121 and t >= 0.5 else data  # noqa: E731
    s = setup_for(QUARTER, "scenario.duration_s=1.0", "damping.enabled=true")
    r = replay(s, tmp_path / "f.mcap", tamper=drop)
    assert r.final_state == "safe"
    log = read_log(tmp_path / "f.mcap")
    states = [e["detail"] for e in log.topic("/rig/events").payloads if e["kind"] == "state"]
    assert states[-1] == "safe: sensor_timeout id=0x121"
    cmds = log.topic("/rig/commands").payloads
    assert all(p["ehi_valve_frac"] == 0.0 for p in cmds if p["rig_state"] == 3)
    # bad input: one line, exit 2
    for sets, needle in ((["scenario.profile.segments=[[0.5, 900.0]]"], "rpm"),
                         (['damping.preset="test99"'], "preset"),
                         (["plant.vehicle.load_case=heavy"], "load_case"),
                         (["damping.break_hz=300"], "Nyquist")):
        argv = ["replay", str(QUARTER), "--out", str(tmp_path / "x.mcap")]
        for x in sets:
            argv += ["--set", x]
        assert main(argv) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and needle in err[0], err


@pytest.mark.parametrize("form", ["allpass", "lowpass", "notch"])
def test_the_damping_filter_refuses_a_form_it_does_not_know(form):
    """Forms that sort before, between and after the known ones (eq9 < highpass < bandpass
    is not their order; each is compared by name)."""
    from rig_controllers.wheel_loader_osp.active_damping import gradient_filter
    with pytest.raises(ValueError, match=f"unknown filter form '{form}'"):
        gradient_filter(form, 5e-11, 3.0, 0.002)


@pytest.mark.parametrize("enabled", [True, False])
def test_the_damping_controller_logs_dp_q_and_u_and_starts_without_a_kick(enabled):
    """Internals [dp, q, u] in that order, zero before the first step; the first step after
    a start or a reset begins the filter at the present dp (q = 0: no kick from the holding
    pressure); a step in dp after that gives the filter's first coefficient times it; the
    status mode is 1 with damping on and 0 with it off; off, the command is 0 and the
    internals still computed."""
    from rig_controllers.wheel_loader_osp.active_damping import (
        ActiveDampingController,
        gradient_filter,
    )
    k, fb, dt, rated = 5e-11, 3.0, 0.002, 3.3e-4
    c = ActiveDampingController(enabled=enabled, form="eq9", gain_m3_per_pa=k, break_hz=fb,
                                rated_flow_m3_s=rated, dt_s=dt)
    assert c.mode_code == (1 if enabled else 0)
    assert c.internals == [0.0, 0.0, 0.0]
    b0 = gradient_filter("eq9", k, fb, dt).b[0]
    for start in (0, 1):                     # a fresh controller, then after a reset
        dp0 = 40e5 + 10e5 * start
        m = {"right_cylinder_pressure_pa": 60e5 + dp0, "left_cylinder_pressure_pa": 60e5}
        assert c.step(m) == (0.0,)
        assert c.internals == [dp0, pytest.approx(0.0, abs=1e-25), 0.0]
        m["right_cylinder_pressure_pa"] += 1e5
        (u,) = c.step(m)
        q = b0 * 1e5
        assert c.internals == pytest.approx([dp0 + 1e5, q, -q / rated if enabled else 0.0],
                                            rel=1e-9, abs=0)
        assert u == c.internals[2]
        c.reset()


def test_the_damping_controller_s_settings_are_keyword_only():
    """Six numbers and flags of which any two swapped (a gain for a break frequency) would
    still run: a positional call is refused."""
    from rig_controllers.wheel_loader_osp.active_damping import ActiveDampingController
    with pytest.raises(TypeError):
        ActiveDampingController(True, "eq9", 5e-11, 3.0, 3.3e-4, 0.002)


def test_the_static_gain_is_the_slow_turn_s_slope_under_the_cut_off_and_within_the_osp_s(tmp_path):
    """The `static_gain` measure on the loaded slow turn: the least-squares slope of the
    articulation against the wheel angle while the wheel turns and before the pump first
    reaches 90 % of its cut-off (evaluated here from the log's sensor records), below the
    OSP's displacement over the cylinders' lever D / (A dL/dalpha), which no leakage or
    compression can exceed; `articulation_retained_percent` of the quarter turn is its
    last articulation over its largest."""
    from rig.logs.reader import read_log
    from rig.sim.replay import replay
    from rig.studies.measures import compute
    from tests.conftest import make_setup
    article = ROOT / "config" / "wheel_loader_osp"
    setup = make_setup(article / "scenarios" / "slow_turn.toml", bench=article / "bench.toml",
                       **{"plant.vehicle.load_case": "loaded"})
    result = replay(setup, tmp_path / "slow.mcap")
    log = read_log(tmp_path / "slow.mcap")
    got = compute(["static_gain"], log, result, setup)["static_gain"]
    sens = log.channels["/rig/sensors"]
    t = (np.array(sens.times_ns) - sens.times_ns[0]) * 1e-9
    wheel = np.array([p["steering_wheel_angle_rad"] for p in sens.payloads])
    art = np.array([p["articulation_angle_rad"] for p in sens.payloads])
    pump = np.array([p["pump_pressure_pa"] for p in sens.payloads])
    crossed = np.nonzero(pump >= 0.9 * setup.plant.pump.max_pressure_pa)[0]
    end = crossed[0] if len(crossed) else len(t)
    use = (np.abs(np.gradient(wheel, t)) > 1e-3) & (np.arange(len(t)) < end)
    assert use.sum() > 500 and pump[use].max() < 0.9 * setup.plant.pump.max_pressure_pa
    slope = np.polyfit(wheel[use], art[use], 1)[0]
    assert got == pytest.approx(slope, rel=1e-9)
    c = setup.plant.cylinder
    g = c.angle_at_centre_deg * math.pi / 180
    length = math.sqrt(c.lever_front_m ** 2 + c.lever_rear_m ** 2
                       - 2 * c.lever_front_m * c.lever_rear_m * math.cos(g))
    lever = c.lever_front_m * c.lever_rear_m * math.sin(g) / length
    ideal = setup.plant.osp.displacement_m3_per_rev / (2 * math.pi) / (c.area_m2 * lever)
    assert 0.3 * ideal < got < ideal
    setup = make_setup(article / "scenarios" / "quarter_turn_stop.toml",
                       bench=article / "bench.toml", **{"plant.vehicle.load_case": "loaded"})
    result = replay(setup, tmp_path / "qt.mcap")
    log = read_log(tmp_path / "qt.mcap")
    art = np.array([p["articulation_angle_rad"] for p in log.channels["/rig/sensors"].payloads])
    kept = compute(["articulation_retained_percent"], log, result,
                   setup)["articulation_retained_percent"]
    assert kept == pytest.approx(100 * art[-1] / art.max(), rel=1e-12) and 0 < kept < 100


def test_the_loader_s_oil_wall_and_viscosity_come_from_its_oil_section():
    """The wall modulus in series with eq 7's oil at 100 bar gives back [fluid]'s effective
    modulus; the gear set's leakage, given at 40 deg C, divides by the viscosity ratio of
    Walther's line (twice as thin, twice the leakage); a grade that thickens as it warms,
    and a stated modulus stiffer than the oil itself, are refused in one line."""
    from rig.errors import RigInputError
    from rig_plant_models.hydraulics import effective_bulk_modulus, walther_viscosity_m2_s
    from rig_plant_models.wheel_loader_osp import WORKING_PRESSURE_PA, parameters
    from tests.conftest import make_setup
    article = ROOT / "config" / "wheel_loader_osp"

    def loader(**over):
        return make_setup(article / "scenarios" / "quarter_turn_stop.toml",
                          bench=article / "bench.toml", **over)
    setup = loader()
    oil, values = setup.plant.oil, parameters(setup)
    atm = oil.atmospheric_pressure_pa
    at_100 = effective_bulk_modulus(WORKING_PRESSURE_PA + atm, oil.bulk_modulus_pa,
                                    oil.air_fraction, oil.air_exponent, atm)
    assert 1.0 / (1.0 / at_100 + 1.0 / values["wall_bulk_modulus"]) == pytest.approx(
        setup.plant.fluid.bulk_modulus_pa, rel=1e-12)
    assert values["tank_pressure"] == atm + setup.plant.fluid.tank_pressure_pa
    assert values["pump_max_pressure"] == atm + setup.plant.pump.max_pressure_pa
    assert values["gerotor_leak"] == pytest.approx(setup.plant.osp.gerotor_leak_m3_s_pa,
                                                   rel=1e-12)        # at 40 deg C
    warm = parameters(loader(**{"plant.oil.temperature_c": 80.0}))
    ratio = walther_viscosity_m2_s(40.0, 46e-6, 6.8e-6) / walther_viscosity_m2_s(80.0, 46e-6, 6.8e-6)
    assert warm["gerotor_leak"] == pytest.approx(setup.plant.osp.gerotor_leak_m3_s_pa * ratio,
                                                 rel=1e-12)
    # the sleeve's film damping follows the viscosity itself; the spool's (the wheel and
    # column's bearings) does not
    assert values["sleeve_damping"] == setup.plant.osp.sleeve_damping_nms_per_rad
    assert warm["sleeve_damping"] == pytest.approx(setup.plant.osp.sleeve_damping_nms_per_rad
                                                   / ratio, rel=1e-12)
    assert warm["spool_damping"] == setup.plant.osp.spool_damping_nms_per_rad
    with pytest.raises(RigInputError, match="an oil thins as it warms"):
        loader(**{"plant.oil.viscosity_100c_cst": 60.0})
    with pytest.raises(RigInputError, match="no wall can make it stiffer"):
        loader(**{"plant.fluid.bulk_modulus_pa": 1.7e9})
