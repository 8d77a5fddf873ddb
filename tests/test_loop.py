"""ControlLoop.cycle on its own, one period at a time: the bench's frames put on a virtual
bus by hand (each with its alive counter and CRC, as the plant node sends them), the log a
list of the records the loop hands over, time given by the test. What each cycle logs and
sends, where a frame is counted and reported, and the cycle a fault trips on."""
import itertools

import can
import pytest

import rig.loop.cycle
from rig.canbus.canio import FrameSender
from rig.config import default_scenario
from rig.errors import RigInputError
from rig.logs import channels as ch
from rig.loop.cycle import ControlLoop
from rig.loop.safety import (
    ARMED,
    FAULT_COMMAND,
    FAULT_ERROR_FRAME,
    FAULT_ESTOP,
    FAULT_REJECTS,
    FAULT_STALL,
    FAULT_TIMEOUT,
    FAULT_UNKNOWN_ID,
    INIT,
    RUNNING,
    SAFE,
)
from tests.conftest import ROOT, make_setup

PERIOD = 0.001
_channels = itertools.count()


class Records:
    """The log hand-off's one call, kept."""

    def __init__(self):
        self.items = []

    def record(self, idx, t_ns, values):
        self.items.append((idx, t_ns, values))

    def record_all(self, records):
        self.items.extend(records)

    def of(self, idx):
        return [(t, v) for i, t, v in self.items if i == idx]

    def events(self, kind=None):
        return [(t, v[1]) for t, v in self.of(ch.I_EVENTS) if kind is None or v[0] == kind]


class Bench:
    """A loop, and the bench's side of its bus."""

    def __init__(self, auto_enable=True, article=None, **overrides):
        """article: another article's bench.toml with its default scenario (default: the
        closed-centre rig, the one with a bench safety frame)."""
        channel = f"loop-{next(_channels)}"
        bench = None if article is None else ROOT / "config" / article / "bench.toml"
        where = {} if bench is None else {"bench": bench, "scenario": default_scenario(bench)}
        self.setup = make_setup(**where, **{"can.channel": channel, **overrides})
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
    bench.loop.trip(2.0205, "bus_error")   # late enough that a scale off by 1e-9 shows
    assert bench.loop.fault_count == 1 and bench.loop.supervisor.state == SAFE
    assert bench.log.events("state")[-1] == (2_020_500_000, "safe: bus_error")
    b = Bench()
    try:
        running(b)
        b.loop.shutdown(3.0317)
        assert b.loop.fault_count == 0 and b.loop.supervisor.state == SAFE
        assert b.log.events("state")[-1] == (3_031_700_000, "safe: shutdown")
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
    monkeypatch.setattr(rig.loop.cycle, "perf_counter_ns", lambda: next(ticks))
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


def armed(bench):
    """A loop that stays armed (no automatic enable), armed for its arm_cycles."""
    for _ in range(bench.setup.bench.limits.arm_cycles + 1):
        bench.cycle()
    assert bench.loop.supervisor.state == ARMED
    return bench


@pytest.fixture
def manual():
    b = Bench(auto_enable=False)
    yield b
    b.close()


def test_commands_are_the_safe_values_exactly_until_running(manual):
    safe = tuple(manual.loop.safe_commands)
    for _ in range(manual.setup.bench.limits.arm_cycles + 3):
        manual.cycle()
    states = [v[-1] for _, v in manual.log.of(ch.I_COMMAND)]
    assert set(states) == {ARMED}
    assert all(tuple(v[1:-1]) == safe for _, v in manual.log.of(ch.I_COMMAND))
    assert manual.loop.armed_ever


def test_each_record_counts_the_cycle_and_logs_the_derived_signals(bench):
    for _ in range(3):
        bench.t = round(bench.t + PERIOD, 9)
        bench.send("SENSOR_PRESSURE", {"supply_pressure_pa": 200e5,
                                       "right_chamber_pressure_pa": 80e5,
                                       "left_chamber_pressure_pa": 30e5})
        for name in ("SENSOR_STEERING", "SENSOR_LOAD", "BENCH_SAFETY"):
            bench.send(name)
        bench.loop.cycle(bench.t)
    rows = [v for _, v in bench.log.of(ch.I_SENSORS)]
    assert [r[0] for r in rows] == [0, 1, 2]
    names = bench.setup.measurements
    derived = bench.setup.bench.article.derived
    assert [d.plus for d in derived] == ["right_chamber_pressure_pa"]
    assert rows[-1][1 + len(names)] == pytest.approx(50e5, rel=1e-12)     # right - left
    assert [v[0] for _, v in bench.log.of(ch.I_TIMING)] == [0, 1, 2]


