"""Plant model against analytic solutions: chamber filling through one orifice, the servo
valve's second-order spool response (eq 12), open-centre statics (eq 5) and the static
force balance of eq 1-2."""
import dataclasses
import math

import numpy as np
import pytest
from scipy import signal

from rig_controllers.closed_centre_ehps import valve as cc_valve
from rig_plant_models.closed_centre_ehps import parameters as cc_parameters
from rig_plant_models.closed_centre_ehps.steering_rig import (
    VALVE_RIGHT_IN,
    Ledger,
    Out,
    State,
    SteeringRigPlant,
)
from tests.conftest import eq7_as_printed, make_setup

DT = 1e-3


def _params(**changes):
    return dataclasses.replace(cc_parameters(make_setup()), **changes)


def test_chamber_fills_through_meter_in_as_the_orifice_equation_says():
    """Rack held (negligible piston area), meter-out shut, meter-in at a fixed opening, oil
    without air (so a constant modulus, the oil's and the wall's in series):
    dp/dt = beta/V * Cq*A*sqrt(2(ps-p)/rho) from tank pressure has the closed-form solution
    sqrt(ps - p) = sqrt(ps - pt) - k t/2, k = beta/V * Cq*A*sqrt(2/rho); the sensor reads
    it gauge."""
    p = _params(piston_area_m2=1e-12, spool_null_bias=0.0, spool_loop_integral_gain=0.0,
                valve_natural_frequency_hz=5000.0, laminar_transition_pa=1.0, air_fraction=0.0)
    plant = SteeringRigPlant(p, DT)
    plant.state[State.VALVE0 + 3 * VALVE_RIGHT_IN] = 0.05       # spool already there
    area = p.servo_area_gradient_m2 * p.servo_rated_stroke * 0.05
    beta = 1.0 / (1.0 / p.oil_bulk_modulus_pa + 1.0 / p.wall_bulk_modulus_pa)
    k = beta / p.chamber_volume_m3 * p.flow_coefficient * area * math.sqrt(
        2 / p.oil_density_kg_m3)
    ps, pt, atm = p.supply_pressure_pa, p.tank_pressure_pa, p.atmospheric_pressure_pa
    assert ps > pt > atm                                        # absolute inside
    t_fill = 2 * math.sqrt(ps - pt) / k
    times, sim = [], []
    for i in range(1, int(0.8 * t_fill / DT)):
        y = plant.step([0.05, 0.0, 0.0, 0.0, 0.0], 0.0, 0.0)
        times.append(i * DT)
        sim.append(y[Out.RIGHT_PRESSURE] + atm)
    times = np.array(times)
    exact = ps - (math.sqrt(ps - pt) - k * times / 2) ** 2
    assert np.max(np.abs(np.array(sim) - exact)) < 0.01 * ps


def test_servo_valve_spool_is_the_second_order_of_eq12():
    p = _params(spool_null_bias=0.0, spool_loop_integral_gain=0.0)
    plant = SteeringRigPlant(p, DT)
    pos = []
    for _ in range(30):
        plant.step([0.2, 0.0, 0.0, 0.0, 0.0], 0.0, 0.0)
        pos.append(plant.state[State.VALVE0 + 3 * VALVE_RIGHT_IN])
    w = 2 * math.pi * p.valve_natural_frequency_hz
    t = np.arange(0, 31) * DT
    _, ref = signal.step(([w * w], [1.0, 2 * p.valve_damping * w, w * w]), T=t)
    np.testing.assert_allclose(np.array(pos) / 0.2, ref[1:], atol=1e-6)


def test_spool_loop_integral_removes_null_bias():
    p = _params(spool_null_bias=0.004)
    plant = SteeringRigPlant(p, DT)
    for _ in range(600):
        plant.step([0.1, 0.0, 0.0, 0.0, 0.0], 0.0, 0.0)
    assert plant.state[State.VALVE0 + 3 * VALVE_RIGHT_IN] == pytest.approx(0.1, abs=2e-4)


def _hold(params, theta_deg, seconds, valves):
    plant = SteeringRigPlant(params, DT)
    theta = math.radians(theta_deg)
    n = int(seconds / DT)
    for i in range(n):
        ramp = theta * min(1.0, i * DT / 0.5)
        plant.step(valves(plant.outputs()), ramp, 0.0)
    return plant.outputs().copy()


