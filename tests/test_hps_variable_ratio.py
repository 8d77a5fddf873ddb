"""The power steering with a variable-ratio rack (article hps_variable_ratio): the
mechanism conserves energy with damping and friction off (and a spring re-evaluated with the
current ratio would not), its linearisation is the Jacobian of its forces, the supply
line's time-domain model has the frequency response of the transfer matrices of eq 6-9,
the valve's closing area is eq 14, and a replay steers the car."""
import math

import numpy as np
import pytest

from rig.config import RigSetup
from rig.units import DEG
from rig_plant_models.hps_variable_ratio import mechanics as hm
from rig_plant_models.hps_variable_ratio import oil_viscosity_pa_s
from rig_plant_models.hps_variable_ratio.plant import (
    PARAMETERS,
    HydParam,
    closing_area,
    ladder_step,
)
from rig_plant_models.hps_variable_ratio.supply_line import ladder, line_matrix
from tests.conftest import ROOT

CONFIG = ROOT / "config" / "hps_variable_ratio"


def setup(scenario="rate_1rad_s.toml", **over):
    return RigSetup(CONFIG / "bench.toml", CONFIG / "scenarios" / scenario if scenario else None,
                    {tuple(k.split(".")): v for k, v in over.items()})


def mech(**over):
    from rig_plant_models.hps_variable_ratio import parameters
    v = parameters(setup(None))
    v.update(over)
    return np.array([v[n] for n in hm.MECH_PARAMETERS])


CONSERVATIVE = {k: 0.0 for k in ("c_c", "c_b", "c_p", "c_tr", "c_tro", "c_v", "c_s", "c_t",
                                 "f_column", "f_rack", "f_kingpin", "f_scrub")}


def simulate(p, q, qd, forces, h=2e-6, steps=100_000):
    """Semi-implicit Euler (the kernel's scheme); returns the energy every 100 steps."""
    m = hm.mass_diagonal(p)
    f = np.zeros(12)
    energy = []
    for k in range(steps):
        forces(q, qd, p, f)
        qd += h * f / m
        q += h * qd
        if k % 100 == 0:
            energy.append(0.5 * float(np.sum(m * qd * qd)) + hm.potential_energy(q, p))
    return np.array(energy)


def naive_forces(q, qd, p, out):
    """The mesh as a linear spring re-evaluated with the current ratio: deflection
    theta_P - G(x_R) x_R. Not the gradient of any potential."""
    hm.elastic_forces(q, qd, p, out)
    mp = hm.MechParam
    gc, ge, x1, x2 = (p[mp.GAIN_CENTRE], p[mp.GAIN_END], p[mp.GAIN_X1], p[mp.GAIN_X2])
    g = hm.rack_gain(q[hm.Q_R], gc, ge, x1, x2)
    proper = p[hm.MechParam.K_P] * (q[hm.Q_P] - hm.pinion_of_rack(q[hm.Q_R], gc, ge, x1, x2))
    naive = p[hm.MechParam.K_P] * (q[hm.Q_P] - g * q[hm.Q_R])
    out[hm.Q_P] += proper - naive
    out[hm.Q_R] += (naive - proper) * g


def test_the_mechanism_conserves_energy_and_a_re_evaluated_spring_does_not():
    p = mech(**CONSERVATIVE)
    rng = np.random.default_rng(3)
    q0 = np.zeros(12)
    q0[hm.Q_R] = 0.025                                      # in the ratio's transition
    q0[hm.Q_P] = hm.pinion_of_rack(0.025, p[hm.MechParam.GAIN_CENTRE], p[hm.MechParam.GAIN_END],
                                   p[hm.MechParam.GAIN_X1], p[hm.MechParam.GAIN_X2])
    q0[hm.Q_SW] = q0[hm.Q_C] = q0[hm.Q_P]
    q0[hm.Q_FWL] = q0[hm.Q_FWR] = q0[hm.Q_CPL] = q0[hm.Q_CPR] = 0.025 / p[hm.MechParam.ARM]
    qd0 = rng.normal(0.0, 1.0, 12) * np.array([2, 2, 2, 0.01, 0.02, 0.2, 0.2, 0.2, 0.2, 0.01,
                                                0.01, 0.005])
    qd0[hm.Q_R] = 0.05                                      # the rack sweeps the transition
    e = simulate(p, q0.copy(), qd0.copy(), hm.elastic_forces)
    assert np.max(np.abs(e - e[0])) / e[0] < 1e-3
    drift = abs(np.mean(e[-100:]) - np.mean(e[:100])) / e[0]
    assert drift < 1e-4
    e_naive = simulate(p, q0.copy(), qd0.copy(), naive_forces)
    assert abs(np.mean(e_naive[-100:]) - np.mean(e_naive[:100])) / e[0] > 10 * drift + 1e-3