def test_before_any_frame_the_logged_measurements_are_zero(bench):
    bench.cycle(frames=False)
    (_, row), = bench.log.of(ch.I_SENSORS)
    assert row[1:] == (0.0,) * (len(row) - 1)


def test_the_status_frame_goes_at_its_own_rate(bench):
    every = bench.loop.status_every
    assert every == round(bench.setup.codec.frame("RIG_STATUS").cycle_time_s
                          * bench.setup.bench.loop.rate_hz) == 100
    status_id = bench.setup.codec.frame("RIG_STATUS").frame_id
    for _ in range(2 * every + 50):
        bench.cycle()
    sent = [k for k, (_, (tx,)) in enumerate(bench.log.of(ch.I_TX))
            if any(fid == status_id for fid, _ in tx)]
    assert sent == [0, every, 2 * every]


def test_the_bench_safety_frame_times_out_on_its_own_shorter_timeout(bench):
    """BENCH_SAFETY: 1.5 ms (the second frame missed), not the sensors' 5 ms."""
    running(bench)
    assert bench.setup.bench_io_timeout_s < bench.setup.bench.limits.sensor_timeout_s
    bench.cycle(skip=("BENCH_SAFETY",))
    assert bench.loop.supervisor.state == RUNNING
    bench.cycle(skip=("BENCH_SAFETY",))
    assert bench.loop.supervisor.state == SAFE
    assert bench.loop.safe_reason == "bench_io_lost id=0x050"


@pytest.mark.parametrize("where", ["at", "over"])
def test_a_measurement_trips_just_over_its_limit_not_at_it(bench, where):
    running(bench)
    limit = bench.setup.bench.limits.signal["right_chamber_pressure_pa"].max
    step = bench.frames["SENSOR_PRESSURE"].signals[1][5]        # the signal's resolution
    value = limit if where == "at" else limit + step
    counts = []
    for _ in range(3):
        bench.t = round(bench.t + PERIOD, 9)
        bench.send("SENSOR_PRESSURE", {"right_chamber_pressure_pa": value})
        for name in ("SENSOR_STEERING", "SENSOR_LOAD", "BENCH_SAFETY"):
            bench.send(name)
        bench.loop.cycle(bench.t)
        counts.append(bench.loop.fault_count)
    assert counts == ([0, 0, 0] if where == "at" else [1, 1, 1])
    assert bench.loop.latest["right_chamber_pressure_pa"] == pytest.approx(value, rel=1e-12)
    if where == "at":
        assert bench.loop.supervisor.state == RUNNING and bench.loop.fault_count == 0
        assert bench.loop.reset_blocker(bench.t) == ""
    else:
        # a persisting condition: one fault, however many cycles it lasts
        assert bench.loop.supervisor.state == SAFE and bench.loop.fault_count == 1
        assert bench.loop.safe_reason == "pressure_limit"
        assert bench.loop.reset_blocker(bench.t).startswith("pressure_limit (right_chamber")


def test_a_limit_at_the_lower_bound_is_in_range():
    b = Bench(**{"limits.signal.right_chamber_pressure_pa.min": 0.0})
    try:
        running(b)                              # every pressure sent as 0.0: at the bound
        assert b.loop.supervisor.state == RUNNING and b.loop.reset_blocker(b.t) == ""
    finally:
        b.close()


