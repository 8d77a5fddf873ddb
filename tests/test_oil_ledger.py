"""Every article's plant keeps its oil: each hydraulic volume's balance over a replay of the
article's default scenario, from the plant's oil ledger (the oil through each port; per
volume the oil its pressure stored, the inflow the step did not store and the oil the
cavitation clamp created: rig_plant_models.hydraulics.kept_volume_step, each plant's `L`).

For each volume, with its ports and their directions, its volume law V(x) and its bulk
modulus written here from the paper's circuit (not read from the kernel):

1. the ledger balances: the ports' oil less the volume's growth is the stored plus the
   unstored less the cavitated oil, to rounding (a port wired to the wrong volume, a flow
   with the wrong sign, a displacement term with the wrong sign or area, a missing port:
   each breaks it);
2. the stored oil is sum V/beta dp with this file's V and beta, summed substep by substep
   and compared at every substep (a volume stepped with the wrong size or bulk modulus
   breaks it, even where its pressure ends where it began);
3. the oil the scheme did not store, the mass balance's error, stays within the bound the
   linearly implicit step gives it. A substep takes every flow at its start, q, and moves
   the pressure by dp = h q/(1 + h g) (h = dt beta/V, g the volume's flow-pressure
   coefficient), so it stores q - g dp and leaves g dp unstored: over the run at most
   dt g_max sum|dp|, with g at its largest (every port's orifice laminar at its widest
   opening of the run) and sum|dp| the pressure's total variation, taken from the run;
4. cavitation only adds oil, and only in a volume whose pressure reached zero.

The mass balance's error of a volume over the run, the ports' oil less its growth and its
stored oil, is then its unstored less its cavitated oil: rig/studies/oil_balance.py
prints it per volume and article. The power steering's supply line and cylinder, which
the plant does not step as such volumes, are balanced at every substep too (their test's
docstring).
"""
import math

import numpy as np
import pytest

from rig.config import SHIPPED_CONFIG, RigSetup, default_scenario, parse_overrides
from rig.sim.replay import replay
from tests.conftest import eq7_as_printed

ROUNDING = 1e-9          # of the oil through a volume: sums of ~1e5 terms in float64


class Substeps:
    """The state after every substep of a run (index 0: before the first), as an array
    whose column i is state slot i; only the slots in `keep` are kept for the substeps
    between the first and the last (a plant of a million substeps)."""

    def __init__(self, first, rows, last, keep):
        self.keep = keep
        self.first, self.last = first, last
        self._rows = np.array(rows)

    def __getitem__(self, index):
        _, i = index
        if self.keep is None:
            return self._rows[:, i]
        return self._rows[:, self.keep.index(i)]

    def __len__(self):
        return len(self._rows)


def replay_by_substep(monkeypatch, tmp_path, article, plant_cls, n_args, keep=None,
                      **overrides):
    """Replay the article's default scenario with plant_cls.step run one substep at a time
    (the same substeps, so the same replay), keeping the state (or its slots `keep`, a list
    or a function of the plant giving one) after each. Returns (plant, Substeps)."""
    bench = SHIPPED_CONFIG / article / "bench.toml"
    setup = RigSetup(bench, default_scenario(bench),
                     {tuple(k.split(".")): v for k, v in overrides.items()})
    rows, plants = [], []
    original = plant_cls.step
    slots = []

    def take(x):
        return x.copy() if keep is None else x[slots]

    def step(self, *args):
        n = args[n_args] if len(args) > n_args and args[n_args] is not None \
            else self.n_substeps
        if not plants:
            plants.append((self, self.state.copy()))
            if keep is not None:
                slots.extend(keep(self) if callable(keep) else keep)
            rows.append(take(self.state))
        y = None
        for _ in range(n):
            y = original(self, *args[:n_args], 1)
            rows.append(take(self.state))
        return y

    monkeypatch.setattr(plant_cls, "step", step)
    if hasattr(plant_cls, "step_delayed"):
        # a period split by the transport delay in one call: its two parts, each by substep
        def step_delayed(self, earlier, now, n_earlier, *refs):
            step(self, earlier, *refs, n_earlier)
            return step(self, now, *refs, self.n_substeps - n_earlier)
        monkeypatch.setattr(plant_cls, "step_delayed", step_delayed)
    replay(setup, tmp_path / f"{article}.mcap")
    assert len(plants) == 1
    plant, first = plants[0]
    return plant, Substeps(first, rows, plant.state.copy(), None if keep is None else slots)


