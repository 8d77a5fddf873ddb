"""ControlLoop.cycle on its own, one period at a time: the bench's frames put on a virtual
bus by hand (each with its alive counter and CRC, as the plant node sends them), the log a
list of the records the loop hands over, time given by the test. What each cycle logs and
sends, where a frame is counted and reported, and the cycle a fault trips on."""
import itertools

import can
import pytest

import rig.loop
from rig import channels as ch
from rig.canio import FrameSender
from rig.loop import ControlLoop
from rig.safety import (ARMED, FAULT_ERROR_FRAME, FAULT_REJECTS, FAULT_STALL, FAULT_TIMEOUT,
                        FAULT_UNKNOWN_ID, INIT, RUNNING, SAFE)
from tests.conftest import make_setup

PERIOD = 0.001
_channels = itertools.count()


class Records:
    """The log hand-off's one call, kept."""

    def __init__(self):
        self.items = []

    def record(self, idx, t_ns, values):
        self.items.append((idx, t_ns, values))

    def of(self, idx):
        return [(t, v) for i, t, v in self.items if i == idx]

    def events(self, kind=None):
        return [(t, v[1]) for t, v in self.of(ch.I_EVENTS) if kind is None or v[0] == kind]


class Bench:
    """A loop, and the bench's side of its bus."""

    def __init__(self, auto_enable=True, **overrides):
        channel = f"loop-{next(_channels)}"
        self.setup = make_setup(**{"can.channel": channel, **overrides})
        self.rig_bus = can.Bus(interface="virtual", channel=channel)
        self.bus = can.Bus(interface="virtual", channel=channel)
        self.log = Records()
        self.loop = ControlLoop(self.setup, self.rig_bus, self.setup.make_controller(),
                                self.log, auto_enable=auto_enable)
        self.sender = FrameSender(self.setup.rig_rx_frames)
        self.frames = {f.name: f for f in self.setup.rig_rx_frames}
        self.bench_inputs = {"estop_chain_closed": 1, "enable_switch_closed": 1,
                             "door_closed": 1}
        self.t = 0.0

    def close(self):
        self.rig_bus.shutdown()
        self.bus.shutdown()

    def send(self, name, values=None):
        f = self.frames[name]
        values = values or {}
        self.sender.send(self.bus, f, [values.get(k, self.bench_inputs.get(k, 0.0))
                                       for k in f.keys], self.t)

    def send_all(self, skip=()):
        for name in self.frames:
            if name not in skip:
                self.send(name)

    def cycle(self, frames=True, skip=(), **kw):
        """One period: the bench's frames (all, less skip), then the loop's cycle."""
        self.t = round(self.t + PERIOD, 9)
        if frames:
            self.send_all(skip)
        return self.loop.cycle(self.t, **kw)

    def sent(self, name):
        """The loop's last frame of this name on the bus, decoded."""
        f = self.setup.codec.frame(name)
        last = None
        while (msg := self.bus.recv(0.0)) is not None:
            if msg.arbitration_id == f.frame_id:
                last = msg
        return None if last is None else f.decode(bytes(last.data))[0]


@pytest.fixture
def bench():
    b = Bench()
    yield b
    b.close()


def running(bench):
    """Cycles until the automatic enable: init -> armed on the first, running arm_cycles
    later."""
    for _ in range(bench.setup.bench.limits.arm_cycles + 1):
        bench.cycle()
    assert bench.loop.supervisor.state == RUNNING
    return bench


def test_every_record_of_a_cycle_carries_the_cycle_s_time_in_nanoseconds(bench):
    bench.t = 5.122            # the next cycle runs at 5.123 s (late enough that a scale
    bench.cycle()              # off by 1e-9 moves it by a nanosecond)
    times = {t for _, t, _ in bench.log.items}
    assert times == {5_123_000_000}
    kinds = {i for i, _, _ in bench.log.items}
    assert {ch.I_RX, ch.I_TX, ch.I_SENSORS, ch.I_COMMAND, ch.I_CONTROLLER, ch.I_TIMING} <= kinds


