"""The vehicle-tyre load model against results computed here from plant.toml's numbers:
the linear single-track model's steady-state yaw-rate gain and understeer gradient, its
step response beside python-control's, the relaxation length's first-order lag, the bore
torque's elastic slope (Table I's spring) and Taborek's sliding torque, the hysteresis
loop; and the rig following the model's force on a replay."""
import math

import control
import numpy as np
import pytest

from rig.errors import RigInputError
from rig.logs.reader import read_log
from rig.sim.replay import replay
from rig_controllers.closed_centre_ehps import vehicle_model
from rig_controllers.vehicle_tyre import VehicleState, relaxed
from tests.conftest import CONFIG, make_setup

G = 9.80665
SCENARIOS = CONFIG / "scenarios"


def truck(speed_kmh, **overrides):
    """The model of plant.toml's vehicle at a speed, and plant.toml's vehicle itself."""
    setup = make_setup(SCENARIOS / "step_steer_80kmh.toml",
                       **{"scenario.vehicle.speed_kmh": speed_kmh, **overrides})
    return vehicle_model(setup), setup.plant.vehicle, setup


def run(model, rack_positions):
    """The model stepped through rack_positions: (rack force, state after each step)."""
    return model.response(rack_positions)


def axle_data(v):
    """(L, a, b, C_f, C_r) of plant.toml's vehicle, per axle, from its numbers alone."""
    L, a = v.wheelbase_m, v.cg_to_front_axle_m
    b = L - a
    front_load, rear_load = v.mass_kg * G * b / L, v.mass_kg * G * a / L
    return L, a, b, v.front_cornering_per_rad * front_load, v.rear_cornering_per_rad * rear_load


@pytest.mark.parametrize("speed_kmh", [36.0, 72.0, 108.0])
def test_steady_state_yaw_rate_gain_and_understeer_gradient_of_the_single_track(speed_kmh):
    """A small steady wheel angle (linear tyres): r/delta = u / (L + K u^2) and
    delta = L r/u + K a_y, K = m/L (b/C_f - a/C_r)."""
    model, v, _ = truck(speed_kmh)
    L, a, b, cf, cr = axle_data(v)
    K = v.mass_kg / L * (b / cf - a / cr)
    assert K > 0                                    # the light truck understeers
    u = speed_kmh / 3.6
    delta = 0.002                                   # rad at the road wheels: 0.11 deg
    x = delta * v.steering_arm_m
    force, states = run(model, np.full(30000, x))   # 30 s: many yaw time constants
    r = states[-1, VehicleState.YAW_RATE]
    ay = states[-1, VehicleState.LATERAL_ACCELERATION]
    assert abs(states[-1, VehicleState.YAW_RATE] - states[-1000, VehicleState.YAW_RATE]) \
        < 1e-7 * abs(r)                             # settled
    assert r == pytest.approx(u * delta / (L + K * u * u), rel=1e-3)
    assert ay == pytest.approx(u * r, rel=1e-3)     # steady: v' = 0
    assert (delta - L * r / u) / ay == pytest.approx(K, rel=5e-3)
    # the rack force per lateral acceleration: the front axle carries m a_y b / L in a
    # steady turn, on the pneumatic trail (at this slip) and the caster trail
    alpha_sl = math.atan(3 * v.friction_coefficient * v.mass_kg * G * b / L / cf)
    trail = v.pneumatic_trail_m * (1 - abs(states[-1, VehicleState.FRONT_SLIP]) / alpha_sl)
    assert force[-1] == pytest.approx(-(trail + v.caster_trail_m) * v.mass_kg * ay * b / L
                                      / v.steering_arm_m, rel=1e-3)