def test_open_centre_statics_follow_eq5_and_eq1_2():
    """Open-centre mode, no friction, load valve shut: at rest the load pressure is the
    boost curve at the torsion-bar torque (eq 5), the driver torque equals the torsion-bar
    torque (eq 1) and the rack forces balance (eq 2)."""
    setup = make_setup(**{"controller.mode": "open_centre"})
    p = dataclasses.replace(cc_parameters(setup), column_friction_nm=0.0,
                            rack_friction_base_n=0.0, rack_friction_per_pa=0.0)
    y = _hold(p, 10.0, 2.0, lambda y: [0, 0, 0, 0, 0])
    torque = y[Out.TORSION_BAR_TORQUE]
    p_load = y[Out.RIGHT_PRESSURE] - y[Out.LEFT_PRESSURE]
    assert torque > 1.0
    assert p_load == pytest.approx(cc_valve(setup, "original").load_pressure(torque), rel=0.01)
    assert y[Out.DRIVER_TORQUE] == pytest.approx(torque, abs=1e-3)
    rack_force = p_load * p.piston_area_m2 + torque * p.gear_ratio_rad_per_m + y[Out.LOAD_FORCE]
    assert abs(rack_force) < 1e-3 * abs(y[Out.LOAD_FORCE])


@pytest.mark.parametrize("side", ["right", "left"])
def test_a_chamber_drawn_below_tank_fills_through_its_suction_valve_at_its_cracking(side):
    """All of one chamber's valves shut, the other chamber open to tank, the load cylinder
    pushing the rack so that the shut chamber grows: its pressure falls until the suction
    valve cracks (tank less its cracking pressure), then by no more than the valve's
    orifice drop at the chamber's largest growth rate, A_p |v|_max; the valve carries the
    oil, and the chamber's oil balances: the valve's oil is its growth plus what its
    pressure stored, V/beta dp with eq 7's modulus (written here) summed substep by
    substep. Without the valve the air in the oil expands towards vacuum instead."""
    right = side == "right"
    pressure = State.P_RIGHT if right else State.P_LEFT
    suction = Ledger.OIL_TANK_TO_RIGHT if right else Ledger.OIL_TANK_TO_LEFT
    other = Ledger.OIL_TANK_TO_LEFT if right else Ledger.OIL_TANK_TO_RIGHT
    # the other chamber's meter-out open; the load valve pushes the rack towards the shut
    # chamber's growth (+x grows the right one)
    cmd = [0.0, 0.0, 0.0, 1.0, 0.15] if right else [0.0, 1.0, 0.0, 0.0, -0.15]
    sign = 1.0 if right else -1.0
    lowest, drawn = {}, {}
    for area in (12.0e-6, 0.0):
        p = _params(suction_area_m2=area, spool_null_bias=0.0)
        plant = SteeringRigPlant(p, DT)
        x0, p0, stored, v_max = plant.state[State.X_RW], plant.state[pressure], 0.0, 0.0
        trace = []
        for _ in range(300):
            for _ in range(plant.n_substeps):
                before = plant.state[pressure]
                plant.step(cmd, 0.0, 0.0, 1)
                after, xr = plant.state[pressure], plant.state[State.X_RW]
                eq7 = eq7_as_printed(before, p.oil_bulk_modulus_pa, p.air_fraction,
                                     p.air_exponent, p.atmospheric_pressure_pa)
                beta = 1.0 / (1.0 / eq7 + 1.0 / p.wall_bulk_modulus_pa)
                stored += (p.chamber_volume_m3 + sign * p.piston_area_m2 * xr) / beta \
                    * (after - before)
            trace.append(plant.state[pressure])
            v_max = max(v_max, sign * plant.state[State.V_RW])
        growth = sign * p.piston_area_m2 * (plant.state[State.X_RW] - x0)
        assert growth > 5e-3 * p.piston_area_m2                # the chamber grew
        cavitated = plant.state[(Ledger.STORED_RIGHT if right else Ledger.STORED_LEFT) + 2]
        assert cavitated == 0.0
        assert plant.state[other] == 0.0
        lowest[area], drawn[area] = min(trace), plant.state[suction]
        if area:
            crack = p.tank_pressure_pa - p.suction_cracking_pa
            q = p.piston_area_m2 * v_max
            drop = 0.5 * p.oil_density_kg_m3 * (q / (p.flow_coefficient * area)) ** 2
            assert crack - drop <= lowest[area] < crack
            # the valve's oil (all of the chamber's inflow: its other edges are shut) is
            # its growth and its pressure's stored oil, to the scheme's unstored share
            assert drawn[area] == pytest.approx(growth + stored, rel=2e-3)
            assert p0 == p.tank_pressure_pa
    assert drawn[0.0] == 0.0 and lowest[0.0] < 0.1e5