def test_a_cycle_without_frames_logs_no_rx_record_and_one_with_frames_logs_each(bench):
    bench.cycle(frames=False)
    assert bench.log.of(ch.I_RX) == []
    bench.cycle()
    (_, (rx,)), = bench.log.of(ch.I_RX)
    assert [fid for fid, _, _, _ in rx] == [f.frame_id for f in bench.setup.rig_rx_frames]
    assert all(ok and not fault for _, _, ok, fault in rx)


def test_the_default_call_is_on_time_and_a_lateness_over_the_watchdog_trips(bench):
    running(bench)
    bench.cycle()                            # lateness_s defaults to on time: no stall
    assert bench.loop.supervisor.state == RUNNING and bench.loop.fault_count == 0
    bench.cycle(lateness_s=bench.setup.bench.limits.watchdog_s)      # at the limit: not
    assert bench.loop.supervisor.state == RUNNING
    bench.cycle(lateness_s=bench.setup.bench.limits.watchdog_s + 1e-4)
    assert bench.loop.supervisor.state == SAFE and bench.loop.fault_count == 1
    assert bench.loop.safe_reason.startswith(FAULT_STALL)


def test_an_error_frame_is_logged_as_not_accepted_counted_and_trips(bench):
    running(bench)
    bench.bus.send(can.Message(arbitration_id=0x20000080, is_error_frame=True,
                               is_extended_id=True, data=b"\x00" * 8))
    bench.cycle()
    (_, (rx,)), = bench.log.of(ch.I_RX)[-1:]
    errors = [r for r in rx if r[0] == 0x20000080]
    assert errors == [(0x20000080, "00" * 8, False, FAULT_ERROR_FRAME)]
    assert bench.loop.supervisor.state == SAFE and bench.loop.fault_count == 1


def test_an_unknown_id_is_counted_every_time_reported_once_and_never_trips(bench):
    running(bench)
    for _ in range(2 * bench.setup.bench.limits.max_consecutive_rejects):
        bench.bus.send(can.Message(arbitration_id=0x7AB, data=b"\x01\x02",
                                   is_extended_id=False))
        bench.cycle()
    n = 2 * bench.setup.bench.limits.max_consecutive_rejects
    assert bench.loop.fault_count == n
    reports = [d for _, d in bench.log.events("rx_fault")]
    assert reports == [f"{FAULT_UNKNOWN_ID} id=0x7ab"]
    assert bench.loop.supervisor.state == RUNNING
    rejected = [r for _, (rx,) in bench.log.of(ch.I_RX) for r in rx if r[0] == 0x7AB]
    assert len(rejected) == n and not any(ok for _, _, ok, _ in rejected)


@pytest.mark.parametrize("bad", [1, 2])
def test_rejects_in_a_row_trip_at_the_limit_and_not_one_before(bench, bad):
    """A frame with a broken CRC, max_consecutive_rejects - 1 times in a row then good: no
    trip; max_consecutive_rejects times: safe on that cycle. (bad: the good frame sent
    beside it in the same cycle, or not at all.)"""
    running(bench)
    limit = bench.setup.bench.limits.max_consecutive_rejects
    f = bench.frames["SENSOR_LOAD"]

    def broken():
        data = bytearray(f.encode_values([0.0], bench.sender.counters[f.frame_id]))
        bench.sender.counters[f.frame_id] = (bench.sender.counters[f.frame_id] + 1) & 0xF
        data[-1] ^= 0x01
        bench.bus.send(can.Message(arbitration_id=f.frame_id, data=bytes(data),
                                   is_extended_id=False))

    for _ in range(limit - 1):
        broken()
        bench.cycle(skip=("SENSOR_LOAD",))
    assert bench.loop.supervisor.state == RUNNING
    assert bench.loop.fault_count == limit - 1
    if bad == 1:
        bench.cycle()                        # a good frame: the run of rejects ends
        for _ in range(limit - 1):
            broken()
            bench.cycle(skip=("SENSOR_LOAD",))
        assert bench.loop.supervisor.state == RUNNING
    else:
        broken()
        bench.cycle(skip=("SENSOR_LOAD",))
        assert bench.loop.supervisor.state == SAFE
        assert bench.loop.safe_reason.startswith(f"{FAULT_REJECTS} (crc) id=0x112")


