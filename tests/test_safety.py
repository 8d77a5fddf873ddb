"""The safety components alone, at every boundary: the receive checks (the exact cycle a
timeout trips: one before not, at it yes; counters; CRC; length; range), the supervisor's
state machine (arm cycles counted exactly, enable and disable, latching, reset), and the
command limits (both limits clamp, a NaN or infinite command forces every command safe).
Frames are encoded with cantools from the article's DBC, independently of the rig's codec."""
import math

import cantools
import pytest

from rig.canbus.codec import RigCodec, crc8_sae_j1850
from rig.loop.safety import (
    ARMED,
    FAULT_COMMAND,
    FAULT_COUNTER_JUMP,
    FAULT_COUNTER_REPEAT,
    FAULT_CRC,
    FAULT_DUPLICATE,
    FAULT_LENGTH,
    FAULT_RANGE,
    FAULT_UNKNOWN_ID,
    INIT,
    OK,
    RUNNING,
    SAFE,
    BenchSafety,
    CommandLimits,
    FrozenSensorCheck,
    ReceiveChecker,
    Supervisor,
)
from tests.conftest import CONFIG

DBC = CONFIG / "closed_centre_ehps.dbc"
PERIOD = 0.001


@pytest.fixture(scope="module")
def frames():
    codec = RigCodec(DBC)
    return {f.frame_id: f for f in codec.sent_by("PLANT")}


@pytest.fixture(scope="module")
def db():
    return cantools.database.load_file(str(DBC))


def frame_bytes(db, fid, counter, **values):
    """A sensor frame as a DBC tool writes it: cantools for the signals, the alive counter,
    then the CRC-8/SAE-J1850 over the id (2 bytes, little endian) and the data before it."""
    m = db.get_message_by_frame_id(fid)
    sig = {s.name: 0 for s in m.signals}
    sig.update(values, alive_counter=counter & 0xF, crc8=0)
    data = bytearray(m.encode(sig, strict=False))
    data[-1] = crc8_sae_j1850(fid.to_bytes(2, "little") + bytes(data[:-1]))
    return bytes(data)


# --- receive checks ---------------------------------------------------------------------
def test_a_good_frame_is_accepted_with_its_values(frames, db):
    rc = ReceiveChecker(frames.values(), 5 * PERIOD)
    values, fault = rc.check(0x110, frame_bytes(db, 0x110, 0, torsion_bar_torque=1.5), 0.0)
    assert fault == OK and values["torsion_bar_torque_nm"] == pytest.approx(1.5)
    assert rc.accepted[0x110] == 1 and rc.rejected[0x110] == 0


def test_crc_length_repeat_and_range_reject_and_a_jump_is_reported(frames, db):
    rc = ReceiveChecker(frames.values(), 5 * PERIOD)
    good = frame_bytes(db, 0x110, 0)
    assert rc.check(0x110, good, 0.0)[1] == OK
    bad_crc = good[:-1] + bytes([good[-1] ^ 0x01])
    assert rc.check(0x110, bad_crc, 0.001) == (None, FAULT_CRC)
    assert rc.check(0x110, good[:-1], 0.001) == (None, FAULT_LENGTH)
    assert rc.check(0x110, good, 0.002) == (None, FAULT_COUNTER_REPEAT)   # counter 0 again
    assert rc.consecutive_rejects[0x110] == 3
    values, fault = rc.check(0x110, frame_bytes(db, 0x110, 1), 0.003)
    assert fault == OK and rc.consecutive_rejects[0x110] == 0             # a good one resets
    values, fault = rc.check(0x110, frame_bytes(db, 0x110, 3), 0.004)     # 2 lost
    assert values is not None and fault == FAULT_COUNTER_JUMP
    # counter wraps 15 -> 0 without a fault
    rc.check(0x110, frame_bytes(db, 0x110, 15), 0.005)
    assert rc.check(0x110, frame_bytes(db, 0x110, 0), 0.006)[1] == OK
    # out of the DBC range: the raw value of 31 Nm fits the 16 bits, the range says 30
    over = frame_bytes(db, 0x110, 1, torsion_bar_torque=31.0)
    assert rc.check(0x110, over, 0.007) == (None, FAULT_RANGE)
    assert rc.check(0x7FF, good, 0.008) == (None, FAULT_UNKNOWN_ID) and rc.unknown == 1


