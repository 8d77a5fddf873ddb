"""Receive checks that tell a new frame stream from a broken one, and one sender from two.

A counter's first frame, and the first after a reset, is a sync (no fault); a frame lost on
the wire is a counter jump (the frame after it accepted); two senders of one id, their
counters interleaved or their frames twice as fast as the DBC's period, are a
`duplicate_sender` fault: those frames are refused (logged not accepted), the rig goes safe,
so it neither arms nor enables, and a reset waits until the second sender has been quiet
for two seconds. The loop is the real ControlLoop against a bench side of its own
(tests/test_loop.py's Bench), a second FrameSender playing the second node."""
import pytest

from rig.canbus.canio import FrameSender
from rig.logs import channels as ch
from rig.loop.safety import ARMED, INIT, RUNNING, SAFE
from tests.test_loop import Bench, running

NAME = "SENSOR_LOAD"


class Second:
    """Another node sending `NAME` with counters of its own (started `offset` ahead), or
    copies of the first node's frames (same=True)."""

    def __init__(self, bench, offset=7):
        self.bench = bench
        self.frame = bench.frames[NAME]
        self.sender = FrameSender([self.frame])
        self.sender.counters[self.frame.frame_id] = offset

    def send(self):
        self.sender.send(self.bench.bus, self.frame, [0.0] * len(self.frame.keys), self.bench.t)


def rx_items(bench, frame_id):
    """(accepted, fault) of every logged received frame of an id, in order."""
    out = []
    for _, (items,) in bench.log.of(ch.I_RX):
        out += [(acc, fault) for fid, _, acc, fault in items if fid == frame_id]
    return out


def test_a_first_frame_and_the_first_after_a_reset_are_a_sync():
    """The bench side starts its counters anywhere (a plant that ran before the daemon):
    no fault; nor after a reset, where the counter goes on from elsewhere."""
    b = Bench()
    try:
        for f in b.frames.values():
            b.sender.counters[f.frame_id] = 9
        running(b)
        assert b.loop.fault_count == 0
        b.loop.trip(b.t, "test")
        assert b.loop.operator_request("reset", b.t)["ok"]
        for f in b.frames.values():                   # the stream comes back from elsewhere
            b.sender.counters[f.frame_id] = (b.sender.counters[f.frame_id] + 8) & 0xF
        for _ in range(3):
            b.cycle()
        assert b.loop.faults_by_kind == {"test": 1}                # the trip, no rx fault
    finally:
        b.close()


def test_a_lost_frame_is_a_jump_not_a_second_sender():
    b = Bench()
    try:
        running(b)
        fid = b.frames[NAME].frame_id
        b.sender.counters[fid] = (b.sender.counters[fid] + 1) & 0xF     # one lost on the wire
        for _ in range(5):
            b.cycle()
        assert b.loop.faults_by_kind == {"counter_jump": 1}
        assert b.loop.supervisor.state == RUNNING
        assert rx_items(b, fid)[-6:] == [(True, "")] + [(True, "counter_jump")] + \
            [(True, "")] * 4
    finally:
        b.close()


def test_one_sender_s_lost_frame_then_a_late_one_is_no_second_sender():
    """Counters 3 4 5 7 6 7 8 (a frame lost, then a late one): jumps, not two senders."""
    from rig.loop.safety import ReceiveChecker
    b = Bench()
    try:
        f = b.frames[NAME]
        checker = ReceiveChecker([f], 1.0)
        faults = [checker.check(f.frame_id, f.encode_values([0.0], c), 0.001 * i)[1]
                  for i, c in enumerate([3, 4, 5, 7, 6, 7, 8])]
        assert faults == ["", "", "", "counter_jump", "counter_jump", "", ""]
        assert checker.duplicate_s[f.frame_id] is None
    finally:
        b.close()


