"""The bench's timing in replays (transport delay), CAN FD frames and rates, and the flat
boost curve's two properties. Each against an independent computation: frame times summed
by hand from the frame format, the plant stepped substep by substep, eq 5 by finite
differences."""
import math

import numpy as np
import pytest

from rig.canbus.codec import (
    FD_LENGTHS,
    RigCodec,
    fd_frame_bits_worst_case,
    frame_bits_worst_case,
    frame_time_s,
)
from rig.config import RigSetup
from rig.logs.reader import read_log
from rig.logs.signals import OSCILLATION_THRESHOLD_BAR, load_pressure_oscillation
from rig.sim.replay import replay
from rig_controllers.closed_centre_ehps import valve as cc_valve
from tests.conftest import CONFIG, SINE, STEP, make_setup

BENCH_FD = CONFIG / "bench_fd.toml"


def fd_setup(scenario=SINE, **over):
    return RigSetup(BENCH_FD, scenario, {tuple(k.split(".")): v for k, v in over.items()})


def test_fd_frame_bits_from_the_frame_format():
    # 16 data bytes: nominal phase SOF+id+RRS+IDE+FDF+res+BRS = 17, stuffed +4, then CRC
    # delimiter, ACK, ACK delimiter, EOF, IFS = 13; data phase ESI+DLC+128 = 133, stuffed
    # +33, stuff count 4, CRC-17, fixed stuff bits 6
    assert fd_frame_bits_worst_case(16) == (34, 133 + 33 + 4 + 17 + 6)
    # 12 bytes, under 16: CRC-17 too (ESI+DLC+96 = 101, stuffed +25)
    assert fd_frame_bits_worst_case(12) == (34, 101 + 25 + 4 + 17 + 6)
    # 20 bytes and up: CRC-21 and 7 fixed stuff bits
    assert fd_frame_bits_worst_case(20) == (34, 165 + 41 + 4 + 21 + 7)
    # the time: the nominal bits at the nominal rate, the data bits at the data rate
    assert frame_time_s(16, 1e6, True, 5e6) == pytest.approx(34 / 1e6 + 193 / 5e6, rel=1e-12)
    # frames up to 8 bytes go classic; above, an FD frame at a faster data phase is shorter
    # than the same bytes in classic frames
    assert frame_time_s(8, 1e6, True, 5e6) == frame_bits_worst_case(8) / 1e6
    assert frame_time_s(16, 1e6, True, 5e6) < 2 * frame_time_s(8, 1e6)
    times = [frame_time_s(n, 1e6, True, 5e6) for n in FD_LENGTHS if n > 8]
    assert all(a < b for a, b in zip(times, times[1:]))


def test_fd_bus_load_and_delay_from_the_dbc():
    codec = RigCodec(CONFIG / "closed_centre_ehps_fd.dbc")
    frames = {f.name: f for f in codec.frames}
    assert frames["SENSOR_ALL"].length == 16 and frames["COMMAND_ALL"].length == 12
    sensor = (34 + fd_frame_bits_worst_case(16)[1] / 8.0) * 1e-6     # 1 Mbit/s, 8 Mbit/s
    command = (34 + fd_frame_bits_worst_case(12)[1] / 8.0) * 1e-6
    status = frame_bits_worst_case(8) * 1e-6
    safety = frame_bits_worst_case(3) * 1e-6             # the bench's safety frame, 1 kHz
    load, _ = codec.bus_load(5000.0, 1_000_000, True, 8_000_000)
    assert load == pytest.approx(5000 * (sensor + command) + 10 * status + 1000 * safety,
                                 rel=1e-12)
    # the loop's frames within the 60 % that chose 5 kHz; with the safety frame under the
    # rig's 80 %
    assert 5000 * (sensor + command) + 10 * status < 0.60 and load < 0.80
    s = fd_setup()
    assert s.bus_load == pytest.approx(load)
    assert s.transport_delay_s == pytest.approx(sensor + 1.0e-4 + command)
    # classic: three sensor frames, compute, two command frames
    c = make_setup()
    lengths = {f.name: f.length for f in c.codec.frames}
    bits = sum(frame_bits_worst_case(lengths[n]) for n in
               ("SENSOR_STEERING", "SENSOR_PRESSURE", "SENSOR_LOAD", "COMMAND_ASSIST",
                "COMMAND_LOAD"))
    assert c.transport_delay_s == pytest.approx(bits * 1e-6 + 1.0e-4)
    assert make_setup(**{"loop.transport_delay": "none"}).transport_delay_s == 0.0