def test_a_trip_from_outside_counts_one_fault_and_a_shutdown_none(bench):
    running(bench)
    bench.loop.trip(0.0205, "bus_error")
    assert bench.loop.fault_count == 1 and bench.loop.supervisor.state == SAFE
    assert bench.log.events("state")[-1] == (20_500_000, "safe: bus_error")
    b = Bench()
    try:
        running(b)
        b.loop.shutdown(0.0317)
        assert b.loop.fault_count == 0 and b.loop.supervisor.state == SAFE
        assert b.log.events("state")[-1] == (31_700_000, "safe: shutdown")
    finally:
        b.close()


def test_each_frame_that_times_out_counts_one_fault_once(bench):
    running(bench)
    timeout = bench.setup.bench.limits.sensor_timeout_s
    n = round(timeout / PERIOD) + 3
    for _ in range(n):
        bench.cycle(skip=("SENSOR_LOAD", "SENSOR_PRESSURE"))
    assert bench.loop.fault_count == 2          # two frames timed out, each once
    timeouts = [d for _, d in bench.log.events("rx_fault") if d.startswith(FAULT_TIMEOUT)]
    assert timeouts == [f"{FAULT_TIMEOUT} id=0x111", f"{FAULT_TIMEOUT} id=0x112"]


def test_a_reset_is_refused_while_frames_stay_missing_and_names_them(bench):
    running(bench)
    for _ in range(10):
        bench.cycle(skip=("SENSOR_LOAD", "SENSOR_PRESSURE"))
    assert bench.loop.supervisor.state == SAFE
    why = bench.loop.reset(bench.t)
    assert why == "the cause persists: no frame 0x111, 0x112"
    bench.cycle()                                # every frame back, fresh
    assert bench.loop.reset(bench.t) == ""
    assert bench.loop.supervisor.state == INIT


def test_a_frame_just_inside_its_timeout_does_not_block_a_reset(bench):
    running(bench)
    bench.loop.trip(bench.t, "bus_error")
    timeout = bench.setup.bench.limits.sensor_timeout_s
    last = bench.t
    for _ in range(round(timeout / PERIOD)):
        bench.cycle(skip=("SENSOR_LOAD",))
    assert round(bench.t - last, 9) == timeout          # the frame is exactly timeout old
    assert bench.loop.reset_blocker(bench.t) == ""
    bench.cycle(skip=("SENSOR_LOAD",))
    assert bench.loop.reset_blocker(bench.t) == "no frame 0x112"


def test_the_status_frame_carries_the_counts_clamped_to_its_16_bits(bench):
    bench.cycle()
    assert bench.sent("RIG_STATUS") == {"rig_state": ARMED, "mode": bench.loop.mode_code,
                                        "fault_count": 0, "overrun_count": 0}
    bench.loop.fault_count, bench.loop.overruns = 65535, 65535
    for _ in range(bench.loop.status_every):
        bench.cycle()
    status = bench.sent("RIG_STATUS")
    assert (status["fault_count"], status["overrun_count"]) == (65535, 65535)
    bench.loop.fault_count, bench.loop.overruns = 70000, 65536
    for _ in range(bench.loop.status_every):
        bench.cycle()
    status = bench.sent("RIG_STATUS")
    assert (status["fault_count"], status["overrun_count"]) == (65535, 65535)


def test_a_fresh_loop_logs_no_overrun_and_its_compute_time_from_the_counter(bench,
                                                                           monkeypatch):
    ticks = iter([5_000_000, 5_250_000])
    monkeypatch.setattr(rig.loop, "perf_counter_ns", lambda: next(ticks))
    compute_s = bench.cycle(period_s=0.002)
    assert compute_s == pytest.approx(250e-6, rel=1e-12)
    (_, (k, logged, lateness, period, overruns)), = bench.log.of(ch.I_TIMING)
    assert (k, logged, lateness, period, overruns) == (0, compute_s, 0.0, 0.002, 0)
    assert bench.loop.operator_request("status", bench.t)["overruns"] == 0


def test_the_automatic_enable_waits_for_the_bench_s_enable_switch(bench):
    bench.bench_inputs["enable_switch_closed"] = 0
    for _ in range(3 * bench.setup.bench.limits.arm_cycles):
        bench.cycle()
    assert bench.loop.supervisor.state == ARMED      # ready, but the switch is open
    bench.bench_inputs["enable_switch_closed"] = 1
    bench.cycle()
    assert bench.loop.supervisor.state == RUNNING