def balance(states, ports, ledger, growth_m3):
    """(ports' oil less the growth, stored + unstored - cavitated, the oil through the
    volume) over the run; ports: {ledger slot: +1 in, -1 out}; ledger: the volume's first
    slot (stored, unstored, cavitated)."""
    d = states.last - states.first
    ports_oil = sum(sign * d[i] for i, sign in ports.items())
    through = sum(abs(d[i]) for i in ports) + abs(growth_m3)
    return ports_oil - growth_m3, d[ledger] + d[ledger + 1] - d[ledger + 2], through


def stored_by_substep(states, pressure, volume_m3, beta):
    """sum V/beta dp up to each substep (0 before the first), V at each substep's end (the
    mechanism moved before the volumes), beta a number or one per substep (at its start)."""
    p = states[:, pressure]
    return np.concatenate(([0.0], np.cumsum(volume_m3[1:] / beta * np.diff(p))))


def laminar_g(cq, area_m2, rho, p_transition_pa):
    """The orifice's flow-pressure coefficient at its largest: laminar, dq/ddp =
    Cq A sqrt(2/rho)/sqrt(p_tr) (the laminar segment meets the turbulent law at p_tr)."""
    return cq * area_m2 * math.sqrt(2.0 / rho) / math.sqrt(p_transition_pa)


def check_volume(name, states, pressure, ports, ledger, growth_m3, storage_m3, dt_s, g_max):
    """The four checks of the module's docstring for one volume (the stored oil at every
    substep: storage_m3 is stored_by_substep's path, so that a wrong compliance shows where
    the pressure moves, even if it ends where it began); returns (the oil through it, its
    unstored oil and that oil's bound, its cavitated oil), m^3."""
    ports_oil, kept, through = balance(states, ports, ledger, growth_m3)
    assert through > 0.0, f"{name}: no oil went through it"
    assert ports_oil == pytest.approx(kept, abs=ROUNDING * through), name
    d = states.last - states.first
    stored, unstored, cavitated = d[ledger], d[ledger + 1], d[ledger + 2]
    path = states[:, ledger] - states[:, ledger][0]
    assert np.max(np.abs(path - storage_m3)) <= ROUNDING * through, name
    assert stored == pytest.approx(storage_m3[-1], abs=ROUNDING * through), name
    p = states[:, pressure]
    bound = dt_s * g_max * float(np.sum(np.abs(np.diff(p))))
    assert abs(unstored) <= bound, (name, unstored / through, bound / through)
    assert cavitated >= 0.0, name
    if p.min() > 0.0:
        assert cavitated == 0.0, name
    return through, unstored, bound, cavitated


def assert_idle(states, layout, idle):
    """The ports that carried no oil over the run are those named (the checks above cannot
    see a port's wiring when it carried nothing)."""
    d = states.last - states.first
    assert {m.name for m in layout if m.name.startswith("OIL_") and d[m] == 0.0} == idle


# --- the closed-centre rig -------------------------------------------------------------------