def test_the_step_response_follows_the_linear_single_track_model_with_relaxing_tyres():
    """The yaw rate and lateral acceleration of a small step steer at 80 km/h beside
    python-control's response of the same linear model (states v, r, F_f, F_r), written
    here from the equations."""
    model, v, setup = truck(80.0)
    L, a, b, cf, cr = axle_data(v)
    u, m, iz, sigma = 80.0 / 3.6, v.mass_kg, v.yaw_inertia_kgm2, v.relaxation_length_m
    # x = [v, r, F_f, F_r]; (sigma/u) F' = C alpha - F
    A = np.array([[0.0, -u, 1 / m, 1 / m],
                  [0.0, 0.0, a / iz, -b / iz],
                  [-cf / sigma, -cf * a / sigma, -u / sigma, 0.0],
                  [-cr / sigma, cr * b / sigma, 0.0, -u / sigma]])
    B = np.array([[0.0], [0.0], [cf * u / sigma], [0.0]])
    C = np.array([[0.0, 1.0, 0.0, 0.0], [0.0, 0.0, 1 / m, 1 / m]])
    sys = control.ss(A, B, C, np.zeros((2, 1)))
    delta = 0.002
    dt = setup.period_s
    n = 3000
    t = np.arange(n) * dt
    resp = control.forced_response(sys, T=t, U=np.full(n, delta))
    r_ref, ay_ref = resp.outputs
    _, states = run(model, np.full(n, delta * v.steering_arm_m))
    r, ay = states[:, VehicleState.YAW_RATE], states[:, VehicleState.LATERAL_ACCELERATION]
    # the kernel's sample k holds the state after k + 1 periods
    assert np.max(np.abs(r[:-1] - r_ref[1:])) < 0.02 * abs(r_ref[-1])
    assert np.max(np.abs(ay[:-1] - ay_ref[1:])) < 0.02 * abs(ay_ref[-1])
    assert r[-1] == pytest.approx(r_ref[-1], rel=2e-3)


def test_the_relaxation_length_is_a_first_order_lag_of_sigma_over_u():
    """A slip angle held (a vehicle too heavy to answer): the front force rises as
    F_ss (1 - exp(-u t / sigma)), sample by sample."""
    model, v, setup = truck(54.0)
    model.mass = model.yaw_inertia = 1e12
    delta = 0.003
    _, states = run(model, np.full(400, delta * v.steering_arm_m))
    u, sigma = 54.0 / 3.6, v.relaxation_length_m
    t = (np.arange(400) + 1) * setup.period_s
    steady = model.front_d * math.sin(
        model.c * math.atan(model.front_b * delta - model.e * (model.front_b * delta
                                                               - math.atan(model.front_b * delta))))
    expected = steady * (1 - np.exp(-u * t / sigma))
    assert np.max(np.abs(states[:, VehicleState.FRONT_FORCE] - expected)) < 1e-6 * steady
    assert relaxed(0.0, 1.0, 10.0, 0.5, 0.05) == pytest.approx(1 - math.exp(-1.0), rel=1e-15)


def test_parking_elastic_slope_is_the_spring_and_it_slides_at_taborek_s_torque():
    """At standstill the rack force is -C_rw x over the tread's elastic range (the paper's
    spring, Table I), and 2 (mu/3) sqrt(F_z^3/p_i) / r_arm once it slides."""
    model, v, setup = truck(0.0)
    c_rw = setup.plant.tyre.stiffness_n_per_m
    x = np.linspace(0.0, 1e-3, 101)                 # 1 mm of rack: elastic
    force, _ = run(model, x)
    assert np.allclose(force, -c_rw * x, rtol=1e-4, atol=1e-9)
    wheel_load = v.mass_kg * G * (v.wheelbase_m - v.cg_to_front_axle_m) / v.wheelbase_m / 2
    m_max = v.friction_coefficient / 3 * math.sqrt(wheel_load ** 3 / v.tyre_inflation_pa)
    sliding = 2 * m_max / v.steering_arm_m
    force, _ = run(model, np.linspace(0.0, 0.05, 5001))
    assert force[-1] == pytest.approx(-sliding, rel=1e-12)
    onset = np.argmax(np.abs(force) >= sliding * (1 - 1e-9))
    # where it starts to slide: the elastic twist m_max / k_psi of the road wheel
    x_slide = m_max / v.bore_stiffness_nm_per_rad * v.steering_arm_m
    assert np.linspace(0.0, 0.05, 5001)[onset] == pytest.approx(x_slide, abs=1.1e-5)


