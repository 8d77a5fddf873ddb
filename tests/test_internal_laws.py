"""Internal laws against independent formulas: the adaptive K^_q, K^_c of eq 30-35 and the
linear model's chamber K_c, each against finite differences of the orifice equation; the
active-damping gain against eq 9's frequency response; the comfort figures on signals
whose answer is known from the ISO 2631-1 table; the damped frequency of the fit; the
modal analysis's frequency change, MAC and held patches against numpy and the interlacing
theorem; the mass balance of the volume step. Each tolerance is the expected numerical
error of the comparison, stated beside it."""
import math

import numpy as np
import pytest
from scipy.optimize import brentq

from rig.config import RigSetup
from rig_plant_models.hydraulics import orifice_flow, volume_step
from tests.conftest import ROOT

RHO, CQ = 870.0, 0.67
# NB: pytest.approx's default abs tolerance is 1e-12, as large as a K_c in m^3/(s Pa): the
# comparisons of such small values say abs=0


def orifice(area, dp):
    """The turbulent orifice (the plant's law, tested against the square-root law in
    test_hydraulics), its laminar region made negligible."""
    return orifice_flow(area, dp, CQ, RHO, 1e-3)[0]


# --- eq 30-35: the pressure controller's estimates -------------------------------------------
@pytest.mark.parametrize("p_bar, x_in, x_out", [(20.0, 0.3, 0.1), (80.0, 0.05, 0.05),
                                                (130.0, 0.6, 0.0), (5.0, 0.0, 0.4)])
def test_the_adaptive_estimates_are_the_derivatives_of_the_chamber_s_flow(p_bar, x_in, x_out):
    """One chamber: q = Q(x_in w)(p_s - p) - Q(x_out w)(p), the meter-in and meter-out
    orifices. K_c = -dq/dp at fixed openings; K_q = dq/dx with x_in = b + x, x_out = b - x
    (eq 28), by central differences (their truncation error is O(h^2), some 1e-9 relative
    here: rtol 1e-6)."""
    from rig_controllers.closed_centre_ehps.pressure import chamber_estimates
    ps, w = 160e5, 2.0e-5                    # w: the valve's area at full stroke, m^2
    k_flow = CQ * w * math.sqrt(2.0 / RHO)
    p = p_bar * 1e5

    def q(p_, xi, xo):
        return orifice(xi * w, ps - p_) - orifice(xo * w, p_)
    kq, kc = chamber_estimates(p, x_in, x_out, ps, k_flow, 1e4)
    hp, hx = 1.0, 1e-6
    kc_fd = -(q(p + hp, x_in, x_out) - q(p - hp, x_in, x_out)) / (2 * hp)
    kq_fd = (q(p, x_in + hx, x_out - hx) - q(p, x_in - hx, x_out + hx)) / (2 * hx)
    assert kc == pytest.approx(kc_fd, rel=1e-6, abs=0)
    assert kq == pytest.approx(kq_fd, rel=1e-6, abs=0)


def test_the_estimates_hold_inside_their_floor_and_ignore_closed_openings():
    """At a pressure under the floor (or above supply less the floor) the estimates are
    those at the floor; a negative opening counts as closed."""
    from rig_controllers.closed_centre_ehps.pressure import chamber_estimates
    ps, k, floor = 160e5, 1e-7, 1e4
    assert chamber_estimates(-5e5, 0.2, 0.1, ps, k, floor) == chamber_estimates(floor, 0.2, 0.1,
                                                                                 ps, k, floor)
    assert chamber_estimates(ps + 1e5, 0.2, 0.1, ps, k, floor) == \
        chamber_estimates(ps - floor, 0.2, 0.1, ps, k, floor)
    assert chamber_estimates(50e5, -0.3, 0.1, ps, k, floor) == \
        chamber_estimates(50e5, 0.0, 0.1, ps, k, floor)


