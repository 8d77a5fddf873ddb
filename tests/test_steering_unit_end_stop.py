"""The steering unit at its end stop (article steering_unit_end_stop): the plant's parts
against independent solutions, the convergence of its results in the substep, and the
paper's statements that the model reproduces (the band, the right stop, A1314, the
mechanism, the friction and V2R sensitivity). The A10 results that do not reproduce are
reported in the README, not asserted here."""
import math

import numpy as np
import pytest
from scipy.optimize import fsolve

from rig.config import RigSetup
from rig.errors import RigInputError
from rig.logs.reader import read_log
from rig.sim.replay import replay
from rig.units import DEG
from rig_controllers.steering_unit_end_stop import torque_at
from rig_plant_models.steering_unit_end_stop import unit as esu
from rig_plant_models.steering_unit_end_stop.end_stop import (
    OSCILLATION_THRESHOLD_RAD_S,
    hold_measures,
    in_paper_order,
    mechanism,
)
from tests.conftest import ROOT

CONFIG = ROOT / "config" / "steering_unit_end_stop"
HOLD = CONFIG / "scenarios" / "hold_3nm.toml"


def setup(scenario=HOLD, **over):
    return RigSetup(CONFIG / "bench.toml", scenario,
                    {tuple(k.split(".")): v for k, v in over.items()})


def hold(tmp_path, torque, **over):
    out = tmp_path / f"hold_{torque}_{len(list(tmp_path.iterdir()))}.mcap"
    replay(setup(**{"scenario.profile.torque_nm": torque, **over}), out)
    return read_log(out)


def test_orifice_areas_at_their_breakpoints():
    au, af, ua, fa = 0.5e-6, 8e-6, 2 * DEG, 15 * DEG
    def edge(a, s):
        return esu.edge_area(a, s, au, af, ua, fa)
    assert edge(0.0, 1.0) == edge(0.0, -1.0) == au               # underlapped: open in neutral
    assert edge(-ua, 1.0) == 0.0 and edge(ua, -1.0) == 0.0       # closed 2 deg the other way
    assert edge(fa, 1.0) == pytest.approx(af) and edge(-fa, -1.0) == pytest.approx(af)
    assert edge(7.5 * DEG, 1.0) == pytest.approx(au + 0.5 * (af - au))
    from rig_plant_models.hydraulics import ramp_area
    def bleed(a):
        return ramp_area(a, 13 * DEG, 15 * DEG, 0.4e-6)         # A1314
    assert bleed(12.9 * DEG) == 0.0 and bleed(-12.9 * DEG) == 0.0
    assert bleed(14 * DEG) == pytest.approx(0.2e-6) == bleed(-14 * DEG)
    assert bleed(16 * DEG) == pytest.approx(0.4e-6)


def test_neutral_pressures_solve_the_orifice_network():
    """At rest with no torque, the plant's pressures are the steady state of the underlapped
    bridge (supply -> A2R -> P2R -> A3R -> P2 -> A10 -> T and supply -> A2L -> PL -> A4L -> T),
    solved here by fsolve from the orifice law at the plant's final relative angle. The gear
    set's friction is raised so that the sleeve holds (an underlapped unit with a blocked
    cylinder otherwise creeps, and there is no steady state to compare with), and the
    cylinder's port volumes made small so that the steady state comes within 2 s (it does
    not depend on them)."""
    from rig_plant_models.steering_unit_end_stop import parameters
    s = setup(**{"scenario.profile.torque_nm": 0.0, "scenario.duration_s": 2.0,
                 "plant.mechanics.coulomb_friction_nm": 5.0,
                 "plant.volumes.full_chamber_m3": 5.0e-6, "plant.volumes.emptied_port_m3": 5.0e-6})
    v = parameters(s)
    plant = esu.EndStopPlant(v, s.period_s, s.plant.simulation.substep_s)
    for _ in range(2000):
        y = plant.step(0.0)
    a = y[4]
    k = v["cd"] * math.sqrt(2.0 / v["rho"])
    def q(area, dp):
        return k * area * math.copysign(math.sqrt(abs(dp)), dp)
    areas = [esu.edge_area(a, sgn, v["a_under"], v["a_full"], v["under_angle"], v["full_angle"])
             for sgn in (1.0, 1.0, -1.0, -1.0)]                       # A2R, A4L, A2L, A3R
    pt = v["tank_pressure"]

    def residual(x):
        p1, p2r, p2, pl = x * 1e5
        return [v["supply_flow"] - q(areas[0], p1 - p2r) - q(areas[2], p1 - pl),
                q(areas[0], p1 - p2r) - q(areas[3], p2r - p2),
                q(areas[3], p2r - p2) - q(v["a10"], p2 - pt),
                q(areas[2], p1 - pl) - q(areas[1], pl - pt)]
    sol = fsolve(residual, [5.0, 3.0, 2.0, 2.0], xtol=1e-12) * 1e5
    got = np.array([y[5], y[7], y[6], y[9]])                        # p1, p2r, p2, pl
    assert v["a10"] > 0 and sol[0] > pt
    np.testing.assert_allclose(got, sol, rtol=1e-3)
    assert y[8] == pytest.approx(y[7], rel=1e-3)      # PR = P2R: no flow through the gear set


