"""Fault injection: the bench daemon and the plant node on the virtual bus, in lockstep
through an injected clock. For each fault: detected, the defined reaction, logged."""
import itertools
import math

import can
import pytest

from rig.bench.daemon import BenchDaemon
from rig.canbus.canio import open_bus
from rig.canbus.codec import RigCodec
from rig.logs.reader import read_log
from rig.sim.plant_runner import LockstepClock, PlantRunner
from tests.conftest import CONFIG, make_setup

SAFE_COMMANDS = make_setup().safe_commands   # as the article declares them in bench.toml

_ids = itertools.count()
T_FAULT = 0.5


def bench_run(tmp_path, duration=1.0, tamper=None, tamper_rx=None, hooks=(), bus_wrap=None,
              notifier=None, auto_enable=True, **overrides):
    channel = f"faults-{next(_ids)}"
    setup = make_setup(**{"can.channel": channel, "scenario.duration_s": 2.0, **overrides})
    plant_bus = can.Bus(interface="virtual", channel=channel, preserve_timestamps=True)
    runner = PlantRunner(setup, plant_bus, tamper=tamper, tamper_rx=tamper_rx)
    clock = LockstepClock(runner, setup.period_s)
    runner.node.publish(0.0)

    def factory():
        bus = open_bus(setup.bench.can, {f.frame_id for f in setup.rig_rx_frames})
        return bus_wrap(bus) if bus_wrap else bus
    path = tmp_path / "bench.mcap"
    daemon = BenchDaemon(setup, path, clock=clock, bus_factory=factory, duration_s=duration,
                         install_signals=False, realtime=False, notifier=notifier,
                         auto_enable=auto_enable)
    for h in hooks:
        clock.hooks.append(lambda t, h=h: h(t, clock, daemon))
    try:
        summary = daemon.run()
    finally:
        plant_bus.shutdown()
    return summary, read_log(path), runner


def events(log):
    ev = log.topic("/rig/events")
    off = log.loop_offset_ns              # the loop's own time: what the faults are set at
    return [((t - off) * 1e-9, e["kind"], e["detail"]) for t, e in zip(ev.times_ns,
                                                                       ev.payloads)]


def trips(log):
    return [(t, d) for t, k, d in events(log) if k == "state" and d.startswith("safe:")]


def commands_after(log, t0):
    c = log.topic("/rig/commands")
    return [p for t, p in zip(c.times_ns, c.payloads) if (t - log.loop_offset_ns) * 1e-9 > t0]


def assert_safe_commands(log, t0):
    after = commands_after(log, t0)
    assert after
    for p in after:
        assert (p["right_meter_in_valve_frac"], p["right_meter_out_valve_frac"],
                p["left_meter_in_valve_frac"], p["left_meter_out_valve_frac"],
                p["load_valve_frac"]) == SAFE_COMMANDS


def test_clean_run_arms_runs_and_ends_safe_on_shutdown(tmp_path):
    summary, log, runner = bench_run(tmp_path)
    ev = events(log)
    states = [d for _, k, d in ev if k == "state"]
    assert states == ["armed: all sensor frames received", "running", "safe: shutdown"]
    assert summary.fault_count == 0 and summary.overruns == 0
    assert summary.cycles == 999
    rx = sum(len(p["items"]) for p in log.topic("/can/rx").payloads)
    # every frame is in the log but the plant's first four (three sensor frames and the
    # bench's safety frame), sent before the daemon opened its bus (a bus delivers only
    # what is sent while it is open)
    assert rx == sum(runner.node.sent.values()) - 4


def test_sensor_dropout(tmp_path):
    drop = lambda fid, data, t: None if fid == 0x111 and t >= T_FAULT else data  # noqa: E731
    summary, log, runner = bench_run(tmp_path, tamper=drop)
    (t_trip, detail), = trips(log)[:1]
    assert detail == "safe: sensor_timeout id=0x111"
    assert t_trip == pytest.approx(T_FAULT + 0.005, abs=0.0015)
    assert_safe_commands(log, t_trip)
    assert summary.final_state == "safe"


def test_stuck_sensor(tmp_path):
    last = {}

    def stuck(fid, data, t):
        if fid == 0x110 and t >= T_FAULT:
            return last.setdefault(fid, data)      # the same frame, counter and all, again
        return data
    _, log, _ = bench_run(tmp_path, tamper=stuck)
    (t_trip, detail), = trips(log)[:1]
    assert detail == "safe: consecutive_rejects (counter_repeat) id=0x110"
    assert t_trip == pytest.approx(T_FAULT + 0.002, abs=0.0015)   # third repeat
    assert_safe_commands(log, t_trip)