# --- the linear model's chamber K_c ----------------------------------------------------------
@pytest.mark.parametrize("p_bar", [20.0, 65.0, 80.0, 120.0])
def test_the_linear_model_s_chamber_kc_is_that_of_the_balanced_openings(p_bar):
    """The chamber at rest at p: the opening u about the bias b that balances the meter-in
    and meter-out flows, found by brentq on the orifice equations, and K_c = -dq/dp there
    by a central difference (rtol 1e-6, as above)."""
    from rig_controllers.closed_centre_ehps.linear import SteeringLoopModel
    setup = RigSetup(ROOT / "config/closed_centre_ehps/bench.toml", None)
    m = SteeringLoopModel(setup)
    p = p_bar * 1e5
    w = m.valve_area

    def q(p_, u):
        return (orifice_flow((m.bias + u) * w, m.ps - p_, m.cq, m.rho, 1e-3)[0]
                - orifice_flow((m.bias - u) * w, p_, m.cq, m.rho, 1e-3)[0])
    u = brentq(lambda u_: q(p, u_), -m.bias, m.bias, xtol=1e-15)
    kc_fd = -(q(p + 1.0, u) - q(p - 1.0, u)) / 2.0
    assert m.chamber_kc(p) == pytest.approx(kc_fd, rel=1e-6, abs=0)   # K_c ~ 1e-12


# --- active damping: eq 9's gain ------------------------------------------------------------
@pytest.mark.parametrize("f_hz", [0.5, 3.0, 8.0])
def test_the_damping_command_is_eq9_s_gain_and_phase_on_a_sine(f_hz):
    """dp = A sin(2 pi f t): in steady state the command is -|G| A/q_rated sin(. + arg G),
    G(j w) = K w_b j w/(j w + w_b) (eq 9). At 2 ms and these frequencies Tustin's warping
    is under (w dt/2)^2/3 = 2.1e-3 relative at 8 Hz: rtol 3e-3 on the amplitude, 0.2 deg."""
    from rig_controllers.wheel_loader_osp.active_damping import ActiveDampingController
    k, fb, dt, rated, amp = 2e-12, 3.0, 0.002, 3.3e-4, 10e5
    c = ActiveDampingController(enabled=True, form="eq9", gain_m3_per_pa=k, break_hz=fb,
                                rated_flow_m3_s=rated, dt_s=dt)
    t = np.arange(int(20.0 / dt)) * dt
    dp = amp * np.sin(2 * np.pi * f_hz * t)
    u = np.array([c.step({"right_cylinder_pressure_pa": 50e5 + x,
                          "left_cylinder_pressure_pa": 50e5})[0] for x in dp])
    tail = t > 10.0                           # 30 time constants of the 3 Hz filter on
    basis = np.column_stack([np.sin(2 * np.pi * f_hz * t[tail]), np.cos(2 * np.pi * f_hz * t[tail])])
    (a_s, a_c), *_ = np.linalg.lstsq(basis, u[tail], rcond=None)
    got = complex(a_s, a_c) * rated / -amp     # u = -G dp / q_rated
    wb, w = 2 * np.pi * fb, 2 * np.pi * f_hz
    g = k * wb * 1j * w / (1j * w + wb)
    assert abs(got) == pytest.approx(abs(g), rel=3e-3, abs=0)      # |G| ~ 1e-11
    assert math.degrees(np.angle(got / g)) == pytest.approx(0.0, abs=0.2)


# --- comfort ---------------------------------------------------------------------------------
def test_the_comfort_figures_of_a_burst_against_an_independent_chain():
    """A 4 Hz burst of 1 m/s^2 for 3 s in a 10 s record. Reference, built apart from the
    module's path: W_d's continuous transfer function (checked against the ISO 2631-1 table
    in test_wheel_loader_osp) simulated by scipy's lsim (exact for the sampled input held
    between samples, where the module uses the bilinear transform: 1e-3 relative at 4 Hz and
    1 kHz), the running RMS as a direct 1 s window (np.convolve), its maximum (MTVV), and
    the RMS of the whole record (eq 10). rtol 3e-3. In the burst the steady state is
    W_d(4 Hz)/sqrt 2 = 0.512/sqrt 2 (the table); the MTVV lies above it by the weighting's
    onset transient (its 0.4 Hz band limit rings), which the reference has too."""
    from scipy.signal import lsim

    from rig_plant_models.wheel_loader_osp.comfort import comfort, wd_continuous
    fs = 1000.0
    t = np.arange(int(10 * fs)) / fs
    burst = (t >= 4.0) & (t < 7.0)
    a = np.where(burst, np.sin(2 * np.pi * 4.0 * t), 0.0)
    r = comfort(a, fs)
    _, aw, _ = lsim(wd_continuous(), a, t, interp=False)
    n = int(fs)
    running = np.sqrt(np.convolve(aw * aw, np.ones(n))[:len(aw)] / n)
    assert r["max_running_rms_m_s2"] == pytest.approx(running.max(), rel=3e-3)
    assert r["weighted_rms_m_s2"] == pytest.approx(math.sqrt(np.mean(aw * aw)), rel=3e-3)
    assert r["unweighted_rms_m_s2"] == pytest.approx(math.sqrt(0.3) / math.sqrt(2), rel=1e-3)
    late = running[(t > 6.5) & (t < 7.0)]             # the burst's last half second: steady
    assert late.mean() == pytest.approx(0.512 / math.sqrt(2), rel=0.01)   # the table's 3 digits


