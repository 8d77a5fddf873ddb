"""Linear analysis against independent computations, the paper's qualitative result, and
prediction against replay."""
import math

import control
import numpy as np
import pytest
from scipy import signal

from rig_controllers.closed_centre_ehps import valve as cc_valve
from rig_controllers.closed_centre_ehps.linear import (
    PAPER_CASES,
    LoopCase,
    SteeringLoopModel,
    design_prefilter,
    margins_from_response,
)
from tests.conftest import make_setup

OC_SYSTEM, OC_PREFILTER, LOWPASS, LOWPASS_FLAT = PAPER_CASES


@pytest.fixture(scope="module")
def model():
    return SteeringLoopModel(make_setup())


def test_a_margin_does_not_depend_on_what_the_model_was_asked_before():
    """The model builds its setup-only blocks once; a margin at a torque level is the same,
    to the bit, from a model asked every level and case before it and from a fresh one."""
    setup = make_setup()
    asked = SteeringLoopModel(setup)
    for case in PAPER_CASES:
        for t in asked.torque_levels(case, n=4):
            before = asked.margins(case, t)
            fresh = SteeringLoopModel(setup).margins(case, t)
            assert before.keys() == fresh.keys()
            for k, v in before.items():
                assert v == fresh[k] or (math.isnan(v) and math.isnan(fresh[k])), (case, t, k)


def test_open_centre_pressure_response_is_eq8(model):
    """H_T, H_Q from the state-space form of eq 21-24 against eq 8 written out with the
    appendix coefficients (omega_0 with beta squared) as plain polynomials in scipy."""
    valve = cc_valve(model.setup, "original")
    t = 3.0
    lin = valve.linearisation(t)
    kc1, kc2, kq1, kq2 = lin["kc1"], lin["kc2"], lin["kq1"], lin["kq2"]
    beta, v0, vs = model.beta, 0.5 * model.v, model.vs
    w0 = math.sqrt((kc1 ** 2 - kc2 ** 2) / (v0 * vs)) * beta
    d0 = 0.5 * kc1 / math.sqrt(kc1 ** 2 - kc2 ** 2) * (v0 + vs) / math.sqrt(v0 * vs)
    den = [1 / w0 ** 2, 2 * d0 / w0, 1.0]
    gain = kc1 / (kc1 ** 2 - kc2 ** 2)
    kq = kq1 * (1 + kq2 * kc2 / (kq1 * kc1))
    num_t = np.polymul([gain * kq], [vs / ((kc1 + kq2 * kc2 / kq1) * beta), 1.0])
    num_q = np.polymul([gain], [vs / (kc1 * beta), 1.0])
    w = np.logspace(0, 4, 200)
    _, ref_t = signal.freqs(num_t, den, worN=w)
    _, ref_q = signal.freqs(num_q, den, worN=w)
    h_t, h_q = model.open_centre_pressure(valve, t)
    got_t = np.ravel(control.frequency_response(h_t, w).complex)
    got_q = np.ravel(control.frequency_response(h_q, w).complex)
    np.testing.assert_allclose(got_t, ref_t, rtol=1e-6)
    np.testing.assert_allclose(got_q, ref_q, rtol=1e-6)