@pytest.mark.parametrize("mode", ["closed_centre", "open_centre"])
def test_the_closed_centre_rig_keeps_its_oil(monkeypatch, tmp_path, mode):
    from rig_plant_models.closed_centre_ehps.steering_rig import Ledger, State, SteeringRigPlant
    plant, x = replay_by_substep(monkeypatch, tmp_path, "closed_centre_ehps", SteeringRigPlant,
                                 3, **{"controller.mode": mode})
    q = plant.params
    dt = q.substep_s
    rack = x[:, State.X_RW]

    def beta(pressure):
        """eq 7's oil at each substep's start pressure (absolute), in series with the wall"""
        oil = eq7_as_printed(np.maximum(x[:, pressure][:-1], 1.0e3), q.oil_bulk_modulus_pa,
                           q.air_fraction, q.air_exponent, q.atmospheric_pressure_pa)
        return 1.0 / (1.0 / oil + 1.0 / q.wall_bulk_modulus_pa)

    ap, al = q.piston_area_m2, q.load_piston_area_m2
    g = lambda area: laminar_g(q.flow_coefficient, area, q.oil_density_kg_m3,  # noqa: E731
                               q.laminar_transition_pa)
    # the widest openings of the run: a servo valve's area is its gradient times its spool
    # position (the 4 chamber valves; meter-in and meter-out at once at most); the load
    # valve's, the leak plus the gradient times its spool's magnitude
    spool = np.column_stack([x[:, State.VALVE0 + 3 * k] for k in range(5)])
    w = q.servo_area_gradient_m2 * q.servo_rated_stroke
    chamber_area = w * max(spool[:, :4].max(), 0.0)
    if mode == "open_centre":       # the bridge's edges, at most their full opening
        chamber_area = q.oc_area_max_m2
    load_area = q.load_valve_leak_area_m2 + q.load_valve_area_m2 * np.abs(spool[:, 4]).max()
    sides = {
        "right": (State.P_RIGHT, {Ledger.OIL_SOURCE_TO_RIGHT: 1, Ledger.OIL_RIGHT_TO_TANK: -1,
                                  Ledger.OIL_TANK_TO_RIGHT: 1},
                  Ledger.STORED_RIGHT, q.chamber_volume_m3 + ap * rack, ap),
        "left": (State.P_LEFT, {Ledger.OIL_SOURCE_TO_LEFT: 1, Ledger.OIL_LEFT_TO_TANK: -1,
                                Ledger.OIL_TANK_TO_LEFT: 1},
                 Ledger.STORED_LEFT, q.chamber_volume_m3 - ap * rack, -ap),
        "load A": (State.P_LOAD_A, {Ledger.OIL_SUPPLY_TO_LOAD_A: 1, Ledger.OIL_LOAD_A_TO_TANK: -1},
                   Ledger.STORED_LOAD_A, q.load_chamber_volume_m3 + al * rack, al),
        "load B": (State.P_LOAD_B, {Ledger.OIL_SUPPLY_TO_LOAD_B: 1, Ledger.OIL_LOAD_B_TO_TANK: -1},
                   Ledger.STORED_LOAD_B, q.load_chamber_volume_m3 - al * rack, -al),
    }
    for name, (pressure, ports, ledger, volume, area) in sides.items():
        if name.startswith("load"):
            g_max = 2 * g(load_area)
        else:   # the valves' two edges and the suction valve
            g_max = 2 * g(chamber_area) + g(q.suction_area_m2)
        *_, cavitated = check_volume(name, x, pressure, ports, ledger, area * (rack[-1] - rack[0]),
                                     stored_by_substep(x, pressure, volume, beta(pressure)), dt,
                                     g_max)
        assert cavitated == 0.0 and x[:, pressure].min() > 0.0, name
    # closed centre: no pump volume; open centre: the pump never reaches the relief's
    # cracking pressure in this scenario; the chambers stay above tank pressure, so their
    # suction valves stay shut (tests/test_closed_centre_ehps.py opens them)
    idle = {"OIL_RELIEF", "OIL_TANK_TO_RIGHT", "OIL_TANK_TO_LEFT"}
    assert_idle(x, Ledger, idle | {"OIL_PUMP"} if mode == "closed_centre" else idle)
    if mode == "open_centre":
        # the pump volume: the pump in, the relief and the two opening edges out; the
        # relief's coefficient is its laminar gain (pump flow per bar)
        g_pump = 2 * g(q.oc_area_max_m2) + q.pump_flow_m3_s / 1.0e5
        v = np.full(len(x), q.pump_volume_m3)
        check_volume("pump", x, State.P_PUMP, {Ledger.OIL_PUMP: 1, Ledger.OIL_RELIEF: -1,
                                           Ledger.OIL_SOURCE_TO_RIGHT: -1, Ledger.OIL_SOURCE_TO_LEFT: -1},
                     Ledger.STORED_PUMP, 0.0, stored_by_substep(x, State.P_PUMP, v, beta(State.P_PUMP)),
                     dt, g_pump)