def test_one_sender_s_late_frames_far_apart_are_jumps_never_a_second_sender(frames, db):
    """A lost frame and a late one (5 7 6 7) is one sender's jump; the same again after
    clean frames is another jump, not the second half of an interleaving: a frame in
    sequence clears what the first one suggested."""
    rc = ReceiveChecker(frames.values(), 5 * PERIOD)
    counters = [0, 1, 2, 3, 4, 5, 7, 6, 7, 8, 9, 10, 12, 11, 12, 13]
    faults = []
    for i, c in enumerate(counters):
        values, fault = rc.check(0x110, frame_bytes(db, 0x110, c), i * PERIOD)
        if fault != FAULT_COUNTER_REPEAT:
            assert values is not None, (i, c, fault)
        faults.append(fault)
    assert FAULT_DUPLICATE not in faults
    assert faults.count(FAULT_COUNTER_JUMP) == 4 and faults.count(FAULT_COUNTER_REPEAT) == 0
    # while two streams interleaved (A5 B12 A6 B13 ...) are a second sender
    rc = ReceiveChecker(frames.values(), 5 * PERIOD)
    out = [rc.check(0x110, frame_bytes(db, 0x110, c), i * PERIOD)[1]
           for i, c in enumerate([5, 12, 6, 13, 7, 14])]
    assert FAULT_DUPLICATE in out


def test_a_timeout_trips_at_its_cycle_not_one_before(frames, db):
    timeout = 5 * PERIOD
    rc = ReceiveChecker(frames.values(), timeout)
    rc.check(0x111, frame_bytes(db, 0x111, 0), 0.100)
    # last good at 0.100: 0.105 is exactly the timeout (not over it), 0.106 is over
    assert rc.newly_timed_out(0.100 + timeout) == []
    assert rc.newly_timed_out(0.100 + timeout + PERIOD) == [0x111]
    assert rc.newly_timed_out(0.100 + timeout + 2 * PERIOD) == []        # reported once
    rc.check(0x111, frame_bytes(db, 0x111, 1), 0.2)                      # back
    assert 0x111 not in rc.timed_out
    assert rc.newly_timed_out(0.2 + timeout + PERIOD) == [0x111]         # and again


def test_an_id_of_its_own_timeout_trips_on_its_own_bound(frames, db):
    rc = ReceiveChecker(frames.values(), 0.5, {0x112: 1.5 * PERIOD})
    for fid in frames:
        rc.check(fid, frame_bytes(db, fid, 0), 0.0)
    assert rc.newly_timed_out(0.001) == []
    assert rc.newly_timed_out(0.002) == [0x112]


def test_all_seen_needs_every_id_and_reset_forgets(frames, db):
    rc = ReceiveChecker(frames.values(), 5 * PERIOD)
    ids = sorted(frames)
    for fid in ids[:-1]:
        rc.check(fid, frame_bytes(db, fid, 0), 0.0)
        assert not rc.all_seen()
    rc.check(ids[-1], frame_bytes(db, ids[-1], 0), 0.0)
    assert rc.all_seen()
    rc.reset()
    assert not rc.all_seen() and rc.newly_timed_out(1.0) == []


# --- supervisor ----------------------------------------------------------------------------
@pytest.mark.parametrize("arm_cycles", [0, 1, 10])
def test_auto_enable_runs_after_exactly_arm_cycles_clean_cycles(arm_cycles):
    sup = Supervisor(arm_cycles, auto_enable=True)
    assert sup.step(False) is None and sup.state == INIT
    assert sup.step(True) == "armed"
    # the cycle that arms is not a clean armed cycle; running after arm_cycles of them
    # (and at the first armed cycle for arm_cycles 0 or 1)
    for _ in range(arm_cycles - 1):
        assert sup.step(True) is None and sup.state == ARMED
    assert sup.step(True) == "running" and sup.state == RUNNING


def test_no_request_no_running_and_enable_waits_for_the_arm_cycles():
    sup = Supervisor(3)
    sup.step(True)                                      # armed
    for k in range(3):
        assert sup.enable() == f"armed for {k} of 3 clean cycles" and sup.state == ARMED
        assert sup.step(True) is None
    assert sup.enable() == "" and sup.state == RUNNING
    assert sup.enable() == "already running"
    for _ in range(100):
        sup.step(True)
    assert sup.state == RUNNING


def test_the_automatic_enable_waits_for_the_bench_and_happens_once():
    sup = Supervisor(2, auto_enable=True)
    sup.step(True)
    for _ in range(5):
        assert sup.step(True, may_run=False) is None and sup.state == ARMED
    assert sup.step(True, may_run=True) == "running"
    sup.trip("x")
    sup.reset()
    sup.step(True)
    for _ in range(10):
        sup.step(True)
    assert sup.state == ARMED                           # never again by itself


def test_disable_trip_latch_and_reset():
    sup = Supervisor(0)
    assert sup.disable() == "not running (state init)"
    sup.step(True)
    assert sup.enable() == "" and sup.disable() == "" and sup.state == ARMED
    assert sup.enable() == ""
    assert sup.trip("estop") is True and sup.state == SAFE
    assert sup.trip("again") is False
    for _ in range(10):
        sup.step(True)
    assert sup.state == SAFE and sup.enable() == "not armed (state safe)"
    assert sup.reset() is True and sup.state == INIT and sup.reset() is False


