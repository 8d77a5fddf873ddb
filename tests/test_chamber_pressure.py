"""The closed-centre chamber pressure loop (controllers/closed_centre_ehps/pressure.py) on its
own, against independent constructions: its constants against eq 13's definitions; its
per-sample law against scipy's bilinear discretisation of eq 13's G_ctrl(s), at an operating
point where the adaptive K^_q and K^_c of eq 30-35 stay constant (chamber at half the supply
pressure, neither valve clipped: the openings' sum stays twice the bias, so K^_c does not
move); the valves' clipping and the held integral against their definitions.

The state and parameter arrays are used at offsets other than 0, as the rig controller's
kernel uses them (its chambers sit behind the load loop's and the pre-filter's)."""
import math

import numpy as np
import pytest
from scipy import signal

from rig_controllers.closed_centre_ehps.pressure import (
    N_CHAMBER_STATE,
    ChamberParam,
    ChamberPressureController,
    ChamberState,
    chamber_estimates,
    chamber_pressure_step,
)

# the closed-centre rig's numbers (Table I; bench.toml's [pressure_loop]); the servo valve's
# area is a plausible 1 mm^2
DT, V, BETA, RHO, CQ, AREA, PS = 1e-3, 1.02e-4, 8.7e8, 850.0, 0.67, 1.0e-6, 2.0e7
FC, ALPHA, WV_HZ, BIAS = 60.0, 0.3, 150.0, 0.005
S_AT, P_AT = 3, 5              # where the chamber's state and parameters start in the arrays


def controller(gamma=0.0):
    return ChamberPressureController(
        dt_s=DT, crossover_hz=FC, gamma=gamma, alpha=ALPHA, valve_natural_hz=WV_HZ,
        chamber_volume_m3=V, bulk_modulus_pa=BETA, supply_pressure_pa=PS, flow_coefficient=CQ,
        oil_density_kg_m3=RHO, valve_area_m2=AREA, valve_bias=BIAS)


def arrays(ctrl):
    """The chamber's state and parameters at S_AT and P_AT, with other values around them
    (four after each: an offset subtracted instead of added lands there, not on a slot of
    the chamber's own)."""
    s = np.full(S_AT + N_CHAMBER_STATE + 4, -7.0)
    s[S_AT:S_AT + N_CHAMBER_STATE] = ctrl.initial_state()
    c = np.concatenate(([3.0] * P_AT, ctrl.parameters(), [11.0] * 4))
    return s, c


def tustin(num, den):
    b, a, _ = signal.cont2discrete((num, den), DT, method="bilinear")
    return np.ravel(b), np.ravel(a)


K_FLOW = CQ * AREA * math.sqrt(2.0 / RHO)
WV = 2.0 * math.pi * WV_HZ


def test_the_constants_are_eq_13_s_definitions():
    c = controller(gamma=0.25).parameters()
    b, a = tustin([1.0 / WV, 1.0], [ALPHA / WV, 1.0])           # (s/w_v + 1)/(a s/w_v + 1)
    cp = ChamberParam
    expected = {cp.KP0: 2.0 * math.pi * FC * V / BETA, cp.GAMMA: 0.25, cp.CAPACITANCE: V / BETA,
                cp.SUPPLY: PS, cp.K_FLOW: K_FLOW, cp.BIAS: BIAS, cp.X_LIMIT: 1.0 - BIAS,
                cp.LEAD_B0: b[0], cp.LEAD_B1: b[1], cp.LEAD_A1: a[1], cp.DT: DT}
    for index, value in expected.items():
        assert c[index] == pytest.approx(value, rel=1e-12, abs=0), index
    assert 0.0 < c[ChamberParam.P_FLOOR] < 0.01 * PS          # a floor under the estimates' roots
    assert len(c) == 12


def test_the_loop_starts_at_rest_with_both_valves_at_their_bias():
    state = controller().initial_state()
    assert state == [0.0, 0.0, 0.0, BIAS, BIAS, 0.0, 0.0]
    assert len(state) == N_CHAMBER_STATE