# --- the asymmetric steering unit at its end stop ------------------------------------------


def test_the_end_stop_unit_keeps_its_oil(monkeypatch, tmp_path):
    """The fill from tank pressure, the step onto the end stop and 0.3 s of the hold (its
    2 us substep makes the whole 3.5 s a few million substeps)."""
    from rig_plant_models.steering_unit_end_stop.unit import EndStopPlant, Ledger, Param, State
    volumes = {  # pressure: (ports, volume parameter), the circuit of the paper's Fig. 4
        State.P1: ({Ledger.OIL_SUPPLY_TO_P1: 1, Ledger.OIL_P1_TO_P2R: -1, Ledger.OIL_P1_TO_PL: -1,
                Ledger.OIL_P1_TO_P2: -1, Ledger.OIL_RELIEF: -1}, Param.V1, Ledger.STORED_P1),
        State.P2: ({Ledger.OIL_P2R_TO_P2: 1, Ledger.OIL_P1_TO_P2: 1, Ledger.OIL_P2_TO_TANK: -1}, Param.V2,
               Ledger.STORED_P2),
        State.P2R: ({Ledger.OIL_P1_TO_P2R: 1, Ledger.OIL_P2R_TO_P2: -1, Ledger.OIL_GEAR_SET: -1}, Param.V2R,
                Ledger.STORED_P2R),
        State.PR: ({Ledger.OIL_GEAR_SET: 1, Ledger.OIL_TANK_TO_PR: 1}, Param.VR, Ledger.STORED_PR),
        State.PL: ({Ledger.OIL_P1_TO_PL: 1, Ledger.OIL_PL_TO_TANK: -1, Ledger.OIL_TANK_TO_PL: 1}, Param.VL,
               Ledger.STORED_PL),
    }
    plant, x = replay_by_substep(monkeypatch, tmp_path, "steering_unit_end_stop", EndStopPlant,
                                 1, keep=list(volumes) + [v[2] for v in volumes.values()],
                                 **{"scenario.duration_s": 0.8})
    q = plant._p
    g_edge = laminar_g(q[Param.CD], q[Param.A_FULL], q[Param.RHO], q[Param.P_TRANSITION])
    g_max = {  # every port's largest coefficient, the edges at full opening
        State.P1: 3 * g_edge + laminar_g(q[Param.CD], q[Param.A1314], q[Param.RHO], q[Param.P_TRANSITION])
        + q[Param.RELIEF_GAIN],
        State.P2: g_edge + laminar_g(q[Param.CD], max(q[Param.A1314], q[Param.A10]), q[Param.RHO],
                                 q[Param.P_TRANSITION]) * 2,
        State.P2R: 2 * g_edge + q[Param.LEAKAGE],
        State.PR: q[Param.LEAKAGE] + q[Param.CHECK_A2] + 2 * q[Param.CHECK_A1] * q[Param.TANK_PRESSURE],
        State.PL: 2 * g_edge + q[Param.CHECK_A2] + 2 * q[Param.CHECK_A1] * q[Param.TANK_PRESSURE],
    }
    for pressure, (ports, volume, ledger) in volumes.items():
        p = x[:, pressure]
        assert p.min() > 1.0e3            # above the kernel's floor of eq 7 (p = 0 divides)
        beta = eq7_as_printed(p[:-1], q[Param.BETA0], q[Param.AIR_FRACTION], q[Param.AIR_EXPONENT],
                            q[Param.P_ATM])
        storage = stored_by_substep(x, pressure, np.full(len(p), q[volume]), beta)
        check_volume(State(pressure).name, x, pressure, ports, ledger, 0.0, storage, q[Param.DT],
                     g_max[pressure])
    # the left port is held above tank pressure: its check valve never opens
    assert_idle(x, Ledger, {"OIL_TANK_TO_PL"})



# --- the wheel loader's orbital steering unit -----------------------------------------------