def test_the_operator_s_words_each_do_their_own_thing(manual):
    loop = armed(manual).loop
    manual.t = t = 5.123                # late enough that a scale off by 1e-9 shows
    closed = {"estop": "closed", "enable": "closed", "door_closed": "closed"}
    status = loop.operator_request("status", t)
    # the last cycle's measurements and the derived load pressure (right - left), as sent
    values = status.pop("values")
    assert values == {**loop.latest, "load_pressure_pa": loop.latest[
        "right_chamber_pressure_pa"] - loop.latest["left_chamber_pressure_pa"]}
    assert status == {
        "ok": True, "request": "status", "state": "armed", "t_s": t, "faults": 0,
        "overruns": 0, "cycles": loop.cycle_index, "faults_by_kind": {}, "bench_io": closed}
    assert loop.operator_request("disable", t)["refused"] == "not running (state armed)"
    assert loop.operator_request("reset", t)["refused"] == "not safe (state armed)"
    reply = loop.operator_request("enable", t)
    assert reply["ok"] and reply["state"] == "running" and "refused" not in reply
    assert loop.operator_request("enable", t)["refused"] == "already running"
    assert loop.operator_request("disable", t)["state"] == "armed"
    for word in ("abracadabra", "stop"):       # before and after "status" in order
        assert loop.operator_request(word, t) == {
            "ok": False, "request": word, "state": "armed", "t_s": t, "faults": 0,
            "overruns": 0, "cycles": loop.cycle_index, "faults_by_kind": {},
            "bench_io": closed, "refused": "unknown request"}
    ops = manual.log.events("operator")
    assert [d for _, d in ops] == [
        "disable by operator: not running (state armed)", "reset by operator: not safe (state armed)",
        "enable by operator: done", "enable by operator: already running", "disable by operator: done",
        "abracadabra by operator: unknown request", "stop by operator: unknown request"]   # status is not an event
    states = manual.log.events("state")
    assert {tn for tn, _ in ops + states[1:]} == {5_123_000_000}
    # each state change logged before the request's answer, and only where it was done
    assert [(v[0], v[1]) for _, v in manual.log.of(ch.I_EVENTS)] == [
        ("state", "armed: all sensor frames received"),
        ("operator", "disable by operator: not running (state armed)"),
        ("operator", "reset by operator: not safe (state armed)"),
        ("state", "running: enabled by operator"), ("operator", "enable by operator: done"),
        ("operator", "enable by operator: already running"),
        ("state", "armed: disabled by operator"), ("operator", "disable by operator: done"),
        ("operator", "abracadabra by operator: unknown request"), ("operator", "stop by operator: unknown request")]


def test_enable_waits_for_the_bench_s_inputs_and_a_safe_rig_says_why(manual):
    armed(manual)
    manual.bench_inputs["door_closed"] = 0
    manual.cycle()
    reply = manual.loop.operator_request("enable", manual.t)
    assert reply["refused"] == "interlock door_closed is open"
    assert "safe_reason" not in reply and manual.loop.supervisor.state == ARMED
    manual.bench_inputs["door_closed"] = 1
    manual.cycle()
    assert manual.loop.operator_request("enable", manual.t)["ok"]
    manual.loop.trip(manual.t, "bus_error")
    reply = manual.loop.operator_request("status", manual.t)
    assert reply["state"] == "safe" and reply["safe_reason"] == "bus_error"


def test_a_reset_goes_back_to_init_at_the_request_s_time(manual):
    armed(manual)
    manual.loop.trip(manual.t, "bus_error")
    manual.t = 2.499
    manual.cycle()                                 # at 2.5 s, every frame fresh
    assert manual.loop.operator_request("reset", 2.5)["state"] == "init"
    assert manual.log.events("state")[-1] == (2_500_000_000, "init: reset by operator")
    assert manual.loop.safe_reason == ""


def test_by_default_the_rig_waits_armed_and_armed_ever_says_whether_it_armed():
    b = Bench()
    try:
        b.loop = ControlLoop(b.setup, b.rig_bus, b.setup.make_controller(), b.log)
        assert not b.loop.armed_ever
        b.cycle(skip=("SENSOR_LOAD",))              # a frame not yet seen: init
        assert b.loop.supervisor.state == INIT and not b.loop.armed_ever
        for _ in range(3 * b.setup.bench.limits.arm_cycles):
            b.cycle()
        assert b.loop.supervisor.state == ARMED and b.loop.armed_ever
    finally:
        b.close()


class ProtocolOnly:
    """A controller with the protocol's required parts only: no mode_code."""

    def __init__(self, controller):
        self._c = controller
        self.INTERNALS = controller.INTERNALS

    @property
    def internals(self):
        return self._c.internals

    def reset(self):
        self._c.reset()

    def step(self, measurements):
        return self._c.step(measurements)


def test_a_controller_without_a_mode_code_reports_mode_0(bench):
    loop = ControlLoop(bench.setup, bench.rig_bus, ProtocolOnly(bench.setup.make_controller()),
                       bench.log, auto_enable=True)
    assert loop.mode_code == 0
    bench.loop = loop
    bench.cycle()
    assert bench.sent("RIG_STATUS")["mode"] == 0