@pytest.mark.parametrize("gamma", [0.0, 0.2])
def test_the_per_sample_law_is_the_bilinear_eq_13_where_the_estimates_hold(gamma):
    p = 0.5 * PS
    r = math.sqrt(p)
    kq = K_FLOW * 2.0 * r                                      # (30)+(31) at ps - p = p
    kc = K_FLOW * 2.0 * BIAS / (2.0 * r)                       # (34)+(35), openings sum 2 bias
    tau_c = (V / BETA) / kc
    kp0 = 2.0 * math.pi * FC * V / BETA
    # eq 13's two sections, each discretised by scipy and run in cascade (the product
    # expanded into one second-order polynomial pair loses ~1e-9 to cancellation: its pole
    # at tau_c = 2.3 s is 2300 periods long)
    b1, a1 = tustin([tau_c, 1.0], [tau_c, gamma])
    b2, a2 = tustin([1.0 / WV, 1.0], [ALPHA / WV, 1.0])
    t = np.arange(300) * DT
    e = 4e3 * (np.sin(2 * np.pi * 7 * t) + 0.5 * np.sin(2 * np.pi * 43 * t + 0.3)
               + 0.3 * np.sin(2 * np.pi * 180 * t + 1.1))     # Pa: keeps |u| below the bias
    u_ref = kp0 / kq * signal.lfilter(b2, a2, signal.lfilter(b1, a1, e))
    assert np.max(np.abs(u_ref)) < BIAS and np.max(np.abs(u_ref)) > 0.3 * BIAS

    s, c = arrays(controller(gamma))
    before, after = s[:S_AT].copy(), s[S_AT + N_CHAMBER_STATE:].copy()
    u, kqs, kcs = [], [], []
    for ek in e:
        x_in, x_out = chamber_pressure_step(s, S_AT, c, P_AT, p + ek, p)
        assert x_in + x_out == pytest.approx(2.0 * BIAS, rel=1e-12)
        assert (s[S_AT + ChamberState.X_IN], s[S_AT + ChamberState.X_OUT]) == (x_in, x_out)
        u.append(0.5 * (x_in - x_out))
        kqs.append(s[S_AT + ChamberState.KQ])
        kcs.append(s[S_AT + ChamberState.KC])
    # the same rational arithmetic in double precision, in different orders and forms
    # (measured: 3.4e-13 of the largest opening over the 300 samples)
    assert np.max(np.abs(np.array(u) - u_ref)) <= 1e-11 * np.max(np.abs(u_ref))
    assert kqs == pytest.approx([kq] * len(e), rel=1e-12)
    assert kcs == pytest.approx([kc] * len(e), rel=1e-9, abs=0)
    assert list(s[:S_AT]) == list(before) and list(s[S_AT + N_CHAMBER_STATE:]) == list(after)


def test_one_valve_closes_at_zero_when_the_opening_exceeds_the_bias():
    """A first sample's opening is the first coefficient of the bilinear eq 13 times the
    error: over the bias, the meter-out valve closes (0, not negative)."""
    p = 0.5 * PS
    r = math.sqrt(p)
    kq, kc = K_FLOW * 2.0 * r, K_FLOW * BIAS / r
    tau_c, kp0 = (V / BETA) / kc, 2.0 * math.pi * FC * V / BETA
    b0 = kp0 / kq * tustin([tau_c, 1.0], [tau_c, 0.0])[0][0] \
        * tustin([1.0 / WV, 1.0], [ALPHA / WV, 1.0])[0][0]
    for sign in (1.0, -1.0):
        e = sign * 1.0e5                                      # 1 bar
        u = b0 * e
        assert BIAS < abs(u) < 1.0 - BIAS
        s, c = arrays(controller())
        x_in, x_out = chamber_pressure_step(s, S_AT, c, P_AT, p + e, p)
        want = (BIAS + u, 0.0) if sign > 0 else (0.0, BIAS - u)
        assert (x_in, x_out) == pytest.approx(want, rel=1e-12, abs=0)


@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_saturated_the_opening_is_full_and_the_integral_is_held(sign):
    """An error far beyond what the valves can answer (100 bar: twice the full opening on the
    first sample): meter-in fully open and meter-out
    closed (or the other way round), cycle after cycle, and the first section's integral
    held where it was (conditional integration): no wind-up to unwind when the error turns."""
    p = 0.5 * PS
    s, c = arrays(controller())
    held = []
    for _ in range(20):
        out = chamber_pressure_step(s, S_AT, c, P_AT, p + sign * 100e5, p)
        assert out == ((1.0, 0.0) if sign > 0 else (0.0, 1.0))
        held.append(s[S_AT + ChamberState.SECTION_Y])
    assert held == [0.0] * 20
    # the error reversed: the opening leaves the saturation on the next sample
    out = chamber_pressure_step(s, S_AT, c, P_AT, p - sign * 100e5, p)
    assert out == ((0.0, 1.0) if sign > 0 else (1.0, 0.0))


