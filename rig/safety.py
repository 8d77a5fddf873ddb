"""Receive checks, command limits and the supervisor's state machine.

ReceiveChecker: every sensor frame is checked on receipt (length, CRC-8, alive counter,
signal ranges) and every expected frame id for timeout. A frame that fails CRC, length,
counter repetition or range is rejected: its values are not used and the last good values
stay. A counter jump (frames lost on the way) is accepted and reported.

Supervisor: init -> running -> safe. The rig leaves init when every sensor frame has
arrived once; a timeout or a rejected-frame fault latches safe until `reset()`. In safe the
assistance chambers are vented (meter-in closed, meter-out open: the driver steers
manually) and the load valve is at null (zero force rate).
"""
import math

INIT, ARMED, RUNNING, SAFE = 0, 1, 2, 3
STATE_NAMES = {INIT: "init", ARMED: "armed", RUNNING: "running", SAFE: "safe"}

OK = ""
FAULT_CRC = "crc"
FAULT_LENGTH = "length"
FAULT_COUNTER_REPEAT = "counter_repeat"
FAULT_COUNTER_JUMP = "counter_jump"
FAULT_RANGE = "range"
FAULT_UNKNOWN_ID = "unknown_id"
FAULT_TIMEOUT = "sensor_timeout"
FAULT_COMMAND = "command_not_finite"
FAULT_PRESSURE = "pressure_limit"


class ReceiveChecker:
    """Per-id receive state: last counter and time of the last accepted frame."""

    def __init__(self, frames, timeout_s):
        self.frames = {f.frame_id: f for f in frames}
        self.timeout_s = timeout_s
        self.last_counter = {fid: None for fid in self.frames}
        self.last_ok_s = {fid: None for fid in self.frames}
        self.accepted = {fid: 0 for fid in self.frames}
        self.rejected = {fid: 0 for fid in self.frames}
        self.unknown = 0
        self.timed_out = set()

    def check(self, frame_id, data, now_s):
        """Returns (values or None, fault name or OK). values is None when rejected."""
        f = self.frames.get(frame_id)
        if f is None:
            self.unknown += 1
            return None, FAULT_UNKNOWN_ID
        if len(data) != f.length:
            self.rejected[frame_id] += 1
            return None, FAULT_LENGTH
        values, counter, crc_ok, out_of_range = f.decode(data)
        if not crc_ok:
            self.rejected[frame_id] += 1
            return None, FAULT_CRC
        last = self.last_counter[frame_id]
        fault = OK
        if last is not None:
            if counter == last:
                self.rejected[frame_id] += 1
                return None, FAULT_COUNTER_REPEAT
            if counter != (last + 1) & 0xF:
                fault = FAULT_COUNTER_JUMP
        self.last_counter[frame_id] = counter
        if out_of_range:
            self.rejected[frame_id] += 1
            return None, FAULT_RANGE
        self.accepted[frame_id] += 1
        self.last_ok_s[frame_id] = now_s
        self.timed_out.discard(frame_id)
        return values, fault

    def all_seen(self):
        return all(t is not None for t in self.last_ok_s.values())

    def newly_timed_out(self, now_s):
        """Ids whose last accepted frame is older than the timeout (each reported once)."""
        out = []
        for fid, t in self.last_ok_s.items():
            if t is not None and now_s - t > self.timeout_s and fid not in self.timed_out:
                self.timed_out.add(fid)
                out.append(fid)
        return out


class Supervisor:
    def __init__(self):
        self.state = INIT
        self.latched_reason = ""

    def arm(self):
        """init -> running once every sensor has been seen. Returns True on a transition."""
        if self.state == INIT:
            self.state = RUNNING
            return True
        return False

    def trip(self, reason):
        """Latch the safe state. Returns True on a transition."""
        if self.state != SAFE:
            self.state = SAFE
            self.latched_reason = reason
            return True
        return False

    def reset(self):
        if self.state == SAFE:
            self.state = INIT
            self.latched_reason = ""
            return True
        return False

    @property
    def active(self):
        return self.state == RUNNING


SAFE_COMMANDS = (0.0, 1.0, 0.0, 1.0, 0.0)   # vent both chambers, load valve at null


def limit_commands(cmd, assist_max):
    """Clamp valve commands to their ranges. Returns (commands, fault) with fault set and
    the safe commands returned if any command is not finite."""
    ri, ro, li, lo, ld = cmd
    if not math.isfinite(ri + ro + li + lo + ld):     # a NaN or inf anywhere propagates
        return SAFE_COMMANDS, FAULT_COMMAND

    def c01(v):
        return 0.0 if v < 0.0 else (assist_max if v > assist_max else v)

    return (c01(ri), c01(ro), c01(li), c01(lo), -1.0 if ld < -1.0 else (1.0 if ld > 1.0 else ld)), OK