def test_the_delay_holds_the_earlier_commands_for_the_delay():
    """PlantNode with a 2.3-period delay against the plant stepped substep by substep with
    each command from the time it was taken plus the delay."""
    import can

    from rig.sim.plant_node import PlantNode
    from rig_plant_models.closed_centre_ehps import ClosedCentreRigPlant
    setup = make_setup(STEP)
    n_sub = round(setup.period_s / setup.plant.simulation.substep_s)
    delay_substeps = 2 * n_sub + 3
    bus = can.Bus(interface="lockstep", channel="delay-test")
    node = PlantNode(setup, bus, transport_delay_s=delay_substeps * setup.plant.simulation.substep_s)
    assert (node.delay_periods, node.delay_substeps) == (2, 3)
    ref = ClosedCentreRigPlant(setup)
    rng = np.random.default_rng(7)
    taken = []                                     # commands taken at cycle k
    safe = list(node.safe_commands)
    for k in range(12):
        cmd = [float(rng.uniform(0.1, 0.9)) for _ in range(4)] + [float(rng.uniform(-0.5, 0.5))]
        node.valves = list(cmd)
        taken.append(cmd)
        y = node.advance(k)
        # reference: substep s of period k runs the command taken at cycle j with
        # j*n_sub + delay <= k*n_sub + s
        for s_ in range(n_sub):
            j = (k * n_sub + s_ - delay_substeps) // n_sub
            c = taken[j] if j >= 0 else safe
            ref.plant.step(c, ref.theta[k], ref.omega[k], 1)
        np.testing.assert_allclose(y[:len(ref.SENSORS)], ref.plant.outputs()[:len(ref.SENSORS)],
                                   rtol=1e-12, atol=1e-9)
    bus.shutdown()


def test_a_delayed_period_in_one_kernel_call_is_the_two_calls_to_the_bit():
    """SteeringRigPlant.step_delayed (one kernel call for a period split by the transport
    delay) against step over the earlier substeps then step over the rest: the same state
    and outputs bit for bit, so that a replay's log is the same either way."""
    from rig_plant_models.closed_centre_ehps import ClosedCentreRigPlant
    setup = make_setup(STEP)
    one, two = ClosedCentreRigPlant(setup).plant, ClosedCentreRigPlant(setup).plant
    rng = np.random.default_rng(11)
    earlier = [0.2, 0.1, 0.3, 0.1, 0.0]
    for k in range(40):
        now = [float(rng.uniform(0.0, 1.0)) for _ in range(4)] + [float(rng.uniform(-1, 1))]
        n = int(rng.integers(1, one.n_substeps))
        theta, omega = 0.3 * math.sin(0.1 * k), 0.03 * math.cos(0.1 * k)
        y1 = one.step_delayed(earlier, now, n, theta, omega).copy()
        two.step(earlier, theta, omega, n)
        y2 = two.step(now, theta, omega, one.n_substeps - n).copy()
        assert y1.tobytes() == y2.tobytes(), k
        assert one.state.tobytes() == two.state.tobytes(), k
        earlier = now


def test_the_linear_model_carries_the_delay():
    from rig_controllers.closed_centre_ehps.linear import SteeringLoopModel
    s = make_setup()
    m = SteeringLoopModel(s)
    w = 2 * math.pi * 50.0
    phase = np.angle(complex(m.delay()(1j * w)))
    assert phase == pytest.approx(-w * (0.5 * s.period_s + s.transport_delay_s), abs=0.01)


def test_flat_curve_lower_gain_and_smaller_dp_dq_at_equal_pressure():
    """Eq 5 by finite differences: at the same load pressure the flat curve's boost gain
    dp/dT is lower and |dp/dq_l| is 2/3 of the original's (its valve is made for 1.5 times
    the flow)."""
    from scipy.optimize import brentq
    s = make_setup()
    orig, flat = cc_valve(s, "original"), cc_valve(s, "flat")
    for p_bar in (20.0, 60.0, 100.0):
        out = {}
        for name, v in (("orig", orig), ("flat", flat)):
            t = brentq(lambda x, v=v, p=p_bar: v.load_pressure(x) - p * 1e5, 0.0, 20.0)
            h, dq = 1e-4, 1e-7                       # Nm; m^3/s of load flow
            gain = (v.load_pressure(t + h) - v.load_pressure(t - h)) / (2 * h)
            dpdq = (v.load_pressure(t, dq / v.pump_flow_m3_s)
                    - v.load_pressure(t, -dq / v.pump_flow_m3_s)) / (2 * dq)
            out[name] = gain, dpdq
        assert out["flat"][0] < 0.8 * out["orig"][0]
        assert out["flat"][1] / out["orig"][1] == pytest.approx(2 / 3, rel=0.02)