@pytest.mark.parametrize("key,value,ok", [
    ("gamma", 0.0, True), ("gamma", 0.999, True), ("gamma", 1.0, False),
    ("gamma", -0.1, False), ("gamma", 1.5, False),
    ("alpha", 1.0, True), ("alpha", 1e-3, True), ("alpha", 0.0, False),
    ("alpha", -0.5, False), ("alpha", 1.5, False)])
def test_gamma_and_alpha_are_held_to_their_ranges(key, value, ok):
    """gamma in [0, 1) (1 would cancel the first section's pole-zero pair: no integral
    action left); alpha in (0, 1] (the lead's pole at or above its zero)."""
    kw = dict(dt_s=DT, crossover_hz=FC, gamma=0.0, alpha=ALPHA, valve_natural_hz=WV_HZ,
              chamber_volume_m3=V, bulk_modulus_pa=BETA, supply_pressure_pa=PS,
              flow_coefficient=CQ, oil_density_kg_m3=RHO, valve_area_m2=AREA,
              valve_bias=BIAS)
    kw[key] = value
    if ok:
        ChamberPressureController(**kw)
    else:
        with pytest.raises(ValueError, match=key):
            ChamberPressureController(**kw)


def test_the_settings_are_keyword_only():
    with pytest.raises(TypeError):
        ChamberPressureController(DT, FC, 0.0, ALPHA, WV_HZ, V, BETA, PS, CQ, RHO, AREA, BIAS)


def test_the_estimates_take_a_negative_opening_as_closed():
    for x_in, x_out in ((-0.2, 0.3), (0.3, -0.2), (-0.1, -0.4)):
        closed = (max(x_in, 0.0), max(x_out, 0.0))
        assert chamber_estimates(80e5, x_in, x_out, PS, K_FLOW, 1e4) == \
            chamber_estimates(80e5, *closed, PS, K_FLOW, 1e4)


def test_an_empty_chamber_s_estimates_are_taken_at_the_floor():
    """At 0 Pa the square root of eq 31 and 35 would vanish: the step evaluates eq 30-35 at
    its floor parameter instead (K^_q = k (sqrt(p_s - f) + sqrt(f)))."""
    s, c = arrays(controller())
    floor = c[P_AT + ChamberParam.P_FLOOR]
    chamber_pressure_step(s, S_AT, c, P_AT, 0.0, 0.0)
    assert s[S_AT + ChamberState.KQ] == pytest.approx(
        K_FLOW * (math.sqrt(PS - floor) + math.sqrt(floor)), rel=1e-12)
    assert s[S_AT + ChamberState.KC] == pytest.approx(
        K_FLOW * BIAS * (0.5 / math.sqrt(PS - floor) + 0.5 / math.sqrt(floor)), rel=1e-12)


def test_with_both_valves_closed_the_first_section_is_an_integrator_of_a_long_time():
    """K^_c = 0 (neither valve open) would make tau_c = V/(beta K^_c) infinite: it is held at
    V/(beta 1e-16), 1,170 s, so the first section adds almost nothing to the first
    sample's opening, which is the lead-lag's alone: checked against scipy's bilinear
    sections at that tau_c."""
    p = 0.5 * PS
    s, c = arrays(controller())
    s[S_AT + ChamberState.X_IN] = s[S_AT + ChamberState.X_OUT] = 0.0
    e = 1e3
    x_in, x_out = chamber_pressure_step(s, S_AT, c, P_AT, p + e, p)
    assert s[S_AT + ChamberState.KC] == 0.0
    kq = K_FLOW * 2.0 * math.sqrt(p)
    tau_c = (V / BETA) / 1e-16
    b0 = tustin([tau_c, 1.0], [tau_c, 0.0])[0][0] * tustin([1.0 / WV, 1.0],
                                                          [ALPHA / WV, 1.0])[0][0]
    u = 2.0 * math.pi * FC * V / BETA / kq * b0 * e
    assert (x_in, x_out) == pytest.approx((BIAS + u, BIAS - u), rel=1e-12, abs=0)
    assert s[S_AT + ChamberState.SECTION_U] == e