def test_the_fit_reports_the_damped_frequency_not_the_natural_one():
    """zeta = 0.3: the damped frequency is 4.6 % under the natural one. Noise-free, the fit
    recovers it to the solver's tolerance (rtol 1e-4)."""
    from rig_plant_models.wheel_loader_osp.comfort import damped_sine_fit
    fs, fd, zeta = 500.0, 2.5, 0.3
    wn = 2 * np.pi * fd / math.sqrt(1 - zeta ** 2)
    t = np.arange(int(5 * fs)) / fs
    x = 2.0 + np.where(t >= 1.0, 30.0 * np.exp(-zeta * wn * (t - 1.0))
                       * np.cos(2 * np.pi * fd * (t - 1.0) + 0.7), 0.0)
    r = damped_sine_fit(t, x, 1.0, 3.0)
    assert r["frequency_hz"] == pytest.approx(fd, rel=1e-4)
    assert r["damping_ratio"] == pytest.approx(zeta, rel=1e-4)


@pytest.mark.parametrize("tau_s", [0.005, 0.001, 0.0013, 0.0004])
def test_the_running_rms_is_the_mean_square_of_the_last_tau_over_tau(tau_s):
    """Eq 11 at every sample, summed here term by term: over the last n = round(tau fs)
    samples (n = 5, 1, 1, 1: a window of one sample where tau rounds to it or below), and
    over what
    there is, still divided by n, in the first n. Compared as mean squares: the module
    differences cumulative sums, so each carries a few ulp of the whole record's sum of
    squares (atol 8 eps sum x^2 / n)."""
    from rig_plant_models.wheel_loader_osp.comfort import running_rms
    fs = 1000.0
    x = np.random.default_rng(11).normal(0.0, 1.0, 200)
    n = max(1, round(tau_s * fs))
    expected = [math.sqrt(sum(v * v for v in x[max(0, i - n + 1):i + 1]) / n)
                for i in range(len(x))]
    got = running_rms(x, fs, tau_s)
    assert len(got) == len(x)
    np.testing.assert_allclose(got ** 2, np.square(expected), rtol=1e-12,
                               atol=8 * np.finfo(float).eps * np.sum(x * x) / n)


def damped(t, t0, amp, fd, zeta, phase, offset):
    """A damped sine that starts at t0 (offset before it)."""
    wn = 2 * np.pi * fd / math.sqrt(1 - zeta ** 2)
    return offset + np.where(t >= t0, amp * np.exp(-zeta * wn * (t - t0))
                             * np.cos(2 * np.pi * fd * (t - t0) + phase), 0.0)


