"""The shared hydraulic laws (plant_models/hydraulics.py) against analytic or independent
solutions: the orifice in its laminar and turbulent regions and at the transition, the
check valve, the linearly implicit volume step against the exact solution of a volume
filled through a laminar restriction, and every branch of the spool's zero-order-hold
transition against scipy.linalg.expm."""
import math
from fractions import Fraction

import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.linalg import expm

from rig_plant_models.hydraulics import (
    check_valve_flow,
    effective_bulk_modulus,
    in_series,
    kept_volume_step,
    open_centre_area,
    open_centre_area_gradient,
    orifice_flow,
    ramp_area,
    smooth_coulomb,
    spool_transition,
    suction_valve_flow,
    volume_step,
    walther_viscosity_m2_s,
)
from tests.conftest import eq7_as_printed

CQ, RHO, PTR = 0.67, 870.0, 2.0e5
AREA = 1.0e-6


def turbulent(dp):
    return CQ * AREA * math.sqrt(2.0 * abs(dp) / RHO) * math.copysign(1.0, dp)


@pytest.mark.parametrize("dp", [2.0e5, 5.0e5, 1.0e7, -3.0e6, -2.0e5])
def test_turbulent_region_is_the_orifice_equation(dp):
    q, g = orifice_flow(AREA, dp, CQ, RHO, PTR)
    assert q == pytest.approx(turbulent(dp), rel=1e-12)
    # dq/ddp of the square-root law, by a central difference of the law itself
    h = 1.0
    assert g == pytest.approx((turbulent(dp + h) - turbulent(dp - h)) / (2 * h), rel=1e-6, abs=0)


@pytest.mark.parametrize("dp", [0.5, -0.5, 3.0, -3.0])
def test_the_flow_s_sign_is_the_pressure_difference_s_at_any_transition(dp):
    """A transition of 0.1 Pa (a nearly pure square-root law): half a pascal either way is
    turbulent, and the flow goes the way the difference pushes it."""
    q, _ = orifice_flow(AREA, dp, CQ, RHO, 0.1)
    assert q == pytest.approx(turbulent(dp), rel=1e-12)


@pytest.mark.parametrize("dp", [0.0, 1.0, 5.0e4, -1.5e5, 1.999e5])
def test_laminar_region_is_linear_and_meets_the_turbulent_law_at_the_transition(dp):
    q, g = orifice_flow(AREA, dp, CQ, RHO, PTR)
    slope = turbulent(PTR) / PTR                     # the line through 0 and the transition
    assert q == pytest.approx(slope * dp, rel=1e-12, abs=1e-18)
    assert g == pytest.approx(slope, rel=1e-12, abs=0)
    q_below, _ = orifice_flow(AREA, PTR * (1 - 1e-12), CQ, RHO, PTR)
    q_at, _ = orifice_flow(AREA, PTR, CQ, RHO, PTR)
    assert q_below == pytest.approx(q_at, rel=1e-9)  # continuous there


def test_check_valve_passes_forward_flow_only():
    assert check_valve_flow(AREA, -1.0e6, CQ, RHO, PTR) == (0.0, 0.0)
    assert check_valve_flow(AREA, 0.0, CQ, RHO, PTR) == (0.0, 0.0)
    q, g = check_valve_flow(AREA, 1.0e6, CQ, RHO, PTR)
    assert (q, g) == orifice_flow(AREA, 1.0e6, CQ, RHO, PTR) and q > 0


def test_the_check_valve_opens_at_any_forward_difference_and_the_clamp_is_at_zero():
    """Half a pascal forward passes the laminar flow; a volume drained to 0.5 Pa keeps it,
    one drained to -0.5 Pa is clamped at 0 (h = 1, no conductance: p_new = p + q)."""
    q, g = check_valve_flow(AREA, 0.5, CQ, RHO, PTR)
    assert q == pytest.approx(0.5 * turbulent(PTR) / PTR, rel=1e-12) and q > 0
    assert volume_step(1.0, -0.5, 0.0, 1.0) == 0.5
    assert volume_step(0.5, -1.0, 0.0, 1.0) == 0.0


def test_ramp_area_closed_linear_full_and_symmetric():
    assert ramp_area(0.1, 0.2, 0.5, 3.0) == 0.0
    assert ramp_area(0.35, 0.2, 0.5, 3.0) == pytest.approx(1.5)
    assert ramp_area(-0.35, 0.2, 0.5, 3.0) == pytest.approx(1.5)
    assert ramp_area(0.9, 0.2, 0.5, 3.0) == 3.0