def test_the_wheel_loader_keeps_its_oil(monkeypatch, tmp_path):
    from rig_plant_models.wheel_loader_osp.loader import Ledger, LoaderPlant, Param, State
    volumes = {  # pressure: (ports, volume), the circuit of the paper's Fig. 2 as modelled
        State.P_PUMP: {Ledger.OIL_PUMP: 1, Ledger.OIL_PUMP_TO_CF: -1, Ledger.OIL_PUMP_TO_EF: -1},
        State.P_CF: {Ledger.OIL_PUMP_TO_CF: 1, Ledger.OIL_CF_TO_G1: -1, Ledger.OIL_CF_TO_G2: -1,
                 Ledger.OIL_CF_TO_RIGHT_EHI: -1, Ledger.OIL_CF_TO_LEFT_EHI: -1},
        State.P_LS: {Ledger.OIL_G1_TO_LS: 1, Ledger.OIL_G2_TO_LS: 1, Ledger.OIL_RIGHT_TO_LS_EHI: 1,
                 Ledger.OIL_LEFT_TO_LS_EHI: 1, Ledger.OIL_LS_TO_TANK: -1},
        State.P_G1: {Ledger.OIL_CF_TO_G1: 1, Ledger.OIL_G1_TO_LEFT: -1, Ledger.OIL_G1_TO_LS: -1,
                 Ledger.OIL_GEROTOR: -1},
        State.P_G2: {Ledger.OIL_CF_TO_G2: 1, Ledger.OIL_GEROTOR: 1, Ledger.OIL_G2_TO_RIGHT: -1,
                 Ledger.OIL_G2_TO_LS: -1},
        State.P_RIGHT: {Ledger.OIL_G2_TO_RIGHT: 1, Ledger.OIL_RIGHT_TO_TANK: -1, Ledger.OIL_CF_TO_RIGHT_EHI: 1,
                    Ledger.OIL_RIGHT_TO_TANK_EHI: -1, Ledger.OIL_RIGHT_TO_LS_EHI: -1,
                    Ledger.OIL_TANK_TO_RIGHT: 1},
        State.P_LEFT: {Ledger.OIL_G1_TO_LEFT: 1, Ledger.OIL_LEFT_TO_TANK: -1, Ledger.OIL_CF_TO_LEFT_EHI: 1,
                   Ledger.OIL_LEFT_TO_TANK_EHI: -1, Ledger.OIL_LEFT_TO_LS_EHI: -1,
                   Ledger.OIL_TANK_TO_LEFT: 1},
    }
    ledger = {State.P_PUMP: "PUMP", State.P_CF: "CF", State.P_LS: "LS", State.P_G1: "G1", State.P_G2: "G2",
              State.P_RIGHT: "RIGHT", State.P_LEFT: "LEFT"}
    plant, x = replay_by_substep(monkeypatch, tmp_path, "wheel_loader_osp", LoaderPlant, 3,
                                 keep=list(volumes) + [State.ALPHA]
                                 + [getattr(Ledger, f"STORED_{v}") for v in ledger.values()])
    q = plant._p
    # the cylinder's length between its pins on the two frames (law of cosines), its
    # extension from straight ahead; the right chamber grows with it
    lf, lr, a0 = q[Param.LEVER_FRONT], q[Param.LEVER_REAR], q[Param.CYL_ANGLE0]
    length = np.sqrt(lf ** 2 + lr ** 2 - 2 * lf * lr * np.cos(a0 + x[:, State.ALPHA]))
    ext = length - math.sqrt(lf ** 2 + lr ** 2 - 2 * lf * lr * math.cos(a0))
    area = q[Param.CYL_AREA]
    size = {State.P_PUMP: np.full(len(x), q[Param.V_PUMP]), State.P_CF: np.full(len(x), q[Param.V_CF]),
            State.P_LS: np.full(len(x), q[Param.V_LS]), State.P_G1: np.full(len(x), q[Param.V_GEROTOR]),
            State.P_G2: np.full(len(x), q[Param.V_GEROTOR]),
            State.P_RIGHT: q[Param.V_CYLINDER_CENTRE] + area * ext,
            State.P_LEFT: q[Param.V_CYLINDER_CENTRE] - area * ext}
    growth = {State.P_RIGHT: area * (ext[-1] - ext[0]), State.P_LEFT: -area * (ext[-1] - ext[0])}
    g = lambda a: laminar_g(q[Param.CQ], a, q[Param.RHO], q[Param.P_TRANSITION])  # noqa: E731
    g_max = {  # every port's orifice laminar at its full area (a bound, not the run's)
        State.P_PUMP: g(q[Param.PV_CF_AREA]) + g(q[Param.PV_EF_AREA])
        + (q[Param.PUMP_FLOW_MAX] - q[Param.STANDBY_FLOW]) / q[Param.PUMP_BAND],
        State.P_CF: g(q[Param.PV_CF_AREA]) + 2 * g(q[Param.IN_AREA]) + 2 * g(q[Param.EHI_AREA]),
        State.P_LS: 2 * g(q[Param.LS_AREA]) + 2 * g(q[Param.EHI_LS_AREA]) + g(q[Param.LS_DRAIN_AREA]),
        State.P_G1: g(q[Param.IN_AREA]) + g(q[Param.OUT_AREA]) + g(q[Param.LS_AREA]) + q[Param.GEROTOR_LEAK],
        State.P_G2: g(q[Param.IN_AREA]) + g(q[Param.OUT_AREA]) + g(q[Param.LS_AREA]) + q[Param.GEROTOR_LEAK],
        State.P_RIGHT: g(q[Param.OUT_AREA]) + g(q[Param.RET_AREA]) + 2 * g(q[Param.EHI_AREA])
        + g(q[Param.EHI_LS_AREA]) + g(q[Param.SUCTION_AREA]),
    }
    g_max[State.P_LEFT] = g_max[State.P_RIGHT]
    created = 0.0
    for pressure, ports in volumes.items():
        name = ledger[pressure]
        p = x[:, pressure]
        # eq 7's oil at each substep's start pressure (absolute), in series with the wall
        oil = eq7_as_printed(np.maximum(p[:-1], 1.0e3), q[Param.OIL_BULK_MODULUS],
                           q[Param.AIR_FRACTION], q[Param.AIR_EXPONENT], q[Param.P_ATM])
        beta = 1.0 / (1.0 / oil + 1.0 / q[Param.WALL_BULK_MODULUS])
        *_, cavitated = check_volume(name, x, pressure, ports, getattr(Ledger, f"STORED_{name}"),
                                     growth.get(pressure, 0.0),
                                     stored_by_substep(x, pressure, size[pressure], beta),
                                     q[Param.DT], g_max[pressure])
        created += cavitated
    # the oil is real: air, absolute pressures and the suction valves keep every volume
    # above vacuum, and the clamp at zero creates nothing
    assert created == 0.0
    assert min(x[:, v].min() for v in volumes) > 0.0
    d = x.last - x.first
    assert d[Ledger.OIL_TANK_TO_LEFT] > 0.0           # the stop draws the left port from tank


