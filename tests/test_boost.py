"""Boost curve (eq 5) and the open-centre linearisation (appendix) against independent
computations: the bridge's four orifice equations solved numerically, finite differences,
and the eq 8 coefficients as the paper writes them."""
import math

import numpy as np
import pytest
from scipy.optimize import fsolve

from rig_controllers.closed_centre_ehps import valve as cc_valve
from tests.conftest import make_setup


@pytest.fixture(scope="module")
def valves():
    s = make_setup()
    return s, cc_valve(s, "original"), cc_valve(s, "flat")


def _bridge_static(valve, torque, load_flow):
    """Solve the bridge edge by edge for (p_s, p_r, p_l) with the pump flow in and a given
    load flow, tank at 0: independent of eq 3-5's lumped form."""
    cq, rho, qp = valve.flow_coefficient, valve.oil_density_kg_m3, valve.pump_flow_m3_s
    a_open, a_close = valve.area(-torque), valve.area(torque)

    def q(a, dp):
        return cq * a * math.copysign(math.sqrt(2 * abs(dp) / rho), dp)

    def eqs(x):
        ps, pr, pl = x * 1e5
        return [(q(a_open, ps - pr) + q(a_close, ps - pl) - qp) * 1e4,
                (q(a_open, ps - pr) - q(a_close, pr) - load_flow) * 1e4,
                (q(a_close, ps - pl) - q(a_open, pl) + load_flow) * 1e4]
    guess = valve.operating_point(torque)
    sol = fsolve(eqs, [guess[0] / 1e5, 0.5 * (guess[0] + guess[1]) / 1e5,
                       0.5 * (guess[0] - guess[1]) / 1e5], xtol=1e-12)
    ps, pr, pl = sol * 1e5
    return ps, pr - pl


@pytest.mark.parametrize("torque", [0.0, 1.0, 2.5, 4.0, -3.0, 5.5])
@pytest.mark.parametrize("flow_ratio", [0.0, 0.2, -0.3])
def test_eq5_matches_bridge_solved_edge_by_edge(valves, torque, flow_ratio):
    _, orig, _ = valves
    ps, pl = _bridge_static(orig, torque, flow_ratio * orig.pump_flow_m3_s)
    assert orig.load_pressure(torque, flow_ratio) == pytest.approx(pl, rel=1e-6, abs=1.0)


def test_boost_curves_are_odd_monotone_and_flat_is_flatter(valves):
    _, orig, flat = valves
    torques = np.linspace(0, 8, 81)
    po = np.array([orig.load_pressure(t) for t in torques])
    pf = np.array([flat.load_pressure(t) for t in torques])
    assert np.all(np.diff(po) > 0) and np.all(np.diff(pf) > 0)
    assert orig.load_pressure(-3.0) == pytest.approx(-orig.load_pressure(3.0))
    # at equal pressure the flat curve has the lower boost gain
    for p_target in (20e5, 60e5, 100e5):
        to = np.interp(p_target, po, torques)
        tf = np.interp(p_target, pf, torques)
        go = orig.linearisation(to)["kq"] / orig.linearisation(to)["kc"]
        gf = flat.linearisation(tf)["kq"] / flat.linearisation(tf)["kc"]
        assert gf < 0.8 * go


@pytest.mark.parametrize("torque", [0.5, 2.0, 3.5, 5.0])
def test_linearised_boost_gain_is_the_slope_of_eq5(valves, torque):
    _, orig, _ = valves
    lin = orig.linearisation(torque)
    h = 1e-5
    slope_t = (orig.load_pressure(torque + h) - orig.load_pressure(torque - h)) / (2 * h)
    assert lin["kq"] / lin["kc"] == pytest.approx(slope_t, rel=1e-5)
    # the load-flow term of eq 8: dp_L/dq_l = -1/K_c
    dq = 1e-4 * orig.pump_flow_m3_s
    slope_q = (orig.load_pressure(torque, 1e-4) - orig.load_pressure(torque, -1e-4)) / (2 * dq)
    assert -1.0 / lin["kc"] == pytest.approx(slope_q, rel=1e-5)


@pytest.mark.parametrize("torque", [0.0, 2.0, 4.0, 5.5])
def test_time_constant_is_the_first_order_term_of_eq8(valves, torque):
    """Build the pressure response from the linearised equations (21)-(24) with
    python-control and read its low-frequency phase slope: tau = -dphi/domega at 0."""
    import control
    s, orig, _ = valves
    lin = orig.linearisation(torque)
    kc1, kc2, kq1, kq2 = lin["kc1"], lin["kc2"], lin["kq1"], lin["kq2"]
    beta = s.plant.hydraulics.bulk_modulus_pa
    v0 = 0.5 * s.plant.hydraulics.chamber_volume_m3
    vs = s.plant.open_centre.pump_volume_m3
    # states (P_s, P_l); (23): Vs/beta dP_s = -Q_s, (24): V0/beta dP_l = Q_l - Q_load
    a = [[-kc1 * beta / vs, -kc2 * beta / vs], [-kc2 * beta / v0, -kc1 * beta / v0]]
    b = [[-kq2 * beta / vs, 0.0], [kq1 * beta / v0, -beta / v0]]   # inputs: T_sw, Q_load
    sys = control.ss(a, b, [[0.0, 1.0]], [[0.0, 0.0]])
    g_flow = control.ss2tf(sys[0, 1])
    w = 1e-3
    resp = control.frequency_response(g_flow, [w])
    tau_phase = -float(np.unwrap(np.angle(np.atleast_1d(resp.complex).ravel()))[0] - math.pi) / w
    gain0 = float(np.real(control.dcgain(g_flow)))
    assert gain0 == pytest.approx(-1.0 / lin["kc"], rel=1e-6)          # eq 8: -1/K_c
    assert orig.pressure_time_constant(torque, v0, vs, beta) == pytest.approx(tau_phase, rel=1e-4)
    # the paper's delta_0 and omega_0 (appendix) give the same first-order term, once omega_0
    # carries beta squared (as written, the appendix omega_0 is not 1/s: a dropped beta)
    w0 = math.sqrt((kc1 ** 2 - kc2 ** 2) / (v0 * vs)) * beta
    d0 = 0.5 * kc1 / math.sqrt(kc1 ** 2 - kc2 ** 2) * (v0 + vs) / math.sqrt(v0 * vs)
    assert 2 * d0 / w0 - vs / (kc1 * beta) == pytest.approx(tau_phase, rel=1e-4)
    # and the open-centre system slows down as torque rises (Fig. 8)
    assert orig.pressure_time_constant(torque + 0.5, v0, vs, beta) > \
        orig.pressure_time_constant(torque, v0, vs, beta)