def test_volume_step_converges_to_the_exact_filling_of_a_volume():
    """A volume V filled from a supply p_s through a laminar restriction g:
    dp/dt = beta/V * g (p_s - p), p(0) = 0, exactly p = p_s (1 - exp(-t/tau)),
    tau = V/(beta g). The linearly implicit step is first order: the error falls by half
    when the step halves; at 100 steps per tau it is within 0.5 % of p_s."""
    beta, vol, g, ps = 1.0e9, 1.0e-4, 1.0e-11, 1.0e7
    tau = vol / (beta * g)
    t_end = 3 * tau
    errors = []
    for n in (300, 600, 1200):
        dt = t_end / n
        p = 0.0
        worst = 0.0
        for k in range(1, n + 1):
            p = volume_step(p, g * (ps - p), g, dt * beta / vol)
            worst = max(worst, abs(p - ps * (1 - math.exp(-k * dt / tau))))
        errors.append(worst / ps)
    assert errors[0] < 5e-3
    assert errors[1] / errors[0] == pytest.approx(0.5, abs=0.05)
    assert errors[2] / errors[1] == pytest.approx(0.5, abs=0.05)


def test_volume_step_clamps_at_zero_absolute_pressure():
    # a volume emptied faster than it can be: the step would go negative; it cavitates at 0
    assert volume_step(1.0e5, -1.0e-3, 0.0, 1.0e9) == 0.0          # 1e5 - 1e6 Pa: clamped
    assert volume_step(1.0e5, -1.0e-9, 0.0, 1.0e6) == pytest.approx(1.0e5 - 1.0e-3)


@pytest.mark.parametrize("p, q, g, h", [(50e5, 2e-5, 3e-11, 2e4), (50e5, -2e-5, 3e-11, 2e4),
                                        (3e5, -1e-4, 1e-11, 1e10), (0.0, 0.0, 1e-11, 1e6),
                                        (0.0, -1e-4, 1e-11, 1e10), (2e5, 1e-5, 1e-11, 0.0)])
def test_the_kept_volume_step_accounts_for_every_drop_of_its_inflow(p, q, g, h):
    """Its pressure is volume_step's; the stored oil is V/beta dp with V/beta = dt/h; the
    unstored share is what the step's own algebra leaves out, q - dp/h with the unclamped
    dp = h q/(1 + h g); the cavitated oil is what the clamp adds to reach zero, V/beta
    times the pressure it would have gone below zero by (nothing where it did not). And a
    volume whose h is 0 (a diverging plant's, its volume unbounded) stores its inflow
    without a division by zero: the plant's divergence check is left to see it."""
    dt = 1e-4
    s0 = dt * abs(q) * np.array([0.5, -0.25, 0.125])   # the slots, already kept
    ulps = 4e-16 * np.abs(s0) + 1e-30                  # a sum keeps a few ulp of them
    x = np.array([p, 7.0, *s0])                  # the pressure, a neighbour, the slots
    kept_volume_step(x, 0, 2, q, g, dt, h)
    assert x[0] == volume_step(p, q, g, h)
    assert x[1] == 7.0                            # the other slots untouched
    # the references in exact rational arithmetic (in floats, dp of a 50 bar volume keeps
    # only nine digits): dp = h q/(1 + h g) unclamped, -p clamped
    qf, hf, gf, pf, dtf = Fraction(q), Fraction(h), Fraction(g), Fraction(p), Fraction(dt)
    clamped = pf + hf * qf / (1 + hf * gf) < 0
    stored = -pf * dtf / hf if clamped else dtf * qf / (1 + hf * gf)   # V/beta dp, dt/h dp
    assert x[2] - s0[0] == pytest.approx(float(stored), rel=1e-12, abs=ulps[0])
    unstored = dtf * qf * hf * gf / (1 + hf * gf)                    # q - dp/h unclamped
    assert x[3] - s0[1] == pytest.approx(float(unstored), rel=1e-12, abs=ulps[1])
    cavitated = -(pf + hf * qf / (1 + hf * gf)) * dtf / hf if clamped else 0
    assert x[4] - s0[2] == pytest.approx(float(cavitated), rel=1e-12, abs=ulps[2])
    # the identity the oil ledger rests on: dt q = stored + unstored - cavitated
    assert (x[2] - s0[0]) + (x[3] - s0[1]) - (x[4] - s0[2]) == pytest.approx(dt * q, rel=1e-12,
                                                                             abs=1e-24)


