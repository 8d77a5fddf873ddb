"""Tustin primitives against scipy.signal."""
import math

import numpy as np
import pytest
from scipy import signal

from rig_controllers.discrete import (
    filtered_derivative,
    first_order_lowpass,
    lead_lag,
    pi_controller,
    second_order_lowpass,
    tustin,
    tustin_first_order,
)

DT = 1e-3


def _response(filt, u):
    return np.array([filt.step(float(x)) for x in u])


@pytest.mark.parametrize("make,num,den", [
    (lambda: first_order_lowpass(50.0, DT), [1.0], [1 / (2 * math.pi * 50), 1.0]),
    (lambda: second_order_lowpass(150.0, 0.7, DT), [1.0],
     [1 / (2 * math.pi * 150) ** 2, 2 * 0.7 / (2 * math.pi * 150), 1.0]),
    (lambda: lead_lag(0.01, 0.002, DT, gain=3.0), [0.03, 3.0], [0.002, 1.0]),
    (lambda: pi_controller(2.0, 40.0, DT), [2.0, 40.0], [1.0, 0.0]),
    (lambda: filtered_derivative(100.0, DT), [1.0, 0.0], [1 / (2 * math.pi * 100), 1.0]),
])
def test_step_response_matches_scipy_bilinear(make, num, den):
    u = np.random.default_rng(1).normal(size=300)
    bd, ad = signal.bilinear(num, den, fs=1 / DT)     # independent: scipy.signal.bilinear
    expected = signal.lfilter(bd, ad, u)
    np.testing.assert_allclose(_response(make(), u), expected, rtol=1e-9, atol=1e-9)


def test_closed_form_first_order_matches_cont2discrete():
    for b1, b0, a1, a0 in [(0.004, 1.0, 0.004, 0.0), (0.01, 1.0, 0.01, 0.05), (0.001, 2.0, 0.3, 1.0)]:
        nb0, nb1, na1 = tustin_first_order(b1, b0, a1, a0, DT)
        b, a = tustin([b1, b0], [a1, a0], DT)
        assert (nb0, nb1, na1) == pytest.approx((b[0], b[1], a[1]), rel=1e-12)


def test_lowpass_dc_gain_and_break_frequency():
    f = first_order_lowpass(50.0, DT)
    b, a = f.b, f.a
    w, h = signal.freqz(b, a, worN=[0.0, 2 * math.pi * 50 * DT])
    assert abs(h[0]) == pytest.approx(1.0)
    # bilinear warps frequency: |H| at 50 Hz is within 1 % of 1/sqrt(2) at fs = 1 kHz
    assert abs(h[1]) == pytest.approx(1 / math.sqrt(2), rel=0.01)


def test_reset_sets_steady_state():
    f = second_order_lowpass(20.0, 0.5, DT)
    f.reset(3.0)
    assert [f.step(3.0) for _ in range(5)] == pytest.approx([3.0] * 5)
    d = filtered_derivative(100.0, DT)
    d.reset(0.25)
    assert d.step(0.25) == pytest.approx(0.0, abs=1e-12)


def test_improper_transfer_function_refused():
    with pytest.raises(ValueError, match="improper"):
        tustin([1.0, 0.0, 0.0], [1.0, 1.0], DT)


def test_first_order_section_matches_scipy_with_fixed_coefficients():
    from rig_controllers.discrete import FirstOrderSection
    u = np.random.default_rng(3).normal(size=200)
    bd, ad = signal.bilinear([0.0, 0.7], [0.02, 0.05], fs=1 / DT)
    sec = FirstOrderSection(DT)
    got = [sec.step(float(x), 0.0, 0.7, 0.02, 0.05) for x in u]
    np.testing.assert_allclose(got, signal.lfilter(bd, ad, u), rtol=1e-9, atol=1e-12)


def test_clamp_holds_the_integral_only_when_winding_into_the_limit():
    from rig_controllers.discrete import clamp_holding_integral
    assert clamp_holding_integral(0.5, 1.0, 2.0, 1.0) == (0.5, 2.0)      # not saturated
    assert clamp_holding_integral(3.0, 1.0, 2.0, 1.0) == (1.0, 1.0)      # winding up: held
    assert clamp_holding_integral(3.0, 1.0, 0.5, 1.0) == (1.0, 0.5)      # unwinding: free
    assert clamp_holding_integral(-3.0, 1.0, -2.0, -1.0) == (-1.0, -1.0)