@pytest.mark.parametrize("state", ["init", "running"])
def test_interleaved_counters_of_two_senders_trip_at_the_second_interleave(state):
    b = Bench()
    try:
        if state == "running":
            running(b)
        second = Second(b)
        fid = b.frames[NAME].frame_id
        for _ in range(3):
            second.send()                    # between the first sender's frames
            b.cycle()
        assert b.loop.supervisor.state == SAFE
        assert b.loop.safe_reason == f"duplicate_sender id=0x{fid:03x}"
        items = rx_items(b, fid)
        assert (False, "duplicate_sender") in items             # refused, logged so
        assert b.loop.faults_by_kind["duplicate_sender"] >= 1
        # it never arms, and enable is refused, while the second sender goes on
        for _ in range(20):
            second.send()
            b.cycle()
        assert b.loop.supervisor.state == SAFE and not b.loop.operator_request(
            "enable", b.t)["ok"]
        reply = b.loop.operator_request("reset", b.t)
        assert reply["refused"] == f"the cause persists: a second sender of 0x{fid:03x}"
        # the second sender gone for two seconds: the reset goes through, the rig arms
        for _ in range(2001):
            b.cycle()
        assert b.loop.operator_request("reset", b.t)["ok"]
        for _ in range(3):
            b.cycle()
        assert b.loop.supervisor.state == ARMED
    finally:
        b.close()


def test_a_copy_of_every_frame_is_a_second_sender_by_its_rate():
    """A second node sending copies (same counters): each copy a repeat, never three
    refusals in a row; its rate, twice the DBC's, trips within about a second."""
    b = Bench()
    try:
        running(b)
        f = b.frames[NAME]
        tripped = None
        for k in range(2500):
            b.cycle()
            data = f.encode_values([0.0], (b.sender.counters[f.frame_id] - 1) & 0xF)
            b.bus.send(__import__("can").Message(arbitration_id=f.frame_id, data=data))
            if b.loop.supervisor.state == SAFE:
                tripped = k
                break
        assert tripped is not None and tripped <= 2 * b.loop.rate_every
        assert b.loop.safe_reason == f"duplicate_sender id=0x{f.frame_id:03x}"
        assert b.loop.faults_by_kind["counter_repeat"] >= 900
    finally:
        b.close()


def test_frames_queued_by_a_stall_are_no_second_sender():
    """The loop stalls 0.5 s (the bench side's frames queue, as a bus's do) and then drains
    them at once: deadlines were skipped, the rate says nothing, no duplicate_sender."""
    b = Bench(**{"limits.watchdog_s": 1.0, "limits.sensor_timeout_s": 1.0})
    try:
        running(b)
        for _ in range(900):
            b.cycle()
        for _ in range(500):
            b.t = round(b.t + 0.001, 9)
            b.send_all()                     # sent; the loop is not there to take them
            b.loop.overruns += 1             # as the scheduler counts what it skipped
        for _ in range(1200):
            b.cycle()
        assert "duplicate_sender" not in b.loop.faults_by_kind
        assert b.loop.supervisor.state == RUNNING
    finally:
        b.close()


def test_an_init_state_with_one_sender_arms():
    b = Bench(auto_enable=False)
    try:
        b.cycle()
        assert b.loop.supervisor.state in (INIT, ARMED)
        for _ in range(20):
            b.cycle()
        assert b.loop.supervisor.state == ARMED and b.loop.fault_count == 0
    finally:
        b.close()


def test_frames_queued_before_the_start_are_drained_and_the_next_is_a_sync():
    """A daemon started beside a bench that runs already: what queued meanwhile (with a
    gap where a buffer overflowed) is discarded at the start, the next frames fault
    nothing (rig.bench.daemon.drain, as the daemon runs it on a real clock)."""
    from rig.bench.daemon import drain
    b = Bench()
    try:
        for k in range(5):
            if k == 2:
                for f in b.frames.values():                 # the overflow's gap
                    b.sender.counters[f.frame_id] = (b.sender.counters[f.frame_id] + 4) & 0xF
            b.send_all()
        assert drain(b.rig_bus) == 5 * len(b.frames)
        for _ in range(12):
            b.cycle()
        assert b.loop.fault_count == 0 and b.loop.supervisor.state == RUNNING
    finally:
        b.close()