def test_crc_error_burst_trips_isolated_errors_do_not(tmp_path):
    def crc(fid, data, t):
        k = round(t * 1000)
        if fid == 0x111 and (k % 100 == 7 or 500 <= k < 503):
            return bytes([data[0] ^ 0x40]) + data[1:]
        return data
    summary, log, _ = bench_run(tmp_path, tamper=crc)
    (t_trip, detail), = trips(log)[:1]
    assert detail == "safe: consecutive_rejects (crc) id=0x111"
    assert t_trip == pytest.approx(0.502, abs=0.0015)
    crc_events = [d for _, k, d in events(log) if k == "rx_fault" and d.startswith("crc")]
    assert len(crc_events) == 10 + 3     # one every 100 ms (none tripped: see t_trip), the burst


def test_counter_jumps_are_reported_not_tripped(tmp_path):
    lose = lambda fid, data, t: None if fid == 0x110 and round(t * 1000) % 50 == 0 else data  # noqa
    summary, log, runner = bench_run(tmp_path, tamper=lose)
    assert trips(log) == [(pytest.approx(1.0, abs=0.002), "safe: shutdown")]
    jumps = [d for _, k, d in events(log) if d.startswith("counter_jump id=0x110")]
    # one jump per lost frame, but for the first (t = 0, before the daemon's bus opened) and
    # the last (t = 1 s, after its last cycle)
    assert runner.node.dropped[0x110] == 21
    assert len(jumps) == 19


def test_out_of_range_value(tmp_path):
    codec = RigCodec(CONFIG / "closed_centre_ehps.dbc")
    f = codec.by_id[0x110]

    def out_of_range(fid, data, t):
        if fid == 0x110 and t >= T_FAULT:
            values, counter, _, _ = f.decode(data)
            return f.encode(dict(values, torsion_bar_torque_nm=31.0), counter)   # DBC: +-30
        return data
    _, log, _ = bench_run(tmp_path, tamper=out_of_range)
    (t_trip, detail), = trips(log)[:1]
    assert detail == "safe: consecutive_rejects (range) id=0x110"
    rx = [it for p in log.topic("/can/rx").payloads for it in p["items"]]
    assert sum(1 for it in rx if it["fault"] == "range") >= 3


def test_rack_beyond_end_stop(tmp_path):
    _, log, _ = bench_run(tmp_path, **{"limits.signal.rack_position_m.min": -1.5e-3,
                                              "limits.signal.rack_position_m.max": 1.5e-3})
    (t_trip, detail), = trips(log)[:1]
    assert detail == "safe: rack_end_stop"
    sens = log.topic("/rig/sensors")
    first_beyond = next((t - log.loop_offset_ns) * 1e-9 for t, p in zip(sens.times_ns,
                                                                         sens.payloads)
                        if abs(p["rack_position_m"]) > 1.5e-3)
    assert t_trip == pytest.approx(first_beyond, abs=1e-9)


def test_flood_of_unknown_ids(tmp_path):
    flood_bus = {}

    def flood(t, clock, daemon):
        bus = flood_bus.setdefault("b", can.Bus(interface="virtual",
                                                channel=daemon.setup.bench.can.channel))
        for i in range(20):
            bus.send(can.Message(arbitration_id=0x7F0 + (i % 4), data=bytes(8),
                                 is_extended_id=False))
    summary, log, runner = bench_run(tmp_path, hooks=[flood])
    flood_bus["b"].shutdown()
    assert trips(log) == [(pytest.approx(1.0, abs=0.002), "safe: shutdown")]
    unknown = [d for _, k, d in events(log) if d.startswith("unknown_id")]
    assert sorted(unknown) == [f"unknown_id id=0x{i:03x}" for i in range(0x7F0, 0x7F4)]
    rx = [it for p in log.topic("/can/rx").payloads for it in p["items"]]
    assert sum(1 for it in rx if it["fault"] == "unknown_id") == 20 * 1000  # all, incl. the
    # last period's, read by the shutdown cycles
    assert sum(1 for it in rx if it["accepted"]) == sum(runner.node.sent.values()) - 4