def test_torque_profiles():
    from rig_plant_models.steering_unit_end_stop import TorqueProfile
    h = TorqueProfile(kind="hold", start_s=0.3, torque_nm=3.0, rise_s=0.2)
    assert torque_at(h, 0.2) == 0.0 and torque_at(h, 0.4, "left") == pytest.approx(-1.5)
    assert torque_at(h, 2.0, "left") == -3.0 and torque_at(h, 2.0, "right") == 3.0
    r = TorqueProfile(kind="ramp", start_s=0.3, rate_nm_s=-1.0, final_nm=-6.0)
    assert torque_at(r, 2.3) == pytest.approx(-2.0) and torque_at(r, 9.0) == -6.0
    u = TorqueProfile(kind="up_down", start_s=0.3, rate_nm_s=-1.0, peak_nm=-6.0)
    assert torque_at(u, 3.3) == pytest.approx(-3.0)
    assert torque_at(u, 6.3) == pytest.approx(-6.0)
    assert torque_at(u, 9.3) == pytest.approx(-3.0)
    assert torque_at(u, 13.0) == 0.0


def test_bad_profiles_and_geometry_are_refused():
    with pytest.raises(RigInputError, match="one sign"):
        setup(**{"scenario.profile.kind": "ramp", "scenario.profile.rate_nm_s": 1.0,
                 "scenario.profile.final_nm": -6.0})
    with pytest.raises(RigInputError, match="a1314_open_deg < a1314_full_deg"):
        setup(**{"plant.orifices.a1314_open_deg": 15.5})
    with pytest.raises(RigInputError, match="max_torque_nm"):
        setup(**{"scenario.profile.torque_nm": 25.0})


@pytest.fixture(scope="module")
def band(tmp_path_factory):
    """Holds at the left stop below, in and above the band, and at the right stop."""
    d = tmp_path_factory.mktemp("band")
    out = {}
    for name, torque, over in (("left_1", 1.0, {}), ("left_3", 3.0, {}), ("left_6", 6.0, {}),
                               ("right_3", 3.0, {"plant.cylinder.end_stop": "right"})):
        path = d / f"{name}.mcap"
        replay(setup(**{"scenario.profile.torque_nm": torque, **over}), path)
        out[name] = read_log(path)
    return out


def test_oscillation_only_inside_the_band_and_not_at_the_right_stop(band):
    m = {k: hold_measures(v) for k, v in band.items()}
    assert m["left_3"]["oscillates"] and m["left_3"]["amplitude_rad_s"] > 3.0
    assert 2.0 <= m["left_3"]["frequency_hz"] <= 20.0
    for outside in ("left_1", "left_6", "right_3"):
        assert m[outside]["amplitude_rad_s"] < 0.2 * OSCILLATION_THRESHOLD_RAD_S, outside
    # above the band the stop holds the wheel; below it the wheel turns (low end-stop torque)
    assert m["left_6"]["held"] and not m["left_1"]["held"]