def test_an_open_e_stop_chain_trips_an_armed_rig_and_holds_its_reset(manual):
    armed(manual)
    manual.bench_inputs["estop_chain_closed"] = 0
    manual.cycle()
    assert manual.loop.supervisor.state == SAFE and manual.loop.safe_reason == FAULT_ESTOP
    assert manual.loop.fault_count == 1
    assert manual.loop.reset(manual.t) == "the cause persists: the E-stop chain is open"
    manual.bench_inputs["estop_chain_closed"] = 1
    manual.cycle()
    assert manual.loop.reset(manual.t) == "" and manual.loop.supervisor.state == INIT


def without_bench_safety(tmp_path, article="wheel_loader_osp"):
    """An article's DBC without its BENCH_SAFETY frame (id 80): its lines and attributes."""
    text = (ROOT / "config" / article / f"{article}.dbc").read_text()
    lines, skip = [], False
    for line in text.splitlines():
        if line.startswith("BO_ 80 "):
            skip = True
            continue
        if skip and line.startswith(" SG_ "):
            continue
        skip = False
        if " BO_ 80 " in line or " SG_ 80 " in line:
            continue
        lines.append(line)
    p = tmp_path / f"{article}.dbc"
    p.write_text("\n".join(lines) + "\n")
    return str(p)


def test_an_article_without_a_bench_safety_frame_runs_resets_and_enables(tmp_path):
    b = Bench(article="wheel_loader_osp", dbc=without_bench_safety(tmp_path),
              bench_io="none: a bench of the test's own")
    try:
        assert b.loop.bench_safety is None
        running(b)                                  # the automatic enable needs no inputs
        assert [d for _, d in b.log.events("state")] == ["armed: all sensor frames received",
                                                         "running"]
        b.loop.trip(b.t, "bus_error")
        b.cycle()
        assert b.loop.reset(b.t) == "" and b.loop.supervisor.state == INIT
        b.loop.supervisor.auto_enable = False
        armed(b)
        assert b.loop.operator_request("enable", b.t)["ok"]
        assert b.loop.supervisor.state == RUNNING
    finally:
        b.close()


def test_enable_outside_armed_is_refused_for_the_state_not_the_bench_inputs(manual):
    manual.bench_inputs["door_closed"] = 0          # an interlock open throughout
    manual.cycle(skip=("SENSOR_LOAD",))
    assert manual.loop.supervisor.state == INIT
    assert manual.loop.operator_request("enable", manual.t)["refused"] == \
        "not armed (state init)"
    armed(manual)
    manual.loop.trip(manual.t, "bus_error")
    assert manual.loop.operator_request("enable", manual.t)["refused"] == \
        "not armed (state safe)"


def test_a_stall_trips_with_its_lateness_in_milliseconds(bench):
    running(bench)
    bench.cycle(lateness_s=0.7256)          # long enough that a scale off by 0.1 % shows
    assert bench.loop.safe_reason == f"{FAULT_STALL} 725.6 ms"


def test_frames_after_an_own_frame_or_an_error_frame_are_read_in_the_same_cycle(bench):
    running(bench)
    ids = [f.frame_id for f in bench.setup.rig_rx_frames]
    own = bench.setup.codec.frame("COMMAND_LOAD")
    bench.bus.send(can.Message(arbitration_id=own.frame_id, data=bytes(own.length),
                               is_extended_id=False))
    bench.cycle()
    (_, (rx,)), = bench.log.of(ch.I_RX)[-1:]
    assert [r[0] for r in rx] == ids                 # our own frame skipped, not logged
    bench.bus.send(can.Message(arbitration_id=0x20000080, is_error_frame=True,
                               is_extended_id=True, data=b"\x00" * 8))
    bench.cycle()
    (_, (rx,)), = bench.log.of(ch.I_RX)[-1:]
    assert [r[0] for r in rx] == [0x20000080] + ids


def test_once_safe_the_commands_are_the_safe_values_and_the_controller_is_not_stepped(bench):
    running(bench)
    steps = []
    step = bench.loop.controller.step
    bench.loop.controller.step = lambda m: steps.append(1) or step(m)
    bench.cycle()
    assert steps == [1]
    bench.loop.trip(bench.t, "bus_error")
    for _ in range(3):
        bench.cycle()
    assert steps == [1]
    safe = tuple(bench.loop.safe_commands)
    assert [(tuple(v[1:-1]), v[-1]) for _, v in bench.log.of(ch.I_COMMAND)[-3:]] == \
        [(safe, SAFE)] * 3