@pytest.mark.parametrize("damping", [0.3, 0.7, 1.0, 1.0 + 1e-10, 1.5, 4.0])
@pytest.mark.parametrize("natural_hz, dt", [(100.0, 1e-4), (500.0, 1e-5), (50.0, 1e-3)])
def test_every_spool_branch_is_the_exact_zoh_step(damping, natural_hz, dt):
    w = 2 * math.pi * natural_hz
    a = np.array([[0.0, 1.0], [-w * w, -2 * damping * w]])
    b = np.array([0.0, w * w])
    phi, gamma = spool_transition(natural_hz, damping, dt)
    # the exact zero-order hold: [[Phi, Gamma], [0, 1]] = expm([[A, b], [0, 0]] dt)
    m = np.zeros((3, 3))
    m[:2, :2], m[:2, 2] = a, b
    e = expm(m * dt)
    np.testing.assert_allclose(phi, e[:2, :2], rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(gamma, e[:2, 2], rtol=1e-9, atol=1e-12)


def test_the_spool_step_follows_the_ode_over_many_steps():
    """Twenty steps of the transition against scipy's integrator of x'' = w^2 (u - x) -
    2 d w x' with u = 1 held (an independent solution by another method)."""
    natural_hz, d, dt = 80.0, 0.6, 2.5e-4
    w = 2 * math.pi * natural_hz
    phi, gamma = spool_transition(natural_hz, d, dt)
    x = np.zeros(2)
    for _ in range(20):
        x = phi @ x + gamma * 1.0
    sol = solve_ivp(lambda t, y: [y[1], w * w * (1.0 - y[0]) - 2 * d * w * y[1]],
                    (0.0, 20 * dt), [0.0, 0.0], rtol=1e-11, atol=1e-13)
    np.testing.assert_allclose(x, sol.y[:, -1], rtol=1e-7, atol=1e-9)


def test_volume_step_is_stable_at_steps_far_beyond_the_volume_s_time_constant():
    """The linearly implicit step p1 = p0 + h q / (1 + h g) at h g = 50 (a step fifty
    times the filling time constant): never past the supply pressure, monotonic, where
    explicit Euler would jump to 50 p_s and diverge."""
    _beta, _vol, g, ps = 1.0e9, 1.0e-4, 1.0e-11, 1.0e7
    h = 50.0 / g                                   # dt beta / V with h g = 50
    p, seen = 0.0, []
    for _ in range(10):
        p_new = volume_step(p, g * (ps - p), g, h)
        assert p_new == pytest.approx(p + h * g * (ps - p) / (1 + h * g), rel=1e-12)
        assert p <= p_new <= ps
        p = p_new
        seen.append(p)
    assert seen[0] == pytest.approx(ps * 50 / 51, rel=1e-12)
    assert seen[-1] == pytest.approx(ps, rel=1e-12)


# --- the open-centre valve's edge and the smooth Coulomb friction ------------------------------
# a plausible edge: 8 mm^2 at centre, 0.02 mm^2 of leakage closed, 20 mm^2 fully open, closing
# over 1.5 Nm of torsion-bar torque, a 0.5 mm^2 corner at the full opening
EDGE = dict(area_centre_m2=8e-6, area_min_m2=2e-8, area_max_m2=2e-5, closing_torque_nm=1.5,
            softness_m2=5e-7)


def edge(t):
    return open_centre_area(t, *EDGE.values())


@pytest.mark.parametrize("torque", [0.0, 0.4, 1.5, 4.0, 12.0, 40.0])
def test_a_closing_edge_is_the_exponential_law_away_from_its_full_opening(torque):
    """A = A_min + (A_0 - A_min) exp(-T/T_c) where the full opening is far (its softplus
    corner then takes s ln(1 + e^-z) of the area, z = (A_max - A)/s >= 24 here: under 4e-11
    of A_min)."""
    law = EDGE["area_min_m2"] + (EDGE["area_centre_m2"] - EDGE["area_min_m2"]) \
        * math.exp(-torque / EDGE["closing_torque_nm"])
    assert edge(torque) == pytest.approx(law, rel=1e-9, abs=0)


@pytest.mark.parametrize("torque", [-0.5, -1.0, -1.37, -1.6, -3.0, -10.0])
def test_an_opening_edge_is_bounded_by_its_full_area_through_a_smooth_corner(torque):
    """Negative torque opens the edge: A is below both the exponential law and A_max, by at
    most s ln 2 (the softplus minimum's largest gap, where the two meet), and tends to A_max."""
    law = EDGE["area_min_m2"] + (EDGE["area_centre_m2"] - EDGE["area_min_m2"]) \
        * math.exp(-torque / EDGE["closing_torque_nm"])
    a, a_max, s = edge(torque), EDGE["area_max_m2"], EDGE["softness_m2"]
    assert a <= min(law, a_max)
    assert min(law, a_max) - a <= s * math.log(2.0) * (1 + 1e-12)
    if law > a_max + 40 * s:                     # deep in the full opening
        assert a == pytest.approx(a_max, rel=0, abs=s * math.exp(-40))


def test_the_edge_s_corner_meets_the_law_where_the_branches_switch():
    """The corner's formula gives way to the plain law at z = 30: both sides agree there to
    s e^-30 (1e-19 m^2)."""
    s = EDGE["softness_m2"]
    a_switch = EDGE["area_max_m2"] - 30 * s
    t = -EDGE["closing_torque_nm"] * math.log((a_switch - EDGE["area_min_m2"])
                                             / (EDGE["area_centre_m2"] - EDGE["area_min_m2"]))
    below, above = edge(t * (1 - 1e-9)), edge(t * (1 + 1e-9))
    assert below == pytest.approx(above, rel=1e-6)
    assert abs(edge(t) - a_switch) <= s * 1e-12 + 1e-9 * a_switch


@pytest.mark.parametrize("torque", [-10.0, -3.0, -1.6, -1.37, -1.0, 0.0, 0.7, 3.0, 12.0])
def test_the_edge_s_gradient_is_the_derivative_of_its_area(torque):
    """Against a central difference of open_centre_area (step 1e-5 Nm: truncation ~1e-10
    relative, rounding ~1e-11 of the area over the step)."""
    h = 1e-5
    numeric = (edge(torque + h) - edge(torque - h)) / (2 * h)
    assert open_centre_area_gradient(torque, *EDGE.values()) == pytest.approx(
        numeric, rel=1e-5, abs=1e-16)               # gradients are ~1e-6 m^2/Nm
    assert open_centre_area_gradient(torque, *EDGE.values()) <= 0.0    # closing with T


@pytest.mark.parametrize("v_over_scale", [-3.0, -1.0, -0.2, 0.0, 0.2, 1.0, 3.0, 30.0])
def test_smooth_coulomb_is_odd_bounded_and_tanh_shaped(v_over_scale):
    """F tanh(v/v_s): tanh written out as (e^2x - 1)/(e^2x + 1)."""
    f, vs = 120.0, 2e-3
    x = v_over_scale
    expected = f * math.expm1(2 * x) / (math.exp(2 * x) + 1)
    assert smooth_coulomb(f, x * vs, vs) == pytest.approx(expected, rel=1e-12, abs=1e-12)
    assert smooth_coulomb(f, -x * vs, vs) == -smooth_coulomb(f, x * vs, vs)
    assert abs(smooth_coulomb(f, x * vs, vs)) <= f


# --- invariants on every article's replay -----------------------------------------------------
# the lowest pressure a fluid can hold is zero absolute (it cavitates): the closed-centre rig
# and the HPS log pressures that are their absolute ones still (tank at zero); the end-stop
# unit and the wheel loader, on real oil, log gauge pressures (their plant.toml's
# atmosphere, 1 bar and 1.013 bar, below zero)
LOWEST_PA = {"closed_centre_ehps": 0.0, "wheel_loader_osp": -1.01325e5,
             "hps_variable_ratio": 0.0, "steering_unit_end_stop": -1.0e5}


@pytest.fixture(scope="module")
def article_replays(tmp_path_factory):
    from rig.config import SHIPPED_CONFIG, RigSetup, default_scenario
    from rig.logs.reader import read_log
    from rig.sim.replay import replay
    d = tmp_path_factory.mktemp("invariants")
    out = {}
    for article in LOWEST_PA:
        bench = SHIPPED_CONFIG / article / "bench.toml"
        setup = RigSetup(bench, default_scenario(bench))
        replay(setup, d / f"{article}.mcap")
        out[article] = (setup, read_log(d / f"{article}.mcap"))
    return out


@pytest.mark.parametrize("article", sorted(LOWEST_PA))
def test_no_pressure_below_zero_absolute_in_any_article(article_replays, article):
    setup, log = article_replays[article]
    if article in ("steering_unit_end_stop", "wheel_loader_osp"):
        assert setup.plant.oil.atmospheric_pressure_pa == pytest.approx(-LOWEST_PA[article])
    truth = log.channels["/plant/truth"]
    fields = [f for f in truth.fields if f.endswith("_pa")]
    assert fields
    for f in fields:
        lowest = min(p[f] for p in truth.payloads)
        assert lowest >= LOWEST_PA[article] - 1e-6, f"{f}: {lowest / 1e5:.2f} bar"


def test_the_effective_bulk_modulus_is_eq_7():
    """Against eq 7 evaluated here over 1-300 bar (absolute), at 0.1 and 1 % of air; its
    limits: the oil's own modulus without air, oil and air compliances in series at p0,
    and the air compressed into stiffness as the pressure rises (within a tenth of the
    oil's by 300 bar)."""
    b0, n, p0 = 1.6e9, 1.4, 1.0e5
    p = np.geomspace(1.0e5, 3.0e7, 60)
    for a in (0.001, 0.01):
        got = np.array([effective_bulk_modulus(x, b0, a, n, p0) for x in p])
        assert np.allclose(got, eq7_as_printed(p, b0, a, n, p0), rtol=1e-12)
        assert np.all(np.diff(got) > 0) and got[-1] > 0.9 * b0
        # at p0 oil and air compliances in series, 1/beta = (1-a)/b0 + a/(n p0)
        assert got[0] == pytest.approx(1.0 / ((1 - a) / b0 + a / (n * p0)), rel=1e-12)
    assert effective_bulk_modulus(50e5, b0, 0.0, n, p0) == pytest.approx(b0, rel=1e-12)
    # under 1 kPa the air's volume would diverge: held there
    assert effective_bulk_modulus(0.0, b0, 0.005, n, p0) == \
        effective_bulk_modulus(1.0e3, b0, 0.005, n, p0)
    assert in_series(2.0e9, 2.0e9) == pytest.approx(1.0e9, rel=1e-15)


def test_walther_viscosity_of_iso_vg_46():
    """ASTM D341's chart line through the grade's two points: 46 cSt at 40 deg C and
    6.8 at 100 exactly, and between and beyond them on log log (nu + 0.7) linear in
    log T, evaluated here; 20 deg C near the 130-140 cSt of the grade's data sheets."""
    nu = lambda t: walther_viscosity_m2_s(t, 46e-6, 6.8e-6) * 1e6  # noqa: E731
    assert nu(40.0) == pytest.approx(46.0, rel=1e-12)
    assert nu(100.0) == pytest.approx(6.8, rel=1e-12)
    z = lambda v: math.log10(math.log10(v + 0.7))  # noqa: E731
    slope = (z(6.8) - z(46.0)) / (math.log10(373.15) - math.log10(313.15))
    for t in (0.0, 20.0, 60.0, 80.0, 120.0):
        expected = 10 ** 10 ** (z(46.0) + slope * (math.log10(t + 273.15)
                                                   - math.log10(313.15))) - 0.7
        assert nu(t) == pytest.approx(expected, rel=1e-10)
    assert 125.0 < nu(20.0) < 145.0


def test_a_suction_valve_opens_at_its_cracking_pressure():
    """Shut while the port is less than the cracking pressure below the tank; from there
    the orifice law on the excess, continuous at the crack and growing with it."""
    area, crack, cq, rho, ptr = 2e-5, 0.3e5, 0.7, 870.0, 1e4
    tank = 2.0e5
    assert suction_valve_flow(area, tank, tank, crack, cq, rho, ptr) == (0.0, 0.0)
    assert suction_valve_flow(area, tank, tank - crack, crack, cq, rho, ptr) == (0.0, 0.0)
    q_just, _ = suction_valve_flow(area, tank, tank - crack - 1.0, crack, cq, rho, ptr)
    assert 0.0 < q_just < 1e-6
    q, g = suction_valve_flow(area, tank, 0.2e5, crack, cq, rho, ptr)
    dp = tank - 0.2e5 - crack
    assert q == pytest.approx(cq * area * math.sqrt(2 * dp / rho), rel=1e-12)
    assert g == pytest.approx(0.5 * q / dp, rel=1e-12)
    assert suction_valve_flow(area, tank, 5e5, crack, cq, rho, ptr) == (0.0, 0.0)   # no back flow