# --- bench safety inputs ---------------------------------------------------------------------
def test_bench_safety_by_state():
    b = BenchSafety("estop", "enable", ["door"])
    closed = {"estop": 1, "enable": 1, "door": 1}
    for state in (INIT, ARMED, RUNNING):
        assert b.check(closed, state) == ""
        assert b.check(dict(closed, estop=0), state) == "estop"
    assert b.check(dict(closed, estop=0), SAFE) == ""
    assert b.check(dict(closed, enable=0), ARMED) == ""
    assert b.check(dict(closed, enable=0), RUNNING) == "enable_switch_open"
    assert b.check(dict(closed, door=0), ARMED) == ""
    assert b.check(dict(closed, door=0), RUNNING) == "interlock_open door"
    assert b.blocker(closed) == ""
    assert b.blocker(dict(closed, door=0)) == "interlock door is open"
    assert b.blocker({}) == "the E-stop chain is open"


def test_rejects_are_counted_from_the_first_frame_on_and_reset_forgets_them(frames, db):
    """The consecutive rejects that trip the rig count from the very first frame (a sensor
    that never sent a good one), each reject once, and a reset starts them afresh."""
    rc = ReceiveChecker(frames.values(), 5 * PERIOD)
    good = frame_bytes(db, 0x110, 0)
    for n in (1, 2, 3):
        assert rc.check(0x110, good[:-1], 0.001 * n) == (None, FAULT_LENGTH)
        assert rc.consecutive_rejects[0x110] == n and rc.rejected[0x110] == n
    assert rc.check(0x110, good, 0.004)[1] == OK
    assert (rc.consecutive_rejects[0x110], rc.rejected[0x110], rc.accepted[0x110]) == (0, 3, 1)
    rc.check(0x110, good[:-1], 0.005)
    rc.reset()
    assert rc.consecutive_rejects[0x110] == 0 and rc.rejected[0x110] == 4
    assert rc.check(0x110, good[:-1], 0.006) == (None, FAULT_LENGTH)
    assert rc.consecutive_rejects[0x110] == 1


def test_a_bench_input_that_is_missing_counts_as_open():
    """A frame without the input's signal is an open chain, never a closed one."""
    b = BenchSafety("estop", "enable", ["door"])
    assert b.check({}, INIT) == "estop"
    assert b.check({"estop": 1}, ARMED) == ""
    assert b.check({"estop": 1}, RUNNING) == "enable_switch_open"
    assert b.check({"estop": 1, "enable": 1}, RUNNING) == "interlock_open door"
    assert b.blocker({"estop": 1}) == "the enable switch is open"
    assert b.blocker({"estop": 1, "enable": 1}) == "interlock door is open"
    assert b.blocker({"estop": 1, "enable": 0, "door": 1}) == "the enable switch is open"
    assert b.blocker({"estop": 0, "enable": 1, "door": 1}) == "the E-stop chain is open"


def test_a_frame_too_long_and_a_counter_that_goes_back_are_caught(frames, db):
    rc = ReceiveChecker(frames.values(), 5 * PERIOD)
    assert rc.check(0x110, frame_bytes(db, 0x110, 5), 0.0)[1] == OK
    assert rc.check(0x110, frame_bytes(db, 0x110, 6) + b"\x00", 0.001) == (None, FAULT_LENGTH)
    values, fault = rc.check(0x110, frame_bytes(db, 0x110, 3), 0.002)     # back by two
    assert values is not None and fault == FAULT_COUNTER_JUMP


def test_a_tripped_supervisor_stays_safe_whatever_it_is_asked():
    """The latch: neither the automatic enable still pending nor an operator's disable or
    enable takes a tripped rig out of safe; only reset does, and then to init."""
    sv = Supervisor(arm_cycles=3, auto_enable=True)
    sv.step(True)                                   # armed, the automatic enable pending
    sv.trip("estop")
    for _ in range(10):
        sv.step(True)
    assert sv.state == SAFE
    assert sv.disable().startswith("not running") and sv.state == SAFE
    assert sv.enable().startswith("not armed") and sv.state == SAFE
    assert sv.reset() and sv.state == INIT


def test_enable_is_refused_before_armed_even_with_no_arm_cycles():
    sv = Supervisor(arm_cycles=0)
    assert sv.enable().startswith("not armed") and sv.state == INIT
    sv.step(True)
    assert sv.enable() == "" and sv.state == RUNNING