def test_the_loader_s_valve_edges_lose_no_oil_between_their_ports():
    """The OSP's and the EHi valve's edges return each port's change of net inflow: summed
    over the ports they are minus the oil to tank, through the one edge that drains to it
    (orifice_flow of that edge, here), whatever the pressures; and every conductance is
    >= 0. (The EHi's LS edge once took its oil into the LS line from nowhere: its fed port
    did not lose it. The replay's LS edge carries no oil, so only this test sees it.)"""
    from rig_plant_models.hydraulics import orifice_flow
    from rig_plant_models.wheel_loader_osp.loader import _ehi_edges, _osp_edges
    rng = np.random.default_rng(7)
    cq, rho, ptr, pt = 0.65, 870.0, 2e5, 1e5
    for _ in range(200):
        p = rng.uniform(0.0, 200e5, 6)        # CF, inlet, outlet, fed, return, LS
        a = rng.uniform(0.0, 2e-6, 4)
        r = _osp_edges(*a, *p, pt, cq, rho, ptr)
        to_tank = orifice_flow(a[2], p[4] - pt, cq, rho, ptr)[0]
        assert sum(r[0::2]) == pytest.approx(-to_tank, rel=1e-12, abs=1e-18)
        assert min(r[1::2]) >= 0.0
        r = _ehi_edges(a[0], a[1], p[0], p[3], p[4], p[5], pt, cq, rho, ptr)
        to_tank = orifice_flow(a[0], p[4] - pt, cq, rho, ptr)[0]
        assert sum(r[0::2]) == pytest.approx(-to_tank, rel=1e-12, abs=1e-18)
        assert min(r[1::2]) >= 0.0