def test_the_parking_torque_loop_is_its_sliding_torque_high_and_its_twist_wide():
    """Full lock and back: the loop's two branches 2 F_slide apart where both slide, a
    reversal unloading through 2 M_max / k_psi of wheel angle before it slides again."""
    model, v, _ = truck(0.0)
    t = np.linspace(0.0, 2.0, 4001)
    x = 0.05 * np.sin(2 * np.pi * t)                # 50 mm each way, twice
    force, _ = run(model, x)
    half = len(t) // 2                              # the second turn: on the loop
    xs, fs = x[half:], force[half:]
    rising = np.gradient(xs) > 0
    f_slide = model.bore_max / v.steering_arm_m
    assert np.max(fs) == pytest.approx(f_slide, rel=1e-9)
    assert np.min(fs) == pytest.approx(-f_slide, rel=1e-9)
    at_zero_up = fs[rising][np.argmin(np.abs(xs[rising]))]
    at_zero_down = fs[~rising][np.argmin(np.abs(xs[~rising]))]
    assert at_zero_up == pytest.approx(-f_slide, rel=1e-6)   # going left, pushed right
    assert at_zero_down == pytest.approx(f_slide, rel=1e-6)
    # after the turn at +50 mm the force crosses zero one twist of the wheel later
    top = half + np.argmax(xs)
    after = np.arange(top, len(x))
    cross = after[np.argmax(force[after] > 0)]
    width = (x[top] - x[cross]) / v.steering_arm_m
    assert width == pytest.approx(model.bore_max / model.bore_stiffness, rel=0.02)


def test_the_aligning_moment_is_the_front_force_on_the_pneumatic_and_caster_trails():
    """In a steady turn of small slip, from the linear model alone: the front axle carries
    m a_y b / L at a slip of that over C_f, the pneumatic trail falls from t_p by that slip
    over the brush model's sliding slip atan(3 mu F_z / C_alpha), and the moment is the
    force on both trails; at a slip past the sliding one the caster trail alone is left."""
    _, v, _ = truck(50.0)
    L, a, b, cf, cr = axle_data(v)
    K = v.mass_kg / L * (b / cf - a / cr)
    alpha_sl = math.atan(3 * v.friction_coefficient * v.mass_kg * G * b / L / cf)
    # 0.6 deg at the wheels: the trail 1.8 % shorter than at zero slip, the tyres within
    # 1e-4 of linear
    u, delta = 50.0 / 3.6, 0.01
    model, _, _ = truck(50.0)
    _, states = run(model, np.full(20000, delta * v.steering_arm_m))
    ay = u * u * delta / (L + K * u * u)
    f_front = v.mass_kg * ay * b / L
    trail = v.pneumatic_trail_m * (1 - (f_front / cf) / alpha_sl)
    assert states[-1, VehicleState.ALIGNING_MOMENT] == pytest.approx(
        f_front * (trail + v.caster_trail_m), rel=1e-3)
    model, _, _ = truck(50.0)
    _, states = run(model, np.full(2000, 0.4 * v.steering_arm_m))
    s = states[-1]
    assert abs(s[VehicleState.FRONT_SLIP]) > alpha_sl
    assert s[VehicleState.ALIGNING_MOMENT] == pytest.approx(
        s[VehicleState.FRONT_FORCE] * v.caster_trail_m, rel=1e-12)


def test_the_blend_hands_the_parking_torque_over_to_the_rolling_tyres():
    """The parking torque's weight (1 - u/u_blend)^2: 1 at standstill, 0.5625 at a quarter
    of the blend speed, a quarter at half of it, none above it; the rest the rolling
    tyres' aligning moment. At a quarter (not a half, where (u/u_b)^2 is a quarter too)
    a blend the wrong way round would show."""
    _, v, _ = truck(0.0)
    ub, arm = v.blend_speed_m_s, v.steering_arm_m
    for u, weight in ((0.25 * ub, 0.5625), (0.5 * ub, 0.25), (1.4 * ub, 0.0)):
        model, _, _ = truck(u * 3.6)
        force, states = run(model, np.full(5, 0.5e-3))
        s = states[-1]
        bore = v.bore_stiffness_nm_per_rad * 2 * 0.5e-3 / arm    # elastic: 2 k_psi delta
        assert s[VehicleState.BORE_TORQUE] == pytest.approx(bore, rel=1e-9)
        expected = -(weight * bore + (1 - weight) * s[VehicleState.ALIGNING_MOMENT]) / arm
        assert force[-1] == pytest.approx(expected, rel=1e-9)
    model, _, _ = truck(0.0)
    force, _ = run(model, np.full(5, 0.5e-3))
    assert force[-1] == pytest.approx(-2 * v.bore_stiffness_nm_per_rad * 0.5e-3 / arm ** 2,
                                      rel=1e-9)