def test_the_fit_finds_a_light_oscillation_of_a_hundred_cycles_and_reports_its_noise():
    """37 Hz, zeta = 0.005, 3 s: 111 cycles, where a sine's fit has a local minimum every
    few tenths of a hertz, so only a start at the spectrum's peak reaches the right one.
    With white noise of sigma = 0.05 (of an amplitude 4 at t0) the fit's residual is the
    noise: rms_error = sigma within 5 % (1500 samples: the sample sigma's own spread is
    2 %); the amplitude is the one at t0 (rtol 1 %); the window is the 3 s after t0, the
    record's later part (another oscillation) ignored."""
    from rig_plant_models.wheel_loader_osp.comfort import damped_sine_fit
    fs, sigma = 500.0, 0.05
    t = np.arange(int(6 * fs)) / fs
    x = damped(t, 1.0, 4.0, 37.0, 0.005, 0.3, 1.5)
    x = np.where(t > 4.0, 20.0 * np.sin(2 * np.pi * 11.0 * t), x)    # after the window
    x = x + np.random.default_rng(5).normal(0.0, sigma, len(t))
    r = damped_sine_fit(t, x, 1.0, 3.0)
    assert r["frequency_hz"] == pytest.approx(37.0, rel=1e-4)
    assert r["damping_ratio"] == pytest.approx(0.005, rel=0.05)
    assert r["amplitude"] == pytest.approx(4.0, rel=0.01)
    assert r["rms_error"] == pytest.approx(sigma, rel=0.05)


@pytest.mark.parametrize("f, fs, seconds", [(37.3, 500.0, 3.0), (0.3, 50.0, 12.0),
                                           (80.0, 200.0, 1.0)])
def test_the_fit_s_first_guess_is_the_spectrum_s_peak_to_half_a_bin(f, fs, seconds):
    """A steady cosine: both guesses (Hann and flat window) at the padded spectrum's grid
    point nearest f, within half a bin, 1/(16 N dt) (N samples, padded eightfold), plus 2 %
    of a bin for the peak's pull by the negative frequency (at least 3.6 cycles here); the
    bounds 0.05 Hz and the sampling's Nyquist frequency, exactly."""
    from rig_plant_models.wheel_loader_osp.comfort import frequency_guesses
    tt = 2.5 + np.arange(int(round(seconds * fs)) + 1) / fs     # a window from 2.5 s on
    x = np.cos(2 * np.pi * f * tt + 0.4)
    f_lo, f_hi, guesses = frequency_guesses(tt, x - x.mean())
    assert (f_lo, f_hi) == (0.05, fs / 2)
    half_bin = 1.0 / (16 * len(tt) / fs)
    assert len(guesses) == 2
    for g in guesses:
        assert abs(g - f) <= 1.04 * half_bin


def test_the_fit_s_first_guesses_stay_inside_its_bounds():
    """A record below 0.05 Hz or at the Nyquist frequency: each guess 1 % inside."""
    from rig_plant_models.wheel_loader_osp.comfort import frequency_guesses
    tt = np.arange(1001) / 10.0
    _, _, low = frequency_guesses(tt, np.cos(2 * np.pi * 0.02 * tt) - np.cos(
        2 * np.pi * 0.02 * tt).mean())
    assert low == [pytest.approx(0.0505, rel=1e-12)] * 2
    tt = np.arange(1501) / 500.0
    x = np.cos(2 * np.pi * 249.9 * tt)
    _, _, high = frequency_guesses(tt, x - x.mean())
    assert high == [pytest.approx(247.5, rel=1e-12)] * 2


@pytest.mark.parametrize("beside", ["a slower oscillation", "noise"])
def test_the_fit_takes_the_oscillation_at_the_spectrum_s_peak(beside):
    """37 Hz of amplitude 4 beside a 5 Hz oscillation of amplitude 2, or in white noise of
    sigma 1: a least-squares fit has a minimum at each, and only a start at the spectrum's
    peak (the fit's first guess) reaches the larger one. The frequency within 0.1 % (the
    other oscillation's leakage), the damping within 15 %; in noise, the residual is the
    noise (5 %)."""
    from rig_plant_models.wheel_loader_osp.comfort import damped_sine_fit
    fs = 500.0
    t = np.arange(int(6 * fs)) / fs
    x = damped(t, 1.0, 4.0, 37.0, 0.005, 0.3, 1.5)
    if beside == "noise":
        x = x + np.random.default_rng(5).normal(0.0, 1.0, len(t))
    else:                     # on a large mean, as a pressure in pascals has (the spectrum
        x = x + damped(t, 1.0, 2.0, 5.0, 0.01, 0.0, 100.0)   # is of the record less it)
    r = damped_sine_fit(t, x, 1.0, 3.0)
    assert r["frequency_hz"] == pytest.approx(37.0, rel=1e-3)
    assert r["damping_ratio"] == pytest.approx(0.005, rel=0.15)
    if beside == "noise":
        assert r["rms_error"] == pytest.approx(1.0, rel=0.05)