def test_the_mechanism_in_the_log_in_the_papers_order(band):
    cycles = mechanism(band["left_3"])
    assert len(cycles) >= 8
    assert all(in_paper_order(c) for c in cycles)


def test_results_converge_when_the_substep_is_halved(band, tmp_path):
    """Halving the 2 us substep changes the measured amplitude by less than 5 %."""
    nominal = hold_measures(band["left_3"])["amplitude_rad_s"]
    fine = hold_measures(hold(tmp_path, 3.0, **{"plant.simulation.substep_s": 1.0e-6}))
    assert fine["amplitude_rad_s"] == pytest.approx(nominal, rel=0.05)
    edge = hold_measures(hold(tmp_path, 2.5))["amplitude_rad_s"]        # the band's lower end
    edge_fine = hold_measures(hold(tmp_path, 2.5, **{"plant.simulation.substep_s": 1.0e-6}))
    assert edge_fine["amplitude_rad_s"] == pytest.approx(edge, rel=0.05)


def test_without_a1314_no_oscillation_but_the_wheel_keeps_turning(tmp_path):
    m = hold_measures(hold(tmp_path, 3.0, **{"plant.orifices.a1314_area_m2": 0.0}))
    assert m["amplitude_rad_s"] < OSCILLATION_THRESHOLD_RAD_S
    assert m["mean_speed_rad_s"] < -1.0                    # turning on to the left


def test_sensitivity_friction_and_v2r(band, tmp_path):
    nominal = hold_measures(band["left_3"])["amplitude_rad_s"]
    # Coulomb friction x100: the gear set cannot turn, no oscillation
    m = hold_measures(hold(tmp_path, 3.0, **{"plant.mechanics.coulomb_friction_nm": 5.0}))
    assert m["amplitude_rad_s"] < OSCILLATION_THRESHOLD_RAD_S and m["held"]
    # V2R x5: no significant change (within 10 %)
    m = hold_measures(hold(tmp_path, 3.0, **{"plant.volumes.v2r_m3": 10.0e-6}))
    assert m["amplitude_rad_s"] == pytest.approx(nominal, rel=0.10)


def test_p2_is_the_divider_of_a1314_and_a10_with_p1_on_the_relief(tmp_path):
    """Where the unit does not oscillate and the wheel barely creeps, with A1314 open, the
    relief valve passes flow (P1 sits on it) and P2 is the divider of two turbulent
    orifices in series passing the same flow, P2 = P1 / (1 + (A10/A1314)^2), evaluated here
    from the logged areas and P1, to 1 %. The state: A10 x2 at 3 Nm with a 10 Nm/rad
    centring spring (0.05 rad/s). With the calibrated 11.5 Nm/rad, A10 x2 oscillates at
    3 Nm, and above its band the wheel creeps faster and the gear set's flow joins P2's:
    1 % off the divider at 3.2 Nm (0.08 rad/s), 9 % at 3.5 Nm (0.27 rad/s)."""
    from rig.logs.reader import series
    a10 = 2.0e-6
    log = hold(tmp_path, 3.0, **{"plant.orifices.a10_area_m2": a10,
                                 "plant.mechanics.spring_stiffness_nm_per_rad": 10.0,
                                 "scenario.duration_s": 2.5})
    m = hold_measures(log)
    assert not m["oscillates"] and abs(m["mean_speed_rad_s"]) < 0.1    # the premise
    t, x = series(log, "/plant/truth", ("p1_pa", "p2_pa", "a1314_area_m2", "q_relief_m3_s"))
    open_ = (x["a1314_area_m2"] > 1e-9) & (t > 1.5)
    assert open_.sum() > 500
    assert np.all(x["q_relief_m3_s"][open_] > 0.0)
    p1, p2, a = x["p1_pa"][open_], x["p2_pa"][open_], x["a1314_area_m2"][open_]
    divider = p1 / (1.0 + (a10 / a) ** 2)
    assert np.median(np.abs(p2 - divider) / divider) < 0.01
    assert 95e5 < np.median(p1) < 110e5              # the relief's 100 bar and its slope