def test_pressure_loop_closed_loop_is_eq16(model):
    """G_c and G_q of eq 16 against the loop built here from the paper's blocks, evaluated
    at s = j w with numpy alone: eq 13's controller (perfect K^_q, K^_c: K^_q cancels the
    valve's K_q), eq 12's valve, the hold and transport delay as a (2,2) Pade written out,
    and the chamber 1/(K_c + C_s s) of eq 29; G_o their product (eq 15), G_c = G_o/(1 + G_o),
    G_q = 1/((K_c + C_s s)(1 + G_o)). Rounding only: rtol 1e-6."""
    kc = model.chamber_kc(80e5)
    cs = model.v / model.beta
    w = np.logspace(0, 4, 200)
    jw = 1j * w
    tau_c = cs / kc
    ctrl = model.kp0 * (tau_c * jw + 1) / (tau_c * jw + model.gamma) * \
        (jw / model.wv + 1) / (model.alpha / model.wv * jw + 1)                   # eq 13
    valve = 1 / (jw ** 2 / model.wv ** 2 + 2 * model.dv / model.wv * jw + 1)     # eq 12
    T = 0.5 * model.period + model.transport_delay
    delay = (1 - jw * T / 2 + (jw * T) ** 2 / 12) / (1 + jw * T / 2 + (jw * T) ** 2 / 12)
    chamber = 1 / (kc + cs * jw)                                                 # eq 29
    g_o = ctrl * valve * delay * chamber                                         # eq 15
    ref_c, ref_q = g_o / (1 + g_o), chamber / (1 + g_o)                          # eq 16
    gc, gq = model.pressure_closed_loop(kc)
    np.testing.assert_allclose(np.ravel(control.frequency_response(gc, w).complex), ref_c,
                               rtol=1e-6)
    np.testing.assert_allclose(np.ravel(control.frequency_response(gq, w).complex), ref_q,
                               rtol=1e-6)
    # gamma = 0: integral action. As w -> 0, G_o -> K_p0/(C_s s) (the first section's
    # integrator K_p0/(tau_c s) against the chamber), so 1 - G_c = 1/(1 + G_o) -> j w C_s/K_p0
    # (G_c(0) = 1) and G_q -> j w C_s/(K_c K_p0) (no static pressure drop under a load
    # flow); at 1e-3 rad/s the next terms are some 1e-5 relative: rtol 1e-3
    assert model.gamma == 0.0
    low_c = np.ravel(control.frequency_response(gc, [1e-3]).complex)[0]
    low_q = np.ravel(control.frequency_response(gq, [1e-3]).complex)[0]
    assert (1.0 - low_c) / 1e-3j == pytest.approx(cs / model.kp0, rel=1e-3)
    assert low_q / 1e-3j == pytest.approx(cs / (kc * model.kp0), rel=1e-3)


def test_margins_match_python_control(model):
    """Our frequency-response margins against control.stability_margins on the loop as one
    transfer function (open-centre system, ideal spring: well conditioned)."""
    spring = SteeringLoopModel(make_setup(), load="spring")
    for t in (1.0, 2.5, 4.0):
        loop = spring.steering_open_loop(OC_SYSTEM, t)
        gm, pm, _, wpc, wgc, _ = control.stability_margins(loop)
        ours = spring.margins(OC_SYSTEM, t)
        assert ours["amplitude_margin_db"] == pytest.approx(20 * math.log10(gm), abs=0.05)
        assert ours["phase_margin_deg"] == pytest.approx(pm, abs=0.2)
        assert ours["phase_crossover_hz"] == pytest.approx(wpc / (2 * math.pi), rel=0.01)
        closed = control.feedback(loop, 1)
        assert ours["stable"] == bool(np.all(np.real(control.poles(closed)) < 0))


def test_nyquist_count_on_a_known_unstable_loop():
    """A loop with a right-half-plane pole that the feedback stabilises, and one it does not."""
    w = np.logspace(-3, 4, 20000)
    s = 1j * w
    stabilised = 2.0 / (s - 1.0)          # 1 + L = 0 at s = -1
    not_stabilised = 0.5 / (s - 1.0)      # at s = +0.5
    assert margins_from_response(w, stabilised, open_loop_rhp_poles=1)["stable"]
    assert not margins_from_response(w, not_stabilised, open_loop_rhp_poles=1)["stable"]


@pytest.fixture(scope="module")
def ideal_model():
    """The lockstep ideal: no transport delay, the controller's hold alone."""
    return SteeringLoopModel(make_setup(**{"loop.transport_delay": "none"}))


def test_the_papers_qualitative_result(model, ideal_model):
    """The 50 Hz pre-filter loses its amplitude margin as the boost gain rises with torque;
    the open-centre pre-filter and the open-centre system keep it (above 1 dB without the
    bench's transport delay; the delay thins it to some 0.4 dB at 3-4 Nm, still stable);
    the flatter curve keeps it to a higher pressure than the original with the same
    filter."""
    def rows(case, m=model):
        return [m.margins(case, t) for t in m.torque_levels(case)]
    for case in (OC_SYSTEM, OC_PREFILTER):
        assert all(r["stable"] and r["amplitude_margin_db"] > 1.0
                   for r in rows(case, ideal_model))
        assert all(r["stable"] and r["amplitude_margin_db"] > 0.0 for r in rows(case))
    lp = rows(LOWPASS)
    assert lp[0]["stable"] and not lp[-1]["stable"] and not lp[-2]["stable"]
    valve, flat = cc_valve(model.setup, "original"), cc_valve(model.setup, "flat")

    def onset_bar(case, v):
        return min(v.load_pressure(r["torque_nm"]) for r in rows(case) if not r["stable"]) / 1e5
    assert onset_bar(LOWPASS_FLAT, flat) > 1.3 * onset_bar(LOWPASS, valve)
    # and a slower first-order pre-filter is what buys the margin back (Fig. 10)
    slow = LoopCase("5 Hz", prefilter="lowpass", break_hz=5.0)
    assert all(r["stable"] for r in rows(slow))