@pytest.mark.parametrize("x_rack", [0.0, 0.02, 0.06])
def test_the_linearised_stiffness_is_the_jacobian_of_the_forces(x_rack):
    p = mech()
    q = np.zeros(12)
    q[hm.Q_R] = x_rack
    q[hm.Q_P] = hm.pinion_of_rack(x_rack, p[hm.MechParam.GAIN_CENTRE], p[hm.MechParam.GAIN_END],
                                  p[hm.MechParam.GAIN_X1], p[hm.MechParam.GAIN_X2])
    K = hm.stiffness_matrix(p, x_rack)
    jac = np.zeros((12, 12))
    zero = np.zeros(12)
    for j in range(12):
        d = 1e-7 if j != hm.Q_R else 1e-9
        fp, fm = np.zeros(12), np.zeros(12)
        qp, qm = q.copy(), q.copy()
        qp[j] += d
        qm[j] -= d
        hm.elastic_forces(qp, zero, p, fp)
        hm.elastic_forces(qm, zero, p, fm)
        jac[:, j] = -(fp - fm) / (2 * d)
    np.testing.assert_allclose(jac, K, rtol=1e-5, atol=1e-6 * np.abs(K).max())
    assert np.allclose(K, K.T)


def _drive_ladder(nodes, flows, caps, rs, ls, q_mean, q0, w, r_valve, dt, n, keep_from):
    """The ladder's substeps (the plant's own ladder_step, compiled by numba as the plant's
    kernels are: a million substeps in Python would take minutes), the valve's pressure
    every fifth substep after keep_from."""
    from numba import njit
    global _DRIVE
    if _DRIVE is None:
        step = njit(getattr(ladder_step, "py_func", ladder_step))

        @njit
        def drive(nodes, flows, caps, rs, ls, q_mean, q0, w, r_valve, dt, n, keep_from):
            t_keep = np.empty(n // 5 + 1)
            p_keep = np.empty(n // 5 + 1)
            m = 0
            for k in range(n):
                t = k * dt
                step(nodes, flows, caps, rs, ls, q_mean + q0 * math.sin(w * t), 0.0,
                     nodes[-1] / r_valve, 1.0 / r_valve, dt)
                if t > keep_from and k % 5 == 0:
                    t_keep[m] = t
                    p_keep[m] = nodes[-1]
                    m += 1
            return t_keep[:m], p_keep[:m]
        _DRIVE = drive
    return _DRIVE(nodes, flows, caps, rs, ls, q_mean, q0, w, r_valve, dt, n, keep_from)


_DRIVE = None


def test_the_supply_lines_time_domain_model_matches_eq_6_to_9():
    """The ladder (tube, hose, tube) driven by a sinusoidal pump flow into a resistive
    valve: its simulated pressure at the valve against eq 6-9's transfer matrices, up to
    200 Hz, within 3 % in magnitude and 3 deg in phase."""
    s = setup(None)
    h = s.plant.hydraulics
    from rig_plant_models.hps_variable_ratio import line_elements
    elements = line_elements(s)
    mu, rho = oil_viscosity_pa_s(s), h.oil_density_kg_m3
    caps, rs, ls = ladder(elements, mu, rho)
    r_valve = 3.0e9                                  # the open-centre valve, linearised
    dt = 2e-6
    for f_hz in (10.0, 50.0, 100.0, 150.0, 200.0):
        w = 2 * math.pi * f_hz
        nodes = np.zeros(len(caps))
        flows = np.zeros(len(caps) - 1)
        q_mean, q0 = 1.333e-4, 1e-5          # the pump's flow, and a ripple on it
        nodes[:] = q_mean * r_valve
        flows[:] = q_mean
        n = int(round((0.3 + 10 / f_hz) / dt))
        t_keep, p_keep = _drive_ladder(nodes, flows, caps, rs, ls, q_mean, q0, w, r_valve, dt,
                                       n, n * dt - 5 / f_hz)
        basis = np.column_stack([np.sin(w * t_keep), np.cos(w * t_keep), np.ones_like(t_keep)])
        a, b, _ = np.linalg.lstsq(basis, p_keep, rcond=None)[0]
        sim = complex(a, b) / q0                     # P = Im(H e^{jwt}) q0: H = a + j b
        T = line_matrix(elements, w, mu, rho)
        p0 = (T[0, 1] / r_valve - T[1, 1]) / (T[1, 0] - T[0, 0] / r_valve)
        model = T[0, 0] * p0 + T[0, 1]
        assert abs(sim) == pytest.approx(abs(model), rel=0.03), f_hz
        assert abs(np.angle(sim / model, deg=True)) < 3.0, f_hz


def test_closing_area_is_eq14():
    s = setup(None)
    from rig_plant_models.hps_variable_ratio import parameters
    v = parameters(s)
    p = np.array([v.get(n, 1e-5) for n in PARAMETERS])
    r, a, a2, w, w2 = (v["valve_radius"], v["short_gap"], v["long_gap"], v["short_width"],
                       v["long_width"])
    assert p[HydParam.VALVE_RADIUS] == r
    assert closing_area(0.0, p) == pytest.approx(a * w + a2 * w2)
    key = a2 / r
    assert closing_area(0.5 * key, p) == pytest.approx(a * w + 0.5 * a2 * w2)
    assert closing_area(key, p) == pytest.approx(a * w)
    assert closing_area(key + 0.5 * a / r, p) == pytest.approx(0.5 * a * w)
    assert closing_area(1.0, p) == pytest.approx(v["leak_area"])        # shut: the leak
    assert closing_area(-0.5 * key, p) == pytest.approx(a * w + 1.5 * a2 * w2)   # opening


def test_a_replay_steers_the_car_along_the_rack_kinematics(tmp_path):
    from rig.logs.reader import read_log, series
    from rig.sim.replay import replay
    out = tmp_path / "rate.mcap"
    r = replay(setup(**{"scenario.duration_s": 2.0}), out)
    assert r.final_state == "running"
    t, x = series(read_log(out), "/plant/truth", ("pinion_angle_rad", "rack_position_m",
                                                  "steering_wheel_angle_rad",
                                                  "boost_force_n", "road_wheel_angle_rad"))
    p = mech()
    g = [hm.pinion_of_rack(xr, p[hm.MechParam.GAIN_CENTRE], p[hm.MechParam.GAIN_END], p[hm.MechParam.GAIN_X1],
                           p[hm.MechParam.GAIN_X2]) for xr in x["rack_position_m"]]
    # the pinion follows the rack through the integrated ratio (the mesh deflects < 0.5 deg)
    assert np.max(np.abs(np.array(g) - x["pinion_angle_rad"])) < 0.5 * DEG
    # 2 rad of steering wheel at 1 rad/s: the wheels turn, the boost carries the load
    assert x["steering_wheel_angle_rad"][-1] == pytest.approx(2.0, abs=0.1)
    assert x["road_wheel_angle_rad"][-1] > 5 * DEG
    assert x["boost_force_n"].max() > 1000.0


def test_modal_analysis_against_numpy_and_the_cli(capsys):
    import json

    from rig.cli import main
    from rig_plant_models.hps_variable_ratio.modal import mac, modes
    p = mech()
    for x_rack in (0.0, 0.075):
        f, shapes, energy, m = modes(p, x_rack)
        K = hm.stiffness_matrix(p, x_rack)
        w2 = np.sort(np.linalg.eigvals(np.diag(1.0 / m) @ K).real)
        np.testing.assert_allclose(f, np.sqrt(np.clip(w2, 0, None)) / (2 * math.pi),
                                   rtol=1e-6, atol=1e-3)          # the rigid-body mode: ~0
        np.testing.assert_allclose(energy.sum(axis=0), 1.0)
        assert mac(shapes[:, 8], shapes[:, 8], m) == pytest.approx(1.0)
        assert mac(shapes[:, 8], shapes[:, 9], m) == pytest.approx(0.0, abs=1e-9)  # M-orthogonal
    assert main(["analyze", "--bench", str(CONFIG / "bench.toml"), "--json"]) == 0
    r = json.loads(capsys.readouterr().out)
    vr, cr = r["variable"]["named"]["mode 2"], r["constant"]["named"]["mode 2"]
    assert vr["centre_hz"] == pytest.approx(87.07, abs=0.01)       # the calibrated value
    # the change itself is checked against numpy in test_internal_laws; here the CLI's
    # figure is the README's: +0.7 % (the paper's -5.5 % does not reproduce, README)
    assert cr["change_percent"] == 0.0
    assert vr["change_percent"] == pytest.approx(0.69, abs=0.05)
    assert 0.9 < vr["mac_centre_end"] <= 1.0


@pytest.mark.parametrize("held", [False, True], ids=["patches free", "patches held"])
@pytest.mark.parametrize("x_rack", [0.0, 0.075])
def test_the_energy_analysis_predicts_each_mode_s_shift_with_the_ratio(x_rack, held):
    """d ln f / d ln(1/G^2) from the mode's energies (U_r - T_r) / (2T) against central
    differences of the eigenfrequencies themselves, every flexible mode: the rack gain
    scaled by exp(+-eps) (centre and end gains both, so G itself at any x), the mode
    followed by its MAC. eps = 1e-4: the difference's truncation error is O(eps^2) ~ 1e-8
    of the derivative, its rounding ~ 1e-12 / eps ~ 1e-8; 1e-6 covers both."""
    from rig_plant_models.hps_variable_ratio.modal import mac, modes, ratio_sensitivity
    p = mech()
    f, shapes, _, m = modes(p, x_rack, held)
    eps = 1e-4
    shifted = []
    for sign in (+1, -1):
        q = p.copy()
        q[hm.MechParam.GAIN_CENTRE] *= math.exp(sign * eps)
        q[hm.MechParam.GAIN_END] *= math.exp(sign * eps)
        shifted.append(modes(q, x_rack, held)[:2])
    flexible = [i for i in range(len(f)) if f[i] > 0.05]
    assert len(flexible) == (10 if held else 11)     # free: one rigid-body mode
    signs = set()
    for i in flexible:
        ln_f = []
        for fs, ss in shifted:
            j = int(np.argmax([mac(shapes[:, i], ss[:, k], m) for k in range(ss.shape[1])]))
            ln_f.append(math.log(fs[j]))
        # ln(1/G^2) moves by -2 eps and +2 eps: a span of -4 eps
        fd = (ln_f[0] - ln_f[1]) / (-4 * eps)
        e = ratio_sensitivity(p, x_rack, shapes[:, i], f[i])
        assert e["d_ln_f_d_ln_inv_gain_squared"] == pytest.approx(fd, abs=1e-6), (i, f[i])
        assert 0.0 <= e["rack_kinetic_share"] <= 1.0 + 1e-12
        signs.add(e["towards_the_ends"])
    assert signs == {"rises", "falls"}        # both kinds of mode are in the mechanism


def test_the_supply_line_s_resistance_is_hagen_poiseuille():
    """The line's steady pressure drop against Hagen-Poiseuille evaluated here from the plant
    file's lengths and bores (R = 128 mu L / (pi d^4) per element, in series): the ladder's
    branch resistances summed, eq 7's chain matrix at near-zero frequency (-T12 -> R), and
    the ladder integrated to a steady flow, pump-node minus valve-node pressure = Q R. The
    frequency-response test above shares rlc() between its two sides, so it cannot see a
    wrong resistance; at 10-200 Hz the inductance dominates it anyway."""
    s = setup(None)
    h, sl = s.plant.hydraulics, s.plant.supply_line
    mu, rho = oil_viscosity_pa_s(s), h.oil_density_kg_m3
    r_expected = sum(128.0 * mu * e.length_m / (math.pi * e.diameter_m ** 4)
                     for e in (sl.tube_pump, sl.hose, sl.tube_valve))
    from rig_plant_models.hps_variable_ratio import line_elements
    elements = line_elements(s)
    caps, rs, ls = ladder(elements, mu, rho)
    assert rs.sum() == pytest.approx(r_expected, rel=1e-12)
    T = line_matrix(elements, 1e-3, mu, rho)
    # -T12 = Z_c sinh(gamma) = (R + jwL)(1 + gamma^2/6 + ...): R to 1e-6 at w = 1e-3 rad/s
    assert -T[0, 1].real == pytest.approx(r_expected, rel=1e-6)
    r_valve, q = 3.0e9, 1.333e-4
    nodes = np.full(len(caps), q * r_valve)
    flows = np.full(len(caps) - 1, q)
    nodes[0] += q * r_expected * 0.5          # off the steady state: it must settle there
    _drive_ladder(nodes, flows, caps, rs, ls, q, 0.0, 1.0, r_valve, 2e-6, 500_000, 1.0)
    # after 1 s the start's offset has decayed to 5e-5 of the drop (1 % at 0.3 s: the hose's
    # lightly damped modes), so the drop is Q R to 0.1 %
    assert nodes[0] - nodes[-1] == pytest.approx(q * r_expected, rel=1e-3)
    assert nodes[-1] == pytest.approx(q * r_valve, rel=1e-6)


def test_the_modal_search_scores_the_shipped_set_by_its_frequencies_and_shapes():
    """tools/studies/hps_modal_search.py's objective on the shipped parameters, against the
    modal analysis's own figures and shapes evaluated here: the squared log errors of the
    four frequencies against the paper's, plus one penalty per mode-shape statement broken,
    each statement read off the normalised shape (largest coefficient 1) of the mode the
    search picks."""
    import math

    from rig_plant_models.hps_variable_ratio.modal import PAPER, mac, modes
    from tools.studies.hps_modal_search import SEARCHED, SHAPE_PENALTY, objective
    s = setup(None)
    p = mech()
    f0, s0, _, m = modes(p, 0.0)
    f1, s1, _, _ = modes(p, s.plant.rack.travel_m)
    a = np.abs(s0)
    flex = f0 > 0.05
    i1 = max((i for i in range(len(f0)) if flex[i] and f0[i] < 30),
             key=lambda i: a[hm.Q_SW, i] + a[hm.Q_C, i])
    i2 = max((i for i in range(len(f0)) if flex[i] and f0[i] >= 30),
             key=lambda i: a[hm.Q_C, i] + a[hm.Q_P, i])
    err = 0.0
    for name, i in (("mode 1", i1), ("mode 2", i2)):
        j = max(range(s1.shape[1]), key=lambda k: mac(s0[:, i], s1[:, k], m))
        err += math.log(f0[i] / PAPER[name][0]) ** 2 + math.log(f1[j] / PAPER[name][1]) ** 2
    broken = sum(int(c) for c in (min(a[hm.Q_SW, i1], a[hm.Q_C, i1]) < 0.5,
                                  a[hm.Q_P, i1] < 0.2,
                                  min(a[hm.Q_C, i2], a[hm.Q_P, i2]) < 0.3,
                                  a[hm.Q_SW, i2] > 0.1))
    x = [math.log(p[hm.MechParam[n.upper()]]) for n, *_ in SEARCHED]
    got = objective(x, p, [n for n, *_ in SEARCHED], s.plant.rack.travel_m, False)
    assert got == pytest.approx(err + broken * SHAPE_PENALTY, rel=1e-9)
    assert got > SHAPE_PENALTY            # the shipped set breaks a statement (README)


def test_the_paper_modes_parameter_set_gives_the_paper_s_modal_figures(capsys):
    """config/hps_variable_ratio/plant_paper_modes.toml (the search's set, README) loads as
    a plant through --set plant=..., and its modal analysis gives the paper's four
    frequencies to 0.05 Hz, the shifts' signs, and the mode shapes as the paper describes
    them (read off the normalised shapes as tools/studies/hps_modal_search.py does)."""
    import json

    from rig.cli import main
    from rig_plant_models.hps_variable_ratio.modal import mechanism
    from tools.studies.hps_modal_search import broken_statements, figures
    plant = ROOT / "config/hps_variable_ratio/plant_paper_modes.toml"
    assert main(["analyze", "--bench", str(CONFIG / "bench.toml"), "--set",
                 f'plant="{plant}"', "--json"]) == 0
    r = json.loads(capsys.readouterr().out)["variable"]["named"]
    assert r["mode 1"]["centre_hz"] == pytest.approx(7.18, abs=0.05)
    assert r["mode 1"]["end_hz"] == pytest.approx(7.34, abs=0.05)
    assert r["mode 2"]["centre_hz"] == pytest.approx(87.07, abs=0.05)
    assert r["mode 2"]["end_hz"] == pytest.approx(82.31, abs=0.05)
    assert r["mode 2"]["energy_centre"]["towards_the_ends"] == "falls"
    s = RigSetup(CONFIG / "bench.toml", None, {("plant",): str(plant)})
    *_, s1, s2 = figures(mechanism(s), s.plant.rack.travel_m, False)
    assert broken_statements(s1, s2) == 0
    assert s.plant.mechanics.tie_rod_stiffness_n_per_m < 1e6     # the one value outside


# --- the modal analysis's parts, each against its definition -------------------------------
def test_the_modal_dominant_coordinates_are_those_of_a_tenth_or_more_largest_first():
    from rig_plant_models.hps_variable_ratio.modal import DOMINANT_SHARE, dominant
    assert DOMINANT_SHARE == 0.10
    share = np.zeros(12)
    share[[hm.Q_SW, hm.Q_C, hm.Q_P, hm.Q_R]] = [0.1, 0.5, 0.0999, 0.3001]   # 0.1: at the line
    assert dominant(share) == [(hm.COORDINATES[hm.Q_C], 0.5), (hm.COORDINATES[hm.Q_R], 0.3001),
                               (hm.COORDINATES[hm.Q_SW], 0.1)]


def test_the_named_modes_are_chosen_by_their_rules():
    """Mode 1: of the flexible modes (above 0.05 Hz) below 30 Hz, the largest steering-wheel
    plus column share; mode 2: of those at 30 Hz or above, the largest column plus pinion
    share. Decoys: a rigid-body mode with the largest shares of all, a mode at exactly
    30 Hz (mode 2's side), one at 29.5 Hz, and shares that rank otherwise if subtracted."""
    from rig_plant_models.hps_variable_ratio.modal import named_modes
    freqs = np.array([0.0, 12.0, 29.5, 30.0, 55.0, 90.0, 0.05, 0.5, 8.0, 20.0])
    energy = np.zeros((12, 10))
    energy[hm.Q_SW] = [0.6, 0.30, 0.25, 0.45, 0.05, 0.00, 0.50, 0.00, 0.36, 0.20]
    energy[hm.Q_C] = [0.4, 0.05, 0.15, 0.45, 0.30, 0.20, 0.45, 0.00, 0.00, 0.19]
    energy[hm.Q_P] = [0.0, 0.00, 0.00, 0.00, 0.30, 0.45, 0.00, 0.00, 0.00, 0.00]
    # mode 1: 29.5 Hz (SW + C 0.40) over 20 Hz (0.39, the larger product SW C), 8 Hz (0.36,
    # the larger difference SW - C), 12 Hz (0.35) and the rigid-body modes at 0 and 0.05 Hz
    # (0.95 and 1.0); mode 2: 90 Hz (C + P 0.65) over 55 Hz (0.60) and 30 Hz (0.45)
    assert named_modes(freqs, energy) == {"mode 1": 2, "mode 2": 5}
    energy[hm.Q_SW, 7] = 0.5                     # a flexible mode at 0.5 Hz, the largest
    assert named_modes(freqs, energy)["mode 1"] == 7
    energy[hm.Q_SW, 7] = 0.0
    energy[hm.Q_C, 3] = 0.9                      # 30 Hz now has the largest C + P, and
    energy[hm.Q_P, 2] = 0.95                     # 29.5 Hz a larger one still, below 30 Hz
    assert named_modes(freqs, energy) == {"mode 1": 2, "mode 2": 3}


def test_the_modal_analysis_s_sweep_energies_and_first_order_change():
    """On the shipped set: the rack positions 0 to the travel in 16 steps; each mode's
    kinetic-energy shares m phi^2 / sum m phi^2 of its shape; each named mode's sweep the
    sweep's frequency nearest its centre frequency (its own at the centre); the energy
    analysis at the centre, its strain less kinetic share twice d ln f/d ln(1/G^2); its
    first-order change exp(d ln(G(0)^2/G(end)^2)) - 1 with the rack gain of the mechanism;
    the variable ratio by default, the constant one with the centre gain at the ends."""
    from rig_plant_models.hps_variable_ratio.modal import (
        analysis,
        mechanism,
        modes,
        ratio_sensitivity,
    )
    s = setup(None)
    travel = s.plant.rack.travel_m
    p, pc = mechanism(s), mechanism(s, variable_ratio=False)
    mp = hm.MechParam
    assert p[mp.GAIN_END] != p[mp.GAIN_CENTRE] and pc[mp.GAIN_END] == pc[mp.GAIN_CENTRE]
    f, shapes, energy, m = modes(p, 0.0)
    np.testing.assert_allclose(energy, m[:, None] * shapes ** 2
                               / (m[:, None] * shapes ** 2).sum(axis=0), rtol=1e-12)
    r = analysis(s)
    assert r["patches"] == "free" and analysis(s, held=True)["patches"] == "held"
    xs = r["rack_positions_m"]
    assert len(xs) == 16 and xs[0] == 0.0 and xs[-1] == pytest.approx(travel, rel=1e-15)
    gain = [hm.rack_gain(x, p[hm.MechParam.GAIN_CENTRE], p[hm.MechParam.GAIN_END], p[hm.MechParam.GAIN_X1],
                         p[hm.MechParam.GAIN_X2]) for x in (0.0, travel)]
    for _name, mode in r["variable"]["named"].items():
        i = int(np.argmin(np.abs(f - mode["centre_hz"])))
        assert mode["sweep_hz"][0] == mode["centre_hz"]
        for k, fk in enumerate(mode["sweep_hz"]):
            sweep = np.array(r["variable"]["sweep_hz"][k])
            assert fk == sweep[np.argmin(np.abs(sweep - mode["centre_hz"]))]
        e = mode["energy_centre"]
        assert e == {**ratio_sensitivity(p, 0.0, shapes[:, i], f[i]),
                     "first_order_change_percent": e["first_order_change_percent"]}
        d = e["d_ln_f_d_ln_inv_gain_squared"]
        assert e["rack_strain_share"] - e["rack_kinetic_share"] == pytest.approx(2 * d,
                                                                                 rel=1e-12)
        assert e["first_order_change_percent"] == pytest.approx(
            100 * math.expm1(d * math.log(gain[0] ** 2 / gain[1] ** 2)), rel=1e-12)
    assert "energy_centre" not in r["constant"]["named"]["mode 1"]
    # a shape with nothing behind the mesh: the ratio cannot move it (d = 0 exactly)
    still = np.zeros(12)
    still[[hm.Q_SW, hm.Q_C]] = [1.0, -0.4]
    e = ratio_sensitivity(p, 0.0, still, 20.0)
    assert e["d_ln_f_d_ln_inv_gain_squared"] == 0.0 and e["towards_the_ends"] == "holds"


def test_the_modal_text_shows_the_json_s_figures_and_the_paper_s():
    """Every figure of the text is the JSON's at its printed precision; the paper's figures
    are its Sec. 5 values, typed here: mode 1 7.18 -> 7.34 Hz (+2.2 %), mode 2 87.07 ->
    82.31 Hz (-5.5 %); the energy lines only for the variable ratio."""
    from rig_plant_models.hps_variable_ratio.modal import analysis, text
    r = analysis(setup(None))
    out = text(r)
    assert out.count("[paper: 7.18 -> 7.34 Hz (+2.2 %)") == 2
    assert out.count("[paper: 87.07 -> 82.31 Hz (-5.5 %)") == 2
    for label in ("variable", "constant"):
        v = r[label]
        assert f"{label} ratio: centre " + " ".join(f"{x:.2f}" for x in v["centre_hz"]) + " Hz" \
            in out
        assert " ".join(f"{x:.2f}" for x in v["end_hz"]) + " Hz" in out
        for name, mode in v["named"].items():
            dom = ", ".join(f"{c} {round(100 * sh)} %" for c, sh in mode["dominant_centre"])
            assert (f"{name}: {mode['centre_hz']:.2f} -> {mode['end_hz']:.2f} Hz "
                    f"({mode['change_percent']:+.1f} %), MAC centre-end "
                    f"{mode['mac_centre_end']:.3f}; dominant: {dom}") in out
    lines = [ln for ln in out.splitlines() if "rack side at the centre" in ln]
    assert len(lines) == 2
    for ln, mode in zip(lines, r["variable"]["named"].values()):
        e = mode["energy_centre"]
        assert f"strain {100 * e['rack_strain_share']:.1f} %, kinetic " \
               f"{100 * e['rack_kinetic_share']:.1f} %" in ln
        assert f"(first order {e['first_order_change_percent']:+.1f} %)" in ln


def test_the_modal_figures_plot_the_sweeps_and_the_shapes(tmp_path):
    """The figures' data, not their pixels: the sweeps against the rack position in mm,
    both ratios; the shapes as one bar per coordinate, named; the two PNGs at 100 dpi."""
    import matplotlib.image as mpimg
    import matplotlib.pyplot as plt

    from rig_plant_models.hps_variable_ratio.modal import (
        analysis,
        modes_figure,
        plot,
        shapes_figure,
    )
    r = analysis(setup(None))
    fig = modes_figure(r)
    assert len(fig.axes) == 2
    for ax, name in zip(fig.axes, ("mode 1", "mode 2")):
        paper = {"mode 1": "7.18 -> 7.34 Hz", "mode 2": "87.07 -> 82.31 Hz"}[name]
        assert ax.get_title() == f"{name} (paper: {paper})"
        lines = ax.get_lines()
        assert [ln.get_label() for ln in lines] == ["variable ratio", "constant ratio"]
        for ln, label in zip(lines, ("variable", "constant")):
            np.testing.assert_array_equal(ln.get_xdata(), np.array(r["rack_positions_m"]) * 1e3)
            np.testing.assert_array_equal(ln.get_ydata(), r[label]["named"][name]["sweep_hz"])
    plt.close(fig)
    fig = shapes_figure(r)
    assert len(fig.axes) == 2
    assert fig.axes[0].get_shared_x_axes().joined(fig.axes[0], fig.axes[1])
    for ax, name in zip(fig.axes, ("mode 1", "mode 2")):
        heights = [b.get_height() for b in ax.patches]
        assert heights == r["variable"]["named"][name]["shape_centre"]
    assert [t.get_text() for t in fig.axes[1].get_xticklabels()] == list(hm.COORDINATES)
    plt.close(fig)
    plot(r, tmp_path)
    assert mpimg.imread(tmp_path / "hps_modes.png").shape[:2] == (400, 1100)
    assert mpimg.imread(tmp_path / "hps_mode_shapes.png").shape[:2] == (600, 1000)


def test_the_modal_tool_s_command_line(tmp_path, capsys):
    """As a script and through rig analyze: --patches held holds them, --json is strict
    JSON, the default bench is the shipped one, --help names the analysis, a closed-centre
    option is refused by its name, a missing plot folder is one line and exit 2."""
    import json
    import subprocess
    import sys

    from rig.cli import main as rig_main
    from rig.errors import RigInputError
    from rig_plant_models.hps_variable_ratio import modal
    done = subprocess.run([sys.executable, str(ROOT / "plant_models/hps_variable_ratio/modal.py"), "--json",
                           "--patches", "held"], capture_output=True, text=True, cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    assert json.loads(done.stdout)["patches"] == "held"
    assert modal.main(["--json"]) == 0
    assert json.loads(capsys.readouterr().out)["patches"] == "free"
    with pytest.raises(SystemExit):
        modal.main(["--help"])
    assert modal.__doc__.splitlines()[0] in capsys.readouterr().out.replace("\n", " ")
    assert rig_main(["analyze", "--bench", str(CONFIG / "bench.toml"), "--patches", "held",
                     "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["patches"] == "held"
    s = setup(None)

    class Args:
        compare_replays, design_prefilter, ideal_spring = "x.mcap", None, None
        json, plot_dir, patches = True, None, "free"
    with pytest.raises(RigInputError, match=r"^--compare-replays: the closed-centre"):
        modal.run_analyze(s, Args)
    assert modal.main(["--plot-dir", str(tmp_path / "none")]) == 2
    err = capsys.readouterr().err.splitlines()
    assert len(err) == 1 and err[0].startswith("rig: --plot-dir:")


def test_the_supply_line_s_resistance_follows_the_oil_s_temperature():
    """At 40 deg C the fluid is its data sheet's 40 deg C viscosity (a point Walther's line
    goes through), so the lines' resistance is Hagen-Poiseuille's with that viscosity times
    the density; warmer it falls, colder it rises, as the viscosity does."""
    s = setup(None, **{"plant.oil.temperature_c": 40.0})
    sl, h, oil = s.plant.supply_line, s.plant.hydraulics, s.plant.oil
    mu = oil.viscosity_40c_cst * 1e-6 * h.oil_density_kg_m3
    r_40 = sum(128.0 * mu * e.length_m / (math.pi * e.diameter_m ** 4)
               for e in (sl.tube_pump, sl.hose, sl.tube_valve))
    from rig_plant_models.hps_variable_ratio import line_elements

    def resistance(temperature_c):
        t = setup(None, **{"plant.oil.temperature_c": temperature_c})
        return ladder(line_elements(t), oil_viscosity_pa_s(t), h.oil_density_kg_m3)[1].sum()
    assert resistance(40.0) == pytest.approx(r_40, rel=1e-9)
    assert resistance(0.0) > 2 * r_40 > 4 * resistance(100.0)