# --- the power steering's supply line and cylinder ------------------------------------------


def test_the_power_steering_keeps_its_oil(monkeypatch, tmp_path):
    """The supply line is a ladder of nodes (capacitance C_i, eq 5) joined by branch flows;
    the pump feeds the first (less the relief), the valve draws on the last. Only the end
    nodes have a flow-pressure coefficient (the relief's gain, the valve's dQ_s/dP_s), so
    at every substep the line's oil so far, sum C_i dp_i, is the pump's less the relief's
    and the valve's, less the end nodes' unstored oil, sum dt g dp over the substeps (the
    linearly implicit step's share, rig_plant_models.hydraulics.kept_volume_step), with g the
    valve's (eq 11-12 at the substep's twist and start pressures) and the relief's. The
    cylinder is one differential volume, V_half/(2 beta) (eq 13), fed by the bridge's load
    flow and grown by the piston's travel relative to the housing, its unstored oil
    likewise. Both to rounding. The first 1.5 s of the 1 rad/s steer, 10 us substeps."""
    from rig_plant_models.hps_variable_ratio.mechanics import Q_C, Q_H, Q_P, Q_R
    from rig_plant_models.hps_variable_ratio.plant import (
        I_NODES,
        I_PL,
        I_Q,
        HpsPlant,
        HydParam,
        Ledger,
        valve_flows,
    )
    ports = [Ledger.OIL_PUMP, Ledger.OIL_RELIEF, Ledger.OIL_TO_VALVE, Ledger.OIL_TO_LOAD]
    plant, x = replay_by_substep(
        monkeypatch, tmp_path, "hps_variable_ratio", HpsPlant, 1,
        keep=lambda pl: list(range(I_NODES, I_NODES + pl.n_nodes)) + ports
        + [I_PL, I_Q + Q_R, I_Q + Q_H, I_Q + Q_C, I_Q + Q_P], **{"scenario.duration_s": 1.5})
    q, n = plant._p, plant.n_nodes

    def so_far(i):
        return x[:, i] - x[:, i][0]

    def unstored(i, g):              # sum dt g dp up to each substep, g at each's start
        return np.concatenate(([0.0], np.cumsum(q[HydParam.DT] * g * np.diff(x[:, i]))))

    line = sum(c * so_far(I_NODES + i) for i, c in enumerate(plant.caps))
    oil = so_far(Ledger.OIL_PUMP) - so_far(Ledger.OIL_RELIEF) - so_far(Ledger.OIL_TO_VALVE)
    through = so_far(Ledger.OIL_PUMP)[-1] + so_far(Ledger.OIL_TO_VALVE)[-1]
    # the valve's coefficients at each substep: the twist after the mechanics' update, the
    # pressures at the substep's start
    twist = x[:, I_Q + Q_C] - x[:, I_Q + Q_P]
    ps, pl = x[:, I_NODES + n - 1], x[:, I_PL]
    g = np.array([valve_flows(twist[k + 1], ps[k], pl[k], q)[2:] for k in range(len(x) - 1)])
    relief = np.where(x[:, I_NODES][:-1] > q[HydParam.RELIEF_PRESSURE], q[HydParam.RELIEF_GAIN], 0.0)
    u = unstored(I_NODES, relief) + unstored(I_NODES + n - 1, g[:, 0])
    assert through > 0.0 and x[:, I_NODES].min() > 0.0
    assert np.max(np.abs(oil - line - u)) <= ROUNDING * through
    assert np.max(np.abs(u)) > 1e3 * ROUNDING * through      # the check sees the scheme
    # the cylinder
    growth = q[HydParam.PISTON_AREA] * (so_far(I_Q + Q_R) - so_far(I_Q + Q_H))
    load = q[HydParam.V_HALF] / (2 * q[HydParam.BETA]) * so_far(I_PL)
    fed = so_far(Ledger.OIL_TO_LOAD)
    through = np.max(np.abs(fed)) + np.max(np.abs(growth))
    assert through > 0.0
    u = unstored(I_PL, -g[:, 1])
    assert np.max(np.abs(fed - growth - load - u)) <= ROUNDING * through
    # the line never reaches the relief's cracking pressure in this manoeuvre
    assert_idle(x, Ledger, {"OIL_RELIEF"})