@pytest.mark.parametrize("fd, fs, window", [(80.0, 200.0, 1.0), (0.3, 50.0, 12.0)])
def test_the_fit_reaches_the_ends_of_its_frequency_range(fd, fs, window):
    """80 Hz at 200 Hz sampling (0.8 of Nyquist: the fit's upper bound is the record's
    Nyquist frequency) and 0.3 Hz over 12 s (3.6 cycles, near its lower bound of 0.05 Hz).
    Noise-free, rtol 1e-4."""
    from rig_plant_models.wheel_loader_osp.comfort import damped_sine_fit
    t = np.arange(int((window + 2.0) * fs)) / fs
    x = damped(t, 1.0, 2.0, fd, 0.02, -0.5, 0.0)
    r = damped_sine_fit(t, x, 1.0, window)
    assert r["frequency_hz"] == pytest.approx(fd, rel=1e-4)
    assert r["damping_ratio"] == pytest.approx(0.02, rel=1e-3)


def test_wd_needs_a_sample_rate_above_twice_its_100_hz_band_limit_with_margin():
    """The bilinear W_d is refused at 400 Hz and below (its 100 Hz band limit would sit at
    a quarter of the sampling rate or closer to Nyquist, where the warping moves it) and
    made above."""
    from rig_plant_models.wheel_loader_osp.comfort import wd_discrete
    for fs in (399.0, 400.0):
        with pytest.raises(ValueError, match="too slow"):
            wd_discrete(fs)
    b, a = wd_discrete(400.5)
    assert len(b) == len(a) == 7


def test_the_fit_reports_a_growing_oscillation_as_undamped_and_a_small_one_as_it_is():
    """The fit's damping ratio is bounded below by 0: an oscillation that grows (zeta =
    -0.02, a limit cycle building up) comes out at 0 (the solver's bound, to 1e-9); an
    amplitude of 0.2 (under any unit) comes out as it is (rtol 1e-4, noise-free)."""
    from rig_plant_models.wheel_loader_osp.comfort import damped_sine_fit
    fs = 200.0
    t = np.arange(int(5 * fs)) / fs
    grow = 0.5 + np.where(t >= 1.0, np.exp(0.02 * 2 * np.pi * 6.0 * (t - 1.0))
                          * np.cos(2 * np.pi * 6.0 * (t - 1.0)), 0.0)
    assert 0.0 <= damped_sine_fit(t, grow, 1.0, 3.0)["damping_ratio"] < 1e-9   # at its bound
    small = damped(t, 1.0, 0.2, 6.0, 0.05, 1.0, 0.0)
    r = damped_sine_fit(t, small, 1.0, 3.0)
    assert r["amplitude"] == pytest.approx(0.2, rel=1e-4)
    assert r["damping_ratio"] == pytest.approx(0.05, rel=1e-4)


def test_the_fit_skips_a_start_the_solver_gives_up_on_and_fails_when_none_is_left(monkeypatch):
    """scipy's curve_fit raises RuntimeError when it runs out of evaluations: that start is
    skipped and the next one tried (here every start fails but one, the second starting
    phase of the first damping ratio); if every start fails, ValueError says so."""
    import rig_plant_models.wheel_loader_osp.comfort as comfort
    real = comfort.curve_fit
    calls = []

    def first_fails(*args, **kwargs):
        calls.append(1)
        _, zeta0, _, phase0, _ = kwargs["p0"]
        if (zeta0, phase0) != (0.05, math.pi / 2):
            raise RuntimeError("Optimal parameters not found")
        return real(*args, **kwargs)
    fs = 200.0
    t = np.arange(int(5 * fs)) / fs
    x = damped(t, 1.0, 1.0, 6.0, 0.05, 0.0, 0.0)
    monkeypatch.setattr(comfort, "curve_fit", first_fails)
    assert comfort.damped_sine_fit(t, x, 1.0, 3.0)["frequency_hz"] == pytest.approx(6.0,
                                                                                    rel=1e-4)
    assert len(calls) > 2

    def always_fails(*args, **kwargs):
        raise RuntimeError("Optimal parameters not found")
    monkeypatch.setattr(comfort, "curve_fit", always_fails)
    with pytest.raises(ValueError, match="no damped sine fits the record"):
        comfort.damped_sine_fit(t, x, 1.0, 3.0)