def test_error_frame(tmp_path):
    def error_frame(t, clock, daemon):
        if round(t * 1000) == 500:
            bus = can.Bus(interface="virtual", channel=daemon.setup.bench.can.channel)
            bus.send(can.Message(arbitration_id=0x20000004, is_error_frame=True, data=bytes(8)))
            bus.shutdown()
    _, log, _ = bench_run(tmp_path, hooks=[error_frame])
    (t_trip, detail), = trips(log)[:1]
    assert detail == "safe: can_error_frame" and t_trip == pytest.approx(0.5, abs=0.0015)


def test_50ms_stall(tmp_path):
    def stall(t, clock, daemon):
        if round(t * 1000) == 500:
            clock.stall(0.050)
    summary, log, _ = bench_run(tmp_path, hooks=[stall])
    (t_trip, detail), = trips(log)[:1]
    assert detail.startswith("safe: stall 5")
    assert summary.overruns == 50
    timing = log.topic("/rig/loop_timing").payloads
    assert max(p["lateness_s"] for p in timing) == pytest.approx(0.050, abs=0.0011)
    assert timing[-1]["overruns"] == 50


def test_command_loss_at_the_plant_puts_its_valves_safe(tmp_path):
    lose = lambda fid, data, t: None if t >= T_FAULT else data  # noqa: E731
    summary, log, runner = bench_run(tmp_path, tamper_rx=lose)
    node = runner.node
    assert node.commands_safe and tuple(node.valves) == SAFE_COMMANDS
    assert node.went_safe_at_s == pytest.approx(T_FAULT + 0.02, abs=0.0015)
    # the daemon kept commanding: the loss was on the plant's side
    assert len(commands_after(log, T_FAULT)) > 400


def test_bus_error_trips_and_reconnects(tmp_path):
    state = {"failed": False}

    class Flaky:
        def __init__(self, bus):
            self.bus = bus

        def send(self, msg, timeout=None):
            if msg.timestamp >= T_FAULT and not state["failed"]:
                state["failed"] = True
                raise can.CanOperationError("Transmit buffer full (bus-off)")
            return self.bus.send(msg, timeout)

        def __getattr__(self, name):
            return getattr(self.bus, name)
    summary, log, _ = bench_run(tmp_path, bus_wrap=Flaky)
    (t_trip, detail), = trips(log)[:1]
    assert detail.startswith("safe: can_bus_error") and t_trip == pytest.approx(0.5, abs=0.0015)
    assert summary.reconnects == 1
    assert [d for _, k, d in events(log) if k == "bus"] == ["reconnected"]
    assert commands_after(log, 0.7)          # the log goes on after the reconnect


def test_operator_reset_rearms_after_the_fault_clears(tmp_path):
    drop = lambda fid, data, t: None if fid == 0x111 and 0.3 <= t < 0.4 else data  # noqa: E731

    def reset(t, clock, daemon):
        if round(t * 1000) == 600:
            daemon.request_reset()
    summary, log, _ = bench_run(tmp_path, tamper=drop, hooks=[reset])
    states = [d for _, k, d in events(log) if k == "state"]
    # back to armed, never straight to running: the one automatic enable was at the start
    assert states == ["armed: all sensor frames received", "running",
                      "safe: sensor_timeout id=0x111", "init: reset by operator",
                      "armed: all sensor frames received", "safe: shutdown"]


def test_systemd_readiness_and_watchdog_notifications(tmp_path):
    import socket

    from rig.loop.realtime import SystemdNotifier
    addr = str(tmp_path / "notify.sock")
    import threading
    server = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    server.bind(addr)
    got = []

    def manager():                      # reads as systemd does, while the daemon runs
        while True:
            msg = server.recv(64).decode()
            if msg == "END":
                return
            got.append(msg)
    reader = threading.Thread(target=manager)
    reader.start()
    notifier = SystemdNotifier({"NOTIFY_SOCKET": addr, "WATCHDOG_USEC": "200000"})
    try:
        summary, _, _ = bench_run(tmp_path, notifier=notifier)
    finally:
        socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM).sendto(b"END", addr)
        reader.join(timeout=10)
        server.close()
    assert got[0] == "READY=1" and got[-1] == "STOPPING=1"
    # every half watchdog period (100 ms): every 100 cycles
    assert got.count("WATCHDOG=1") == summary.cycles // 100 >= 9