def test_fd_replay_sends_fd_frames_at_5khz(tmp_path):
    out = tmp_path / "fd.mcap"
    r = replay(fd_setup(**{"scenario.duration_s": 0.2}), out)
    assert r.cycles == 1000 and r.final_state == "running"
    log = read_log(out, decode={"/can/rx", "/can/tx"})
    rx = log.channels["/can/rx"].payloads[-1]["items"]
    assert [(i["id"], len(i["data"]) // 2) for i in rx] == [(0x110, 16)]
    tx = log.channels["/can/tx"].payloads[-1]["items"]
    assert (0x200, 12) in [(i["id"], len(i["data"]) // 2) for i in tx]


@pytest.mark.parametrize("over, oscillates", [
    ({"controller.prefilter": "lowpass", "controller.prefilter_break_hz": 50.0}, True),
    ({"controller.prefilter": "lowpass", "controller.prefilter_break_hz": 50.0,
      "controller.boost_curve": "flat"}, False),
])
def test_fd_rate_paper_cases(tmp_path, over, oscillates):
    """At 5 kHz CAN FD with its delay: the 50 Hz pre-filter oscillates at high pressure, the
    flat curve with it does not (the paper's verdicts)."""
    out = tmp_path / "case.mcap"
    replay(fd_setup(**over), out)
    t, env, level = load_pressure_oscillation(read_log(out, decode={"/rig/sensors"}))
    assert level.max() > 60.0
    assert (env[t > 0.3].max() > OSCILLATION_THRESHOLD_BAR) == oscillates


def test_the_daemon_runs_the_fd_bench(tmp_path):
    """The bench daemon at 5 kHz on CAN FD frames against the plant node (virtual bus,
    lockstep clock): it arms, runs, sends and receives FD frames, no faults."""
    import can

    from rig.bench.daemon import BenchDaemon
    from rig.canbus.canio import open_bus
    from rig.sim.plant_runner import LockstepClock, PlantRunner
    setup = fd_setup(**{"can.channel": "fd-daemon", "scenario.duration_s": 1.0})
    plant_bus = can.Bus(interface="virtual", channel="fd-daemon", preserve_timestamps=True)
    runner = PlantRunner(setup, plant_bus)
    clock = LockstepClock(runner, setup.period_s)
    runner.node.publish(0.0)
    path = tmp_path / "fd_bench.mcap"
    daemon = BenchDaemon(setup, path, clock=clock, bus_factory=lambda: open_bus(
        setup.bench.can, {f.frame_id for f in setup.rig_rx_frames}),
        duration_s=0.2, install_signals=False, realtime=False, auto_enable=True)
    try:
        summary = daemon.run()
    finally:
        plant_bus.shutdown()
    assert summary.cycles >= 990 and summary.fault_count == 0
    log = read_log(path, decode={"/can/rx", "/rig/events"})
    assert any(e["detail"] == "running" for e in log.channels["/rig/events"].payloads)
    sizes = [len(i["data"]) // 2 for p in log.channels["/can/rx"].payloads for i in p["items"]]
    # the sensors in one 16-byte FD frame every cycle; the bench's 3-byte safety frame at
    # its 1 ms, every fifth cycle
    assert set(sizes) == {3, 16}
    assert sizes.count(3) == pytest.approx(sizes.count(16) / 5, abs=1)


def test_an_fd_frame_of_no_fd_length_is_refused(tmp_path):
    """CAN FD frames carry 12, 16, 20, 24, 32, 48 or 64 bytes above 8: a DBC frame of 10
    bytes is one line naming the DBC."""
    from rig.errors import RigInputError
    text = (CONFIG / "closed_centre_ehps_fd.dbc").read_text(encoding="cp1252")
    text = text.replace("BO_ 512 COMMAND_ALL: 12 RIG", "BO_ 512 COMMAND_ALL: 10 RIG").replace(
        ' SG_ crc8 : 88|8@1+ (1,0) [0|255] "" PLANT', ' SG_ crc8 : 72|8@1+ (1,0) [0|255] "" PLANT')
    dbc = tmp_path / "bad_fd.dbc"
    dbc.write_text(text, encoding="cp1252")
    with pytest.raises(RigInputError, match="COMMAND_ALL has 10 bytes: a CAN FD frame carries"):
        fd_setup(dbc=str(dbc))