def test_enable_is_granted_long_after_the_arm_cycles():
    sv = Supervisor(arm_cycles=3)
    sv.step(True)
    for _ in range(20):                             # armed for far more than 3 cycles
        sv.step(True)
    assert sv.enable() == "" and sv.state == RUNNING


def test_the_supervisor_s_default_is_the_configs():
    from rig.config import LimitsSection
    assert Supervisor().arm_cycles == LimitsSection().arm_cycles


# --- the frozen-sensor plausibility check -----------------------------------------------------
class Plaus:
    def __init__(self, signal, moves_with, min_change, frozen_s):
        self.signal, self.moves_with = signal, moves_with
        self.min_change, self.frozen_s = min_change, frozen_s


def feed(check, samples):
    """[(t, a, b)] -> the check's answer at each sample."""
    return [check.check({"a": a, "b": b}, t) for t, a, b in samples]


def test_a_frozen_sensor_trips_at_frozen_s_not_one_sample_before():
    """Times in eighths of a second: exact in binary, so the boundary is the law's own."""
    c = FrozenSensorCheck([Plaus("a", "b", 0.1, 0.25)])
    got = feed(c, [(0.0, 1.0, 5.0), (0.125, 1.0, 5.1), (0.25, 1.0, 5.2), (0.375, 1.0, 5.3)])
    assert got == ["", "", "a", "a"]


def test_the_partner_must_move_by_more_than_min_change():
    c = FrozenSensorCheck([Plaus("a", "b", 0.25, 0.25)])
    assert feed(c, [(0.0, 1.0, 5.0), (0.5, 1.0, 5.25), (1.0, 1.0, 5.0)]) == ["", "", ""]
    assert feed(c, [(1.5, 1.0, 4.5)]) == ["a"]             # moved 0.5 down: by magnitude
    c = FrozenSensorCheck([Plaus("a", "b", 0.25, 0.25)])
    assert feed(c, [(0.0, 1.0, 5.0), (1.0, 1.0, 5.0), (2.0, 1.0, 5.0)]) == ["", "", ""]


@pytest.mark.parametrize("step", [+0.5, -0.5])
def test_a_value_that_changes_either_way_restarts_the_clock(step):
    c = FrozenSensorCheck([Plaus("a", "b", 0.1, 0.25)])
    got = feed(c, [(0.0, 1.0, 5.0), (0.125, 1.0 + step, 5.2), (0.25, 1.0 + step, 5.4),
                   (0.375, 1.0 + step, 5.6)])
    assert got == ["", "", "", "a"]                        # 0.25 s after its change


def test_the_first_frozen_signal_is_named_and_reset_forgets():
    c = FrozenSensorCheck([Plaus("a", "b", 0.1, 0.25), Plaus("b", "a", 0.1, 0.25)])
    assert c.check({"a": 1.0, "b": 2.0}, 0.0) == ""
    assert c.check({"a": 1.0, "b": 3.0}, 0.25) == "a"      # b moves, a frozen
    c.reset()
    assert c.check({"a": 1.0, "b": 3.0}, 0.5) == ""
    assert c.check({"a": 2.0, "b": 3.0}, 0.75) == "b"      # now b frozen while a moves


# --- command limits --------------------------------------------------------------------------
class Decl:
    def __init__(self, lo, hi, safe):
        self.min, self.max, self.safe = lo, hi, safe


def test_both_limits_clamp_and_values_inside_pass_unchanged():
    lim = CommandLimits([Decl(0.0, 1.0, 0.0), Decl(-1.0, 1.0, 0.0)])
    assert lim.apply((0.5, -0.25)) == ((0.5, -0.25), OK)
    assert lim.apply((1.5, -3.0)) == ((1.0, -1.0), OK)
    assert lim.apply((-0.1, 2.0)) == ((0.0, 1.0), OK)
    assert lim.apply((1.0, -1.0)) == ((1.0, -1.0), OK)                   # at the limits


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
@pytest.mark.parametrize("where", [0, 1])
def test_a_non_finite_command_sends_every_command_safe(bad, where):
    lim = CommandLimits([Decl(0.0, 1.0, 0.0), Decl(-1.0, 1.0, 0.25)])
    cmd = [0.5, 0.5]
    cmd[where] = bad
    assert lim.apply(tuple(cmd)) == ((0.0, 0.25), FAULT_COMMAND)


def test_a_command_of_the_wrong_length_is_safe_too():
    lim = CommandLimits([Decl(0.0, 1.0, 0.0), Decl(-1.0, 1.0, 0.25)])
    assert lim.apply((0.5,)) == ((0.0, 0.25), FAULT_COMMAND)
    assert lim.apply((0.5, 0.5, 0.5)) == ((0.0, 0.25), FAULT_COMMAND)