def test_the_fit_refuses_a_record_that_does_not_move_after_t0():
    """A constant 5.0 after t0 (a pressure held): nothing to fit, whatever the constant."""
    from rig_plant_models.wheel_loader_osp.comfort import damped_sine_fit
    t = np.arange(500) / 100.0
    x = np.where(t < 1.0, np.sin(2 * np.pi * 3.0 * t), 5.0)
    with pytest.raises(ValueError, match="does not move"):
        damped_sine_fit(t, x, 1.0, 3.0)


def test_the_fit_takes_twenty_samples_and_refuses_nineteen():
    from rig_plant_models.wheel_loader_osp.comfort import damped_sine_fit
    fs = 100.0
    t = np.arange(300) / fs
    x = damped(t, 1.0, 1.0, 9.0, 0.05, 0.0, 0.0)
    r = damped_sine_fit(t, x, 1.0, 19 / fs)       # t0 .. t0 + 19 samples: 20 of them
    assert r["frequency_hz"] == pytest.approx(9.0, rel=1e-3)
    with pytest.raises(ValueError, match="too few samples"):
        damped_sine_fit(t, x, 1.0, 18 / fs)


# --- the 12-DOF modal analysis ---------------------------------------------------------------
def hps_setup():
    return RigSetup(ROOT / "config/hps_variable_ratio/bench.toml", None)


def independent_modes(p, x_rack, keep=None):
    """Frequencies (Hz) and mass-normalised shapes from numpy's general eigensolver on
    M^-1 K (the module uses scipy's symmetric-definite one), sorted by frequency."""
    from rig_plant_models.hps_variable_ratio.mechanics import mass_diagonal, stiffness_matrix
    K = stiffness_matrix(p, x_rack)
    m = mass_diagonal(p)
    keep = list(range(12)) if keep is None else keep
    K, m = K[np.ix_(keep, keep)], m[keep]
    w2, v = np.linalg.eig(np.diag(1.0 / m) @ K)
    order = np.argsort(w2.real)
    w2, v = w2.real[order], v.real[:, order]
    return np.sqrt(np.clip(w2, 0, None)) / (2 * np.pi), v, m


def test_the_named_modes_frequency_change_is_numpy_s_with_shapes_matched_by_hand():
    """The variable ratio's mode-2 change from centre to end: the centre mode at the
    frequency the analysis names, matched at the end by MAC = (a'Mb)^2/(a'Ma b'Mb) computed
    here, and the change in per cent. Both solvers agree to 1e-9 relative on these
    well-separated modes: 1e-6 per cent."""
    from rig_plant_models.hps_variable_ratio.modal import analysis, mechanism
    setup = hps_setup()
    res = analysis(setup, n_positions=2)
    travel = setup.plant.rack.travel_m
    for label, vr in (("variable", True), ("constant", False)):
        p = mechanism(setup, vr)
        f0, v0, m = independent_modes(p, 0.0)
        f1, v1, _ = independent_modes(p, travel)
        for _name, got in res[label]["named"].items():
            i = int(np.argmin(abs(f0 - got["centre_hz"])))
            a = v0[:, i]
            macs = [(a @ (m * v1[:, j])) ** 2 / ((a @ (m * a)) * (v1[:, j] @ (m * v1[:, j])))
                    for j in range(12)]
            j = int(np.argmax(macs))
            assert got["end_hz"] == pytest.approx(f1[j], rel=1e-9)
            assert got["change_percent"] == pytest.approx(100 * (f1[j] / f0[i] - 1), abs=1e-6)
            assert got["mac_centre_end"] == pytest.approx(macs[j], abs=1e-9)
    # the constant ratio's stiffness does not depend on the rack position: no change
    assert all(abs(v["change_percent"]) < 1e-9 for v in res["constant"]["named"].values())