def test_ramp_band_finds_a_synthetic_burst_where_it_was_put():
    """ramp_band on a record built by hand: a -1 Nm/s ramp to -6 Nm and back at 1 kHz, the
    wheel's speed wandering at 0.2 Hz (0.19 rad/s p-p within a window; the 2 Hz high-pass
    takes it out) with a 5 Hz, 4 rad/s p-p burst
    while |torque| is in [2.5, 4.5] Nm on the way up and [3.0, 2.0] on the way down. A
    window counts from the first one that holds enough of the burst to swing 1 rad/s: its
    centre lies up to half a window (0.25 Nm) before the burst's start and after its end,
    plus the 0.1 Nm hop."""
    from rig_plant_models.steering_unit_end_stop.end_stop import ramp_band
    t = np.arange(0.0, 12.0, 1e-3)
    mag = np.where(t <= 6.0, t, 12.0 - t)
    up = t <= 6.0
    burst = (up & (mag >= 2.5) & (mag <= 4.5)) | (~up & (mag <= 3.0) & (mag >= 2.0))
    slow = 0.3 * np.sin(2 * np.pi * 0.2 * t)
    speed = slow + np.where(burst, 2.0 * np.sin(2 * np.pi * 5.0 * t), 0.0)
    r = ramp_band(t, speed, -mag)
    assert r["amplitude_rad_s"] == pytest.approx(4.0, rel=0.05)
    assert 2.5 - 0.35 <= r["onset_nm"] <= 2.5
    assert 4.5 <= r["end_nm"] <= 4.5 + 0.35
    assert 3.0 <= r["down_onset_nm"] <= 3.0 + 0.35
    assert 2.0 - 0.35 <= r["down_end_nm"] <= 2.0
    quiet = ramp_band(t, slow, -mag)
    assert quiet["onset_nm"] is None and quiet["down_onset_nm"] is None
    assert quiet["amplitude_rad_s"] < 0.05


def test_the_star_s_leakage_follows_the_oil_s_temperature():
    """The end-stop unit on the shared [oil]: its gear set's laminar leakage, given at
    40 deg C, divides by Walther's viscosity ratio at the oil's temperature (the shipped
    40 deg C keeps it as given), and eq 7 reads the section's air and atmosphere."""
    from rig_plant_models.hydraulics import walther_viscosity_m2_s
    from rig_plant_models.steering_unit_end_stop import parameters
    base = setup()
    given = base.plant.gear_set.leakage_m3_s_pa
    assert parameters(base)["leakage"] == pytest.approx(given, rel=1e-12)
    warm = setup(**{"plant.oil.temperature_c": 70.0})
    ratio = walther_viscosity_m2_s(40.0, 46e-6, 6.8e-6) / walther_viscosity_m2_s(70.0, 46e-6,
                                                                                 6.8e-6)
    assert parameters(warm)["leakage"] == pytest.approx(given * ratio, rel=1e-12)
    assert ratio > 2.0                       # twice as thin at 70 deg C: twice the leakage
    # the oil films' damping follows the viscosity itself
    m = base.plant.mechanics
    assert (parameters(base)["b_spool"], parameters(base)["b_sleeve"]) == \
        (m.spool_sleeve_damping_nms_per_rad, m.sleeve_damping_nms_per_rad)
    assert parameters(warm)["b_spool"] == pytest.approx(m.spool_sleeve_damping_nms_per_rad / ratio,
                                                        rel=1e-12)
    assert parameters(warm)["b_sleeve"] == pytest.approx(m.sleeve_damping_nms_per_rad / ratio,
                                                         rel=1e-12)
    assert parameters(warm)["b_column"] == m.column_damping_nms_per_rad     # bearings: no film
    q = parameters(base)
    oil = base.plant.oil
    assert (q["air_fraction"], q["air_exponent"], q["p_atm"]) == \
        (oil.air_fraction, oil.air_exponent, oil.atmospheric_pressure_pa)