def test_a_vehicle_outside_its_wheelbase_or_a_blend_below_the_rolling_model_is_refused():
    with pytest.raises(RigInputError, match="cg_to_front_axle_m = 4 m must lie inside"):
        truck(20.0, **{"plant.vehicle.cg_to_front_axle_m": 4.0})
    with pytest.raises(RigInputError, match="min_speed_m_s = 3 m/s must be under"):
        truck(20.0, **{"plant.vehicle.min_speed_m_s": 3.0})


def test_the_rig_applies_the_vehicle_s_force_in_a_step_steer(tmp_path):
    """The replay of the 80 km/h step steer: the controller's force reference is the
    model's rack force (its aligning moment over the arm), and the load cylinder follows it
    within a tenth of its peak once the step has passed."""
    setup = make_setup(SCENARIOS / "step_steer_80kmh.toml")
    replay(setup, tmp_path / "step.mcap")
    log = read_log(tmp_path / "step.mcap")
    ctrl = log.channels["/rig/controller"].payloads
    sens = log.channels["/rig/sensors"].payloads
    f_ref = np.array([p["load_force_reference_n"] for p in ctrl])
    aligning = np.array([p["aligning_moment_nm"] for p in ctrl])
    force = np.array([p["load_cylinder_force_n"] for p in sens])
    assert np.allclose(f_ref, -aligning / setup.plant.vehicle.steering_arm_m, rtol=1e-12,
                       atol=1e-9)
    assert f_ref.min() < -1000.0                    # the step loads the rack
    late = slice(len(force) // 2, None)             # 2 s after the start, held
    assert np.max(np.abs(force[late] - f_ref[late])) < 0.1 * abs(f_ref.min())
    ay = np.array([p["vehicle_lateral_acceleration_m_s2"] for p in ctrl])
    # held 3.5 s: the steady turn of the linear model at the wheel angle the rack holds
    v = setup.plant.vehicle
    L, a, b, cf, cr = axle_data(v)
    K = v.mass_kg / L * (b / cf - a / cr)
    u = 80.0 / 3.6
    delta = np.array([p["rack_position_m"] for p in sens])[-1] / v.steering_arm_m
    assert ay[-1] == pytest.approx(u * u * delta / (L + K * u * u), rel=0.03)


@pytest.mark.parametrize("speed_kmh", [0.0, 20.0, 80.0])
def test_the_linear_analysis_load_term_is_the_model_s_at_the_operating_point(speed_kmh):
    """eq 20's load on the rack with a vehicle: at standstill the spring C_rw (the tread's
    elastic range); rolling, at zero frequency the steady-state cornering's
    (t_p + t_c) (m b / L) u^2 / (L + K u^2) / r_arm^2; the analysis runs on it."""
    from rig_controllers.closed_centre_ehps.linear import SteeringLoopModel
    _, v, setup = truck(speed_kmh)
    model = SteeringLoopModel(setup, load="spring")
    z0 = float(np.real(control.evalfr(model.tyre_impedance(), 0.0)))
    if speed_kmh == 0.0:
        assert z0 == pytest.approx(setup.plant.tyre.stiffness_n_per_m, rel=1e-4)
    else:
        L, a, b, cf, cr = axle_data(v)
        K = v.mass_kg / L * (b / cf - a / cr)
        u = speed_kmh / 3.6
        expected = (v.pneumatic_trail_m + v.caster_trail_m) * v.mass_kg * b / L * u * u \
            / (L + K * u * u) / v.steering_arm_m ** 2
        assert z0 == pytest.approx(expected, rel=1e-9)
        assert z0 < 0.2 * setup.plant.tyre.stiffness_n_per_m     # rolling: a softer load
    # the steering loop's margins on it: at standstill those of the spring scenario (the
    # same load), rolling those of a softer load
    from rig_controllers.closed_centre_ehps.linear import PAPER_CASES
    with_vehicle = SteeringLoopModel(setup).margins(PAPER_CASES[2], 5.0)
    with_spring = SteeringLoopModel(make_setup()).margins(PAPER_CASES[2], 5.0)
    same = with_vehicle["amplitude_margin_db"] == pytest.approx(
        with_spring["amplitude_margin_db"], abs=1e-3)
    assert same == (speed_kmh == 0.0)


def test_a_sweep_profile_crosses_zero_where_its_chirp_s_phase_says():
    """The sweep's n-th zero is where its phase 2 pi (f0 t + (f1 - f0) t^2 / (2 T)) is
    n pi: the quadratic's root, solved here; it holds zero after its T; a sweep that does
    not rise is refused."""
    from rig_plant_models.driver_profile import profile
    f0, f1, T, start = 0.2, 2.0, 20.0, 0.5
    t = np.arange(0, 21.0, 1e-4)
    y = profile("sweep", t, amplitude_rad=1.0, frequency_hz=f0, frequency_end_hz=f1,
                start_s=start, sweep_s=T)
    k = (f1 - f0) / T
    n = np.arange(1, 30)
    roots = start + (-f0 + np.sqrt(f0 * f0 + 2 * k * (n / 2.0))) / k   # phase = n pi
    crossings = t[1:][(np.sign(y[1:]) != np.sign(y[:-1])) & (t[1:] > start + 1e-3)]
    assert np.allclose(crossings[:len(roots)], roots, atol=2e-4)
    assert np.all(y[t > start + T] == 0.0) and np.max(np.abs(y)) == pytest.approx(1.0, abs=1e-6)
    with pytest.raises(RigInputError, match="a sweep goes up from frequency_hz"):
        make_setup(SCENARIOS / "sine_sweep_80kmh.toml", **{"scenario.profile.frequency_end_hz": 0.1})


def test_a_reset_with_the_rack_off_centre_starts_the_tread_untwisted_there():
    """Enabled with the wheels turned, the model starts untwisted at that angle: the first
    force is zero, and only the turn from there twists the tread (no jump to sliding)."""
    setup = make_setup(SCENARIOS / "parking.toml")
    ctrl = setup.make_controller()
    m = {name: 0.0 for name in setup.measurements}
    m["rack_position_m"] = 0.010
    ctrl.step(m)
    f0 = ctrl.internals[ctrl.INTERNALS.index("load_force_reference_n")]
    m["rack_position_m"] = 0.0101
    ctrl.step(m)
    f1 = ctrl.internals[ctrl.INTERNALS.index("load_force_reference_n")]
    assert f0 == 0.0
    assert f1 == pytest.approx(-setup.plant.tyre.stiffness_n_per_m * 0.0001, rel=1e-3)


def test_a_plant_without_a_vehicle_runs_the_spring_and_refuses_a_vehicle_scenario(config_copy):
    """A plant.toml of before the vehicle (no [vehicle]) still runs the spring; a scenario
    that drives a vehicle on it is refused in one line naming the scenario."""
    plant = config_copy / "plant.toml"
    text = plant.read_text()
    start = text.index("[vehicle]")
    end = text.index("[oil]")
    plant.write_text(text[:start] + text[end:])
    bench = config_copy / "bench.toml"
    spring = make_setup(config_copy / "scenarios" / "sine_25deg.toml",
                        bench=bench)
    assert spring.plant.vehicle is None and spring.make_controller().vehicle is None
    with pytest.raises(RigInputError, match=r"step_steer_80kmh.toml.*has no \[vehicle\] to drive"):
        make_setup(config_copy / "scenarios" / "step_steer_80kmh.toml",
                   bench=bench)
