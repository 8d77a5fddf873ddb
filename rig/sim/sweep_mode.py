"""The sweep mode of a replay: the lockstep replay's periods without the bus in between.

A lockstep replay (rig.sim.replay) runs the bench's code path frame for frame: each frame is
encoded, made into a python-can Message, queued on the lockstep bus, taken off it, decoded
and checked (length, CRC, alive counter, ranges), on both sides, every period. Between a
plant node and a loop in one process most of those checks cannot fail: the frame's sender
is the node (or the loop) itself, one encoder that gives a right CRC and the next counter,
with nothing on the way that could drop, repeat or corrupt a frame. The one check that can
fail is the range: a value outside its DBC signal's range is rejected by the receiver.

So the sweep mode hands each frame over as what its receiver would have made of it: the
sender encodes it (`FrameCodec.encode_decoded`, the bytes the log keeps and the values
decode would give back from them, range-checked) and the receiver takes those values as
accepted (`ControlLoop.cycle_checked`, `PlantNode.take`). Everything after the frames is
the lockstep replay's own code: the supervisor, the checks over time and values, the
controller, the command limits, the plant, the records. The log is payload-identical to
the lockstep replay's (tests/test_sweep_mode.py, every article and the CAN FD bench).

Where a frame would not pass (a value outside its range: the loop would reject it, count
it and in time trip), the sweep mode stops and the replay runs again in lockstep from the
start, so that the log is the lockstep replay's in every case; the result says so. Fault
injection, a live view and a paced replay need the frames themselves: the sweep mode
refuses them.
"""
from rig.canbus.sender import FrameSource


class NotNominal(Exception):
    """A frame the sweep mode cannot hand over as accepted: the replay runs in lockstep."""


class SweepSender(FrameSource):
    """The loop's sender in the sweep mode: `send` encodes as FrameSender.send does
    (the same alive counters, the same counts) and keeps, for the plant node, each frame's
    id, the values the node decodes and their out-of-range keys; no bus, no Message."""

    def __init__(self, frames):
        super().__init__(frames)
        self.handed = []        # [(frame id, values, out-of-range keys)] of the period

    def send(self, bus, frame, values, now_s):
        fid = frame.frame_id
        counter = self.counters[fid]
        self.counters[fid] = (counter + 1) & 0xF
        self.sent[fid] += 1
        data, decoded, bad = frame.encode_decoded(values, counter)
        self.handed.append((fid, decoded, bad))
        return data


class NodeFrames:
    """The plant node's frames of a period, handed over: `node_frames(now_s)` gives
    [(frame id, alive counter, data, values)] in the order the node sends them (its
    payloads), each encoded by its encode_decoded with its id's next alive counter and
    counted sent, as FrameSender.send numbers and counts them; or raises NotNominal where a
    value is outside its signal's range (the loop would reject the frame). The bench's
    safety frame, whose few inputs are each 0 or 1 and seldom change, is encoded once for
    each set of values and alive counter (`memo`)."""

    def __init__(self, node):
        self.node = node
        self.counters, self.sent = node.sender.counters, node.sender.sent
        self.sensors = tuple((f.frame_id, pick, f.encode_decoded, f)
                             for f, pick in node.sensor_frames)
        f = node.bench_frame
        # the bench's frame takes its values from the node's bench_payload, not the outputs
        self.bench = None if f is None else (f.frame_id, None, memo(f.encode_decoded), f)

    def __call__(self, now_s):
        node, counters, sent = self.node, self.counters, self.sent
        out = []
        bench_values = node.bench_payload(now_s)
        frames = self.sensors if bench_values is None else (self.bench,) + self.sensors
        y = node.sensor_values()
        for fid, pick, encode, frame in frames:
            counter = counters[fid]
            counters[fid] = (counter + 1) & 0xF
            sent[fid] += 1
            data, decoded, bad = encode(bench_values if pick is None else pick(y), counter)
            if bad:
                raise self._rejected(now_s, frame, bad)
            out.append((fid, counter, data, decoded))
        return out

    @staticmethod
    def _rejected(now_s, frame, keys):
        return NotNominal(f"at t = {now_s:.4f} s {frame.name} carries {', '.join(keys)} "
                          f"outside its DBC range, which the loop rejects")


MEMO_LIMIT = 4096      # encodings a memo keeps (a frame of 3 inputs needs 2^3 x 16 = 128)


def memo(encode_decoded):
    """encode_decoded(values, counter) of a frame whose values repeat, each (values,
    counter) encoded once: the bytes are immutable, and the values dict is only read by
    its receiver (the loop keeps the safety frame's as its bench values). Forgets them all
    past MEMO_LIMIT, so that values that do not repeat cost memory no more than that."""
    kept = {}

    def encode(values, counter):
        key = (*values, counter)
        got = kept.get(key)
        if got is None:
            if len(kept) >= MEMO_LIMIT:
                kept.clear()
            got = kept[key] = encode_decoded(values, counter)
        return got
    return encode


def take_commands(node, sender, now_s):
    """The loop's frames of the period to the plant node: its command frames set the
    valves (any other frame, the status frame, the node checks and leaves); then the node's
    command timeout. NotNominal where a command is outside its signal's range (the node
    would reject the frame and keep its valves)."""
    command_ids = node.command_ids
    for fid, decoded, bad in sender.handed:
        if fid in command_ids:
            if bad:
                raise NotNominal(f"at t = {now_s:.4f} s command frame 0x{fid:03x} carries "
                                 f"{', '.join(bad)} outside its DBC range, which the plant "
                                 f"node rejects")
            node.take(fid, decoded, now_s)
    sender.handed.clear()
    node.time_out(now_s)