def test_mac_is_the_mass_weighted_correlation():
    from rig_plant_models.hps_variable_ratio.modal import mac
    a, b, m = np.array([1.0, 0.0]), np.array([1.0, 1.0]), np.array([1.0, 3.0])
    assert mac(a, b, m) == pytest.approx(1.0 / 4.0)       # (1)^2 / (1 * 4)
    assert mac(a, -3.0 * b, m) == pytest.approx(1.0 / 4.0)  # scale and sign free
    assert mac(b, b, m) == pytest.approx(1.0)
    assert mac(np.array([3.0, -1.0]), b, m) == pytest.approx(0.0)   # 3 - 3 = 0: M-orthogonal


def test_held_patches_are_the_reduced_problem_and_interlace_the_free_one():
    """Holding the two contact patches deletes their rows and columns: the frequencies
    are the reduced problem's (numpy, rtol 1e-9), their shapes are zero there, and by
    Cauchy's interlacing theorem for two constraints f_free[i] <= f_held[i] <=
    f_free[i + 2]."""
    from rig_plant_models.hps_variable_ratio.mechanics import Q_CPL, Q_CPR
    from rig_plant_models.hps_variable_ratio.modal import mechanism, modes
    setup = hps_setup()
    p = mechanism(setup, True)
    keep = [i for i in range(12) if i not in (Q_CPL, Q_CPR)]
    for x in (0.0, 0.5 * setup.plant.rack.travel_m):
        free = modes(p, x)[0]
        held, shapes, _, _ = modes(p, x, held=True)
        ref, _, _ = independent_modes(p, x, keep)
        np.testing.assert_allclose(held, ref, rtol=1e-9, atol=1e-6)
        assert np.all(shapes[[Q_CPL, Q_CPR]] == 0.0)
        tol = 1e-9 * free.max()
        assert np.all(free[:10] <= held + tol) and np.all(held <= free[2:] + tol)


# --- mass balance of the volume step -------------------------------------------------------
def two_volumes(dt, t_end=0.05):
    """Two volumes joined by an orifice, nothing else: p1 and p2 after t_end, each stepped
    by volume_step with the orifice's flow and gradient at the step's start."""
    beta, v1, v2, area = 1.5e9, 2e-5, 8e-5, 2e-6
    p1, p2 = 120e5, 10e5
    for _ in range(int(round(t_end / dt))):
        q, g = orifice_flow(area, p1 - p2, CQ, RHO, 2e5)
        p1, p2 = (volume_step(p1, -q, g, dt * beta / v1), volume_step(p2, q, g, dt * beta / v2))
    return (v1 * p1 + v2 * p2) / beta, (v1 * 120e5 + v2 * 10e5) / beta, (p1, p2)


def test_the_volume_step_keeps_the_mass_of_a_closed_pair_to_first_order():
    """The oil in a closed pair, sum V p / beta (linear compressibility), is conserved by
    the exact solution, which ends both at (V1 p1 + V2 p2)/(V1 + V2) = 32 bar. Each linearly
    implicit step takes the orifice's flow at its start and scales it by 1/(1 + h g) in
    each volume separately (h = dt beta/V), so the two volumes see different flows: per
    step they differ by at most h1 g = dt/tau1 of it (tau1 = V1/(beta g), g at its largest,
    the laminar region's), and over the run the error is at most dt/tau1 of the oil moved,
    first order in dt. Measured: 9 % of the oil moved at dt = 0.1 ms (dt/tau1 = 0.54), the
    plant's substep, falling by half with each halving: the plant's small volumes do not
    conserve oil to better than this."""
    from rig_plant_models.hydraulics import orifice_flow
    g_lam = orifice_flow(2e-6, 0.0, CQ, RHO, 2e5)[1]
    tau1 = 2e-5 / (1.5e9 * g_lam)
    errs = []
    for dt in (1e-4, 5e-5, 2.5e-5):
        got, exact, (p1, p2) = two_volumes(dt)
        moved = 2e-5 * (120e5 - p1) / 1.5e9
        errs.append(abs(got - exact) / moved)
        assert errs[-1] <= dt / tau1
        assert p1 == pytest.approx(p2, rel=1e-6)          # settled: one pressure
    assert errs[1] / errs[0] == pytest.approx(0.5, abs=0.1)
    assert errs[2] / errs[1] == pytest.approx(0.5, abs=0.1)