def test_designed_prefilter_keeps_the_margin_and_its_replay_is_stable(model, tmp_path):
    from rig.logs.reader import read_log
    from rig.logs.signals import OSCILLATION_THRESHOLD_BAR, load_pressure_oscillation
    from rig.sim.replay import replay
    f, worst_db, _ = design_prefilter(model, min_margin_db=3.0)
    assert f is not None and worst_db >= 3.0 - 1e-6
    faster = LoopCase("faster", prefilter="lowpass", break_hz=1.5 * f)
    rows = [model.margins(faster, t) for t in model.torque_levels(faster, n=12)]
    assert min(r["amplitude_margin_db"] if r["stable"] else -math.inf for r in rows) < 3.0
    setup = make_setup(**{"controller.prefilter": "lowpass", "controller.prefilter_break_hz": f})
    replay(setup, tmp_path / "designed.mcap")
    t, env, level = load_pressure_oscillation(read_log(tmp_path / "designed.mcap",
                                                       decode={"/rig/sensors"}))
    assert env[t > 0.3].max() < OSCILLATION_THRESHOLD_BAR and level.max() > 60


def test_prediction_agrees_with_replay_on_the_four_cases(tmp_path):
    """The lockstep ideal (no transport delay), where the linear analysis and the replay
    agree torque by torque. With the bench's delay the 50 Hz case's replay also oscillates
    at 10-19 bar, where the linear model is stable (README, fidelity)."""
    from rig_controllers.closed_centre_ehps.prediction import agreement, predict_and_replay
    from tests.conftest import BENCH, SINE
    rows = predict_and_replay(BENCH, SINE, tmp_path, extra=['loop.transport_delay="none"'])
    by_case = {}
    for r in rows:
        by_case.setdefault(r["case"], []).append(r)
    for case in (OC_SYSTEM, OC_PREFILTER, LOWPASS):
        reached = [r for r in by_case[case.name] if r["replay_stable"] is not None]
        assert len(reached) >= 4
        assert all(agreement(r) == "agree" for r in reached), case.name
    # the 50 Hz case is predicted and replayed unstable at its highest reached torques
    assert any(not r["linear_stable"] and r["replay_stable"] is False
               for r in by_case[LOWPASS.name])
    # flat curve: agreement up to the predicted onset; beyond it the replay shows the
    # oscillation growing (several times its low-torque level) but bounded below the
    # 1 bar threshold: the documented disagreement
    flat = [r for r in by_case[LOWPASS_FLAT.name] if r["replay_stable"] is not None]
    stable_part = [r for r in flat if r["linear_stable"]]
    unstable_part = [r for r in flat if not r["linear_stable"]]
    assert stable_part and all(r["replay_stable"] for r in stable_part)
    assert unstable_part
    base = max(r["replay_envelope_bar"] for r in stable_part[:2])
    assert all(r["replay_envelope_bar"] > 3 * base for r in unstable_part)


def test_analyze_cli_table_json_and_plots(tmp_path, capsys):
    import json

    from rig.cli import main
    assert main(["analyze", "--json"]) == 0
    rows = json.loads(capsys.readouterr().out)
    assert {r["case"] for r in rows} == {c.name for c in PAPER_CASES}
    assert main(["analyze", "--plot-dir", str(tmp_path)]) == 0
    for name in ("margins.png", "bode_60bar.png", "fig8_open_centre_pressure.png",
                 "fig9_open_centre_open_loop.png", "closed_centre_pressure_loop.png"):
        assert (tmp_path / name).read_bytes()[:4] == b"\x89PNG", name