def test_chamber_pressure_above_limit(tmp_path):
    _, log, _ = bench_run(tmp_path, **{"limits.signal.right_chamber_pressure_pa.max": 80.0e5,
                                              "limits.signal.left_chamber_pressure_pa.max": 80.0e5})
    (t_trip, detail), = trips(log)[:1]
    assert detail == "safe: pressure_limit"
    sens = log.topic("/rig/sensors")
    first_over = next((t - log.loop_offset_ns) * 1e-9 for t, p in zip(sens.times_ns,
                                                                       sens.payloads)
                      if max(p["right_chamber_pressure_pa"], p["left_chamber_pressure_pa"]) > 80e5)
    assert t_trip == pytest.approx(first_over, abs=1e-9)
    assert_safe_commands(log, t_trip)


def test_frozen_sensor_behind_a_healthy_frame_trips_safe(tmp_path):
    """The rack-position value frozen to the bit from T_FAULT on, in frames whose alive
    counter runs and whose CRC is right, while the wheel turns: a plausibility trip after
    the configured frozen time, and not before."""
    codec = RigCodec(CONFIG / "closed_centre_ehps.dbc")
    frame = codec.by_id[0x110]
    held = {}

    def freeze(fid, data, t):
        if fid != 0x110 or t < T_FAULT:
            return data
        values, counter, _, _ = frame.decode(data)
        values["rack_position_m"] = held.setdefault("rack", values["rack_position_m"])
        return frame.encode_values([values[k] for k in frame.keys], counter)
    setup = make_setup()
    check = next(c for c in setup.bench.limits.plausibility if c.signal == "rack_position_m")
    _, log, _ = bench_run(tmp_path, tamper=freeze)
    (t_trip, detail), = trips(log)[:1]
    assert detail == "safe: frozen_sensor rack_position_m"
    # the value last changed at the cycle before T_FAULT or at it; the wheel turns at up to
    # 150 deg/s there, so it has moved by more than min_change long before frozen_s is up
    assert T_FAULT + check.frozen_s - 0.0015 <= t_trip <= T_FAULT + check.frozen_s + 0.0015
    assert_safe_commands(log, t_trip)
    rejected = [d for _, k, d in events(log) if k == "rx_fault" and "0x110" in d]
    assert rejected == []          # no receive check saw anything wrong with the frames


def test_frozen_sensor_check_needs_the_other_signal_to_move():
    from rig.config.tables import PlausibilityCheck
    from rig.loop.safety import FrozenSensorCheck
    chk = FrozenSensorCheck([PlausibilityCheck(signal="a", moves_with="b", min_change=1.0,
                                               frozen_s=0.1)])
    # a frozen, b still: plausible (a steady state) however long it lasts
    assert all(chk.check({"a": 3.0, "b": 7.0}, k * 0.001) == "" for k in range(1000))
    chk.reset()
    # a frozen, b ramps at 20 per second: b has moved > 1 after 0.05 s; the trip waits for
    # the 0.1 s of frozen time, and comes at the first cycle that completes it
    out = [chk.check({"a": 3.0, "b": 20.0 * k * 0.001}, k * 0.001) for k in range(200)]
    assert out.index("a") == 100 and out[:100] == [""] * 100
    chk.reset()
    # a changes by one bit every 50 ms: never frozen for 0.1 s
    out = [chk.check({"a": float(k // 50), "b": 20.0 * k * 0.001}, k * 0.001)
           for k in range(1000)]
    assert set(out) == {""}


def test_a_plant_that_diverges_beside_the_daemon_is_refused_and_the_log_is_complete(tmp_path):
    """The simulated plant beside the daemon (rig plant, --sim-plant, rig test --sim) goes
    non-finite mid-run: one refusal naming the plant file and the time, never a traceback,
    and the daemon's log closed complete on the way out."""
    from rig.errors import RigInputError

    def diverge(t, clock, daemon):
        plant = clock.runner.node.plant
        if t >= T_FAULT and not hasattr(plant, "_own_step"):
            plant._own_step = plant.step
            plant.step = lambda *a: [math.nan] * len(plant._own_step(*a))
    with pytest.raises(RigInputError) as err:
        bench_run(tmp_path, hooks=[diverge])
    assert err.value.source.endswith("plant.toml")
    assert "diverged" in err.value.problem
    t = float(err.value.problem.split("at t = ")[1].split(" s ")[0])
    assert T_FAULT <= t < T_FAULT + 0.002          # the period from the hook on, not later
    log = read_log(tmp_path / "bench.mcap")
    assert log.finished and not log.damage
    assert log.topic("/rig/commands").count > 0.9 * T_FAULT * 1000