def test_the_oil_balance_tool_reads_each_volume_from_the_replay_s_ledger(capsys, tmp_path):
    """rig/studies/oil_balance.py: strict JSON of each volume's stored, unstored and
    cavitated oil, as the replay's ledger has them; a missing bench is one line, exit 2."""
    import json

    from rig.studies import oil_balance
    bench = SHIPPED_CONFIG / "steering_unit_end_stop" / "bench.toml"
    scenario = tmp_path / "short.toml"          # the default hold, its first 0.6 s
    scenario.write_text(default_scenario(bench).read_text().replace("duration_s = 3.5",
                                                                    "duration_s = 0.6"))
    assert oil_balance.main([str(bench), str(scenario), "--json"]) == 0
    [out] = json.loads(capsys.readouterr().out)
    setup = RigSetup(bench, scenario)
    assert setup.scenario.duration_s == 0.6
    ledger = replay(setup, tmp_path / "run.mcap").oil_ledger
    assert sorted(out["volumes"]) == ["p1", "p2", "p2r", "pl", "pr"]
    for v, kept in out["volumes"].items():
        assert kept == {k: ledger[f"{k}_{v}"] for k in ("stored", "unstored", "cavitated")}
    assert out["through_m3"] == pytest.approx(
        sum(abs(x) for k, x in ledger.items() if k.startswith("oil_")), rel=1e-12)
    assert oil_balance.main([str(tmp_path / "none.toml")]) == 2
    err = capsys.readouterr().err.splitlines()
    assert len(err) == 1 and err[0].startswith("rig: ") and "none.toml" in err[0]


def test_rig_replay_says_when_the_plant_cavitated(tmp_path, capsys):
    """The wheel loader's quarter-turn stop without its suction valves and with air-free
    oil pulls its left chamber to zero pressure: the replay's summary names the oil the
    clamp created there, as the ledger has it; with its oil and valves as shipped, and the
    closed-centre rig's default replay, nothing cavitates and nothing is said of it."""
    from rig.cli import main
    bench = SHIPPED_CONFIG / "wheel_loader_osp" / "bench.toml"
    scenario = default_scenario(bench)
    ideal = ["plant.suction_valve.area_m2=0", "plant.oil.air_fraction=0"]
    assert main(["replay", str(scenario), "--out", str(tmp_path / "wl.mcap"),
                 "--no-progress", *[a for kv in ideal for a in ("--set", kv)]]) == 0
    out = capsys.readouterr().out.splitlines()
    [line] = [ln for ln in out if ln.startswith("the plant cavitated:")]
    ledger = replay(RigSetup(bench, scenario, parse_overrides(ideal)),
                    tmp_path / "again.mcap").oil_ledger
    assert f"{ledger['cavitated_left'] * 1e6:.2f} cm3 of oil in left" in line
    assert ledger["cavitated_left"] > 0.0
    assert main(["replay", str(scenario), "--out", str(tmp_path / "wl2.mcap"),
                 "--no-progress"]) == 0
    assert "cavitated" not in capsys.readouterr().out
    bench = SHIPPED_CONFIG / "closed_centre_ehps" / "bench.toml"
    assert main(["replay", str(default_scenario(bench)), "--out", str(tmp_path / "cc.mcap"),
                 "--no-progress"]) == 0
    assert "cavitated" not in capsys.readouterr().out