def test_the_rig_s_oil_sets_its_moduli_its_damping_and_its_pressures():
    """plant.toml's gauge levels become absolute; eq 7's oil (evaluated here as the paper
    prints it) in series with the derived wall is Table I's beta at the +50 bar offset;
    the rack's film damping b_rw is Table I's at 40 deg C and follows the viscosity
    (Walther's line through the grade's points, here) at another temperature."""
    setup = make_setup()
    p = cc_parameters(setup)
    oil, h = setup.plant.oil, setup.plant.hydraulics
    atm = oil.atmospheric_pressure_pa
    assert (p.supply_pressure_pa, p.tank_pressure_pa) == (atm + h.supply_pressure_pa,
                                                          atm + h.tank_pressure_pa)
    eq7 = eq7_as_printed(atm + 50.0e5, oil.bulk_modulus_pa, oil.air_fraction,
                         oil.air_exponent, atm)
    assert 1.0 / (1.0 / eq7 + 1.0 / p.wall_bulk_modulus_pa) == pytest.approx(
        h.bulk_modulus_pa, rel=1e-9)
    assert p.rack_damping_ns_per_m == setup.plant.mechanics.rack_damping_ns_per_m

    def walther(t_c, nu40=46.0, nu100=6.8):
        w = lambda nu: math.log10(math.log10(nu + 0.7))              # noqa: E731
        b = (w(nu40) - w(nu100)) / (math.log10(373.15) - math.log10(313.15))
        z = w(nu40) + b * math.log10(313.15) - b * math.log10(t_c + 273.15)
        return 10 ** 10 ** z - 0.7
    hot = cc_parameters(make_setup(**{"plant.oil.temperature_c": 80.0}))
    assert hot.rack_damping_ns_per_m == pytest.approx(
        setup.plant.mechanics.rack_damping_ns_per_m * walther(80.0) / 46.0, rel=1e-9)


def test_the_linear_analysis_takes_the_rack_damping_at_the_oil_s_temperature():
    """The linear model's b_rw is the plant's, at any oil temperature: hot oil's thinner
    film must reach `rig analyze` as it reaches the replay."""
    from rig_controllers.closed_centre_ehps.linear import SteeringLoopModel
    for t in (20.0, 40.0, 80.0):
        setup = make_setup(**{"plant.oil.temperature_c": t})
        assert SteeringLoopModel(setup).b_rw == cc_parameters(setup).rack_damping_ns_per_m


def test_the_rig_refuses_oil_no_wall_can_make_and_a_suction_valve_that_cannot_open():
    """Table I's beta above the oil's own modulus at the offset needs a wall stiffer than
    infinitely stiff; a cracking pressure at or above the tank's absolute pressure needs a
    port below vacuum. Each is refused in one line naming the --set key."""
    from rig.errors import RigInputError
    with pytest.raises(RigInputError, match="no wall can make it stiffer"):
        make_setup(**{"plant.hydraulics.bulk_modulus_pa": 1.55e9})
    make_setup(**{"plant.hydraulics.bulk_modulus_pa": 1.45e9})      # below the oil's 1.50 GPa
    with pytest.raises(RigInputError, match="could never open"):
        make_setup(**{"plant.suction_valve.cracking_pa": 2.1e5})   # tank: 2.01 bar absolute
    make_setup(**{"plant.suction_valve.cracking_pa": 2.0e5})
    make_setup(**{"plant.suction_valve.cracking_pa": 2.1e5, "plant.suction_valve.area_m2": 0.0})