@pytest.mark.parametrize("bad", [float("nan"), float("inf")])
def test_a_non_finite_command_counts_one_fault_trips_and_sends_safe(bench, bad):
    running(bench)
    n = len(bench.loop.safe_commands)
    bench.loop.controller.step = lambda m: (bad,) + (0.0,) * (n - 1)
    bench.cycle()
    assert bench.loop.supervisor.state == SAFE and bench.loop.fault_count == 1
    assert bench.loop.safe_reason == FAULT_COMMAND
    (_, v), = bench.log.of(ch.I_COMMAND)[-1:]
    assert tuple(v[1:-1]) == tuple(bench.loop.safe_commands)


def test_each_cycle_sends_every_command_frame_with_the_commands_it_logs(bench):
    running(bench)
    n = len(bench.loop.safe_commands)
    wanted = tuple(0.1 * (i + 1) for i in range(n))       # inside every command's range
    bench.loop.controller.step = lambda m: wanted
    bench.cycle()
    (_, v), = bench.log.of(ch.I_COMMAND)[-1:]
    assert tuple(v[1:-1]) == wanted
    (_, (tx,)), = bench.log.of(ch.I_TX)[-1:]
    names = bench.setup.command_names
    sent = {}
    for fid, data in tx:
        values = bench.setup.codec.by_id[fid].decode(bytes.fromhex(data))[0]
        sent.update({k: val for k, val in values.items() if k in names})
    assert set(sent) == set(names)
    for name, value in zip(names, wanted):
        assert sent[name] == pytest.approx(value, abs=2.5e-4)    # the signals' resolution


def edited_dbc(tmp_path, old, new, article="closed_centre_ehps"):
    """An article's DBC with every `old` replaced, in tmp_path."""
    text = (ROOT / "config" / article / f"{article}.dbc").read_text()
    assert old in text
    (tmp_path / "edited.dbc").write_text(text.replace(old, new))
    return str(tmp_path / "edited.dbc")


@pytest.mark.parametrize("status_ms, ok", [(1, False), (2, True), (3, False), (4, True)])
def test_a_status_frame_goes_at_a_whole_number_of_loop_periods(tmp_path, status_ms, ok):
    """The wheel loader's 500 Hz loop (2 ms): RIG_STATUS at 2 or 4 ms goes every 1 or 2
    cycles; at 1 ms (faster than the loop) or 3 ms (1.5 periods) the DBC would tell bus tools
    a period the rig cannot keep, and the bench is refused."""
    dbc = edited_dbc(tmp_path, 'BA_ "GenMsgCycleTime" BO_ 1312 100;',
                     f'BA_ "GenMsgCycleTime" BO_ 1312 {status_ms};', "wheel_loader_osp")
    if not ok:
        with pytest.raises(RigInputError, match=f"RIG_STATUS: GenMsgCycleTime {status_ms} ms "
                                                f"is not a whole number of loop periods"):
            Bench(article="wheel_loader_osp", dbc=dbc)
        return
    b = Bench(article="wheel_loader_osp", dbc=dbc)
    try:
        every = status_ms // 2
        assert b.loop.status_every == every
        status_id = b.setup.codec.frame("RIG_STATUS").frame_id
        for _ in range(4):
            b.cycle()
        sent = [sum(fid == status_id for fid, _ in tx) for _, (tx,) in b.log.of(ch.I_TX)]
        assert sent == ([1, 1, 1, 1] if every == 1 else [1, 0, 1, 0])
    finally:
        b.close()


def test_a_sensor_frame_below_the_bench_s_id_times_out_as_a_sensor(tmp_path):
    """The bench safety frame moved behind every sensor frame in priority (0x300): a sensor
    frame that stops is a sensor timeout, not the bench's."""
    b = Bench(dbc=edited_dbc(tmp_path, "BO_ 80 ", "BO_ 768 "))
    try:
        assert b.loop.bench_io_id == 0x300
        running(b)
        for _ in range(round(b.setup.bench.limits.sensor_timeout_s / PERIOD) + 2):
            b.cycle(skip=("SENSOR_LOAD",))
        assert b.loop.safe_reason == f"{FAULT_TIMEOUT} id=0x112"
    finally:
        b.close()
