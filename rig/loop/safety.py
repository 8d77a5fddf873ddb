"""Receive checks, command limits and the supervisor's state machine.

ReceiveChecker: every sensor frame is checked on receipt (length, CRC-8, alive counter,
signal ranges) and every expected frame id for timeout. A frame that fails CRC, length,
counter repetition or range is rejected: its values are not used and the last good values
stay. A counter jump (frames lost on the way) is accepted and reported.

Supervisor: init -> armed -> running, and safe from any state, latched until a reset (back
to init). init -> armed when every sensor frame has arrived; armed -> running only on a
request (an operator's enable, or the one automatic enable a replay or an unattended bench
is configured for) once the rig has been armed for `arm_cycles` clean cycles; running ->
armed on disable. Trips: a sensor timeout, `max_consecutive_rejects` rejected
frames in a row of one id (CRC, length, stuck counter, out of range), a measurement outside
its per-signal limits (the article's `[limits.signal.NAME]`, e.g. a chamber pressure or the
rack's travel), a stall longer than the watchdog, a CAN error frame or bus error, a
non-finite command, a sensor frozen while the signal it must move with moves
(FrozenSensorCheck), a log that cannot be written, and the bench's safety inputs
(BenchSafety: E-stop chain, enable switch, interlocks, their frame lost). In safe, and
until running, every command holds the safe value the article declares (for the
closed-centre rig: chambers vented, the driver steers manually; load valve at null).
"""
import math

INIT, ARMED, RUNNING, SAFE = 0, 1, 2, 3
TIME_EPS_S = 1e-9            # times closer than this are the same cycle's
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
FAULT_STALL = "stall"
FAULT_ERROR_FRAME = "can_error_frame"
FAULT_BUS = "can_bus_error"
FAULT_REJECTS = "consecutive_rejects"
FAULT_LOG = "log_write_failed"
FAULT_FROZEN = "frozen_sensor"
FAULT_ESTOP = "estop"
FAULT_ENABLE = "enable_switch_open"
FAULT_INTERLOCK = "interlock_open"
FAULT_BENCH_IO_LOST = "bench_io_lost"
FAULT_DUPLICATE = "duplicate_sender"
# a second sender of an id, by rate: more than this many times the frames its DBC period
# gives over a second in which the loop kept its deadlines (one sender's frames never
# come faster than their period but in a burst after a stall, which that excludes; two
# senders give twice as many)
DUPLICATE_RATE = 1.75
# a reset waits this long after the last sign of a second sender
DUPLICATE_HOLD_S = 2.0


class ReceiveChecker:
    """Per-id receive state: last counter and time of the last accepted frame."""

    def __init__(self, frames, timeout_s, timeouts=None):
        self.frames = {f.frame_id: f for f in frames}
        self.timeout_s = timeout_s
        # per id: its own timeout where given (the bench's safety frame), else timeout_s
        self.timeouts = {fid: (timeouts or {}).get(fid, timeout_s) for fid in self.frames}
        self.last_counter = {fid: None for fid in self.frames}
        self.prev_counter = {fid: None for fid in self.frames}
        self.interleaved = {fid: 0 for fid in self.frames}      # in a row (two senders)
        self.duplicate_s = {fid: None for fid in self.frames}   # last sign of a 2nd sender
        self._rate_t0 = None
        self._rate_n0 = {}
        self.last_ok_s = {fid: None for fid in self.frames}
        self.accepted = {fid: 0 for fid in self.frames}
        self.rejected = {fid: 0 for fid in self.frames}
        self.consecutive_rejects = {fid: 0 for fid in self.frames}
        self.unknown = 0
        self.timed_out = set()
        self._all_seen = False

    def check(self, frame_id, data, now_s):
        """Returns (values or None, fault name or OK). values is None when rejected."""
        f = self.frames.get(frame_id)
        if f is None:
            self.unknown += 1
            return None, FAULT_UNKNOWN_ID
        if len(data) != f.length:
            return self._reject(frame_id, FAULT_LENGTH)
        values, counter, crc_ok, out_of_range = f.decode(data)
        if not crc_ok:
            return self._reject(frame_id, FAULT_CRC)
        last_counter = self.last_counter
        last = last_counter[frame_id]
        fault = OK
        if last is not None and counter != (last + 1) & 0xF:
            if counter == last:
                return self._reject(frame_id, FAULT_COUNTER_REPEAT)
            fault = self._out_of_sequence(frame_id, counter)
        self.prev_counter[frame_id] = last
        last_counter[frame_id] = counter
        if fault == FAULT_DUPLICATE:
            self.duplicate_s[frame_id] = now_s
            return self._reject(frame_id, FAULT_DUPLICATE)
        if out_of_range:
            return self._reject(frame_id, FAULT_RANGE)
        self.consecutive_rejects[frame_id] = 0
        self.accepted[frame_id] += 1
        self.last_ok_s[frame_id] = now_s
        if self.timed_out:
            self.timed_out.discard(frame_id)
        return values, fault

    def accept_checked(self, frames, now_s):
        """What `check` keeps of each frame accepted in sequence, for frames known to pass
        every check without being checked here (ControlLoop.cycle_checked, the sweep
        mode's): frames [(frame id, alive counter, data, values)]."""
        prev, last, rejects = self.prev_counter, self.last_counter, self.consecutive_rejects
        accepted, last_ok, timed_out = self.accepted, self.last_ok_s, self.timed_out
        for frame_id, counter, _data, _values in frames:
            prev[frame_id] = last[frame_id]
            last[frame_id] = counter
            rejects[frame_id] = 0
            accepted[frame_id] += 1
            last_ok[frame_id] = now_s
            if timed_out:
                timed_out.discard(frame_id)

    def _out_of_sequence(self, frame_id, counter):
        """A counter neither the last one's successor nor the last one again: the frame
        before last's successor, twice in a row, is two streams interleaved (A5 B12 A6 B13);
        once, it is one sender's lost frame and a late one (5 7 6 7), a jump. (A frame in
        sequence ends a row without a word: the next one out of sequence cannot be the
        frame before last's successor, that is the last frame's counter again, so the row
        starts afresh there.)"""
        prev = self.prev_counter[frame_id]
        interleaved = prev is not None and counter == (prev + 1) & 0xF
        self.interleaved[frame_id] = self.interleaved[frame_id] + 1 if interleaved else 0
        return FAULT_DUPLICATE if self.interleaved[frame_id] >= 2 else FAULT_COUNTER_JUMP

    def _reject(self, frame_id, fault):
        self.rejected[frame_id] += 1
        self.consecutive_rejects[frame_id] += 1
        return None, fault

    def too_fast(self, now_s, trusted):
        """Ids whose frames came more than DUPLICATE_RATE times faster than their DBC period
        since the last call (call it about once a second): a second sender. trusted: the
        loop kept every deadline meanwhile (else frames queued by a stall come at once, and
        the window says nothing)."""
        out = []
        counts = {fid: self.accepted[fid] + self.rejected[fid] for fid in self.frames}
        if self._rate_t0 is not None and trusted:
            dt = now_s - self._rate_t0
            for fid, f in self.frames.items():
                if counts[fid] - self._rate_n0[fid] > DUPLICATE_RATE * dt / f.cycle_time_s + 2:
                    self.duplicate_s[fid] = now_s
                    out.append(fid)
        self._rate_t0, self._rate_n0 = now_s, counts
        return out

    def duplicate_blocker(self, now_s):
        """Ids a second sender was seen on within DUPLICATE_HOLD_S (a reset waits)."""
        return sorted(fid for fid, t in self.duplicate_s.items()
                      if t is not None and now_s - t < DUPLICATE_HOLD_S)

    def reset(self):
        """Forget what was seen (after a supervisor reset: every sensor must come again)."""
        for fid in self.frames:
            self.last_ok_s[fid] = None
            self.last_counter[fid] = None
            self.prev_counter[fid] = None
            self.interleaved[fid] = 0
            self.consecutive_rejects[fid] = 0
        self.timed_out.clear()
        self._all_seen = False

    def all_seen(self):
        """Every expected frame accepted at least once since the start or the last reset
        (a time once set is never unset but by reset, so a yes is kept)."""
        if not self._all_seen:
            self._all_seen = all(t is not None for t in self.last_ok_s.values())
        return self._all_seen

    def newly_timed_out(self, now_s):
        """Ids whose last accepted frame is older than the timeout (each reported once)."""
        out = []
        timeouts = self.timeouts
        for fid, t in self.last_ok_s.items():
            # "older than": by more than a nanosecond, so that a float's rounding of two
            # cycle times (0.105 - 0.100 = 0.0050000000000000044) does not trip a cycle early
            if t is not None and now_s - t > timeouts[fid] + TIME_EPS_S \
                    and fid not in self.timed_out:
                self.timed_out.add(fid)
                out.append(fid)
        return out


class Supervisor:
    """The rig's state machine (see the module's docstring). Requests (enable, disable,
    reset) return "" when done, else why not; the loop decides whether a reset's cause has
    cleared and whether the bench's inputs allow running."""

    def __init__(self, arm_cycles=10, auto_enable=False):
        self.state = INIT
        self.arm_cycles = arm_cycles
        self.auto_enable = auto_enable     # one automatic enable, the first time it is ready
        self._clean = 0

    def step(self, all_sensors_seen, may_run=True):
        """Advance on a clean cycle: init -> armed, and armed -> running for the one
        automatic enable (when may_run: the bench's safety inputs allow it). Returns the new
        state's name on a transition, else None."""
        if self.state == INIT and all_sensors_seen:
            self.state = ARMED
            self._clean = 0
            return "armed"
        if self.state == ARMED:
            self._clean += 1
            if self.auto_enable and may_run and self._clean >= self.arm_cycles:
                self.auto_enable = False
                self.state = RUNNING
                return "running"
        return None

    def enable(self):
        """Operator's request: armed -> running once armed for arm_cycles clean cycles."""
        if self.state == RUNNING:
            return "already running"
        if self.state != ARMED:
            return f"not armed (state {STATE_NAMES[self.state]})"
        if self._clean < self.arm_cycles:
            return f"armed for {self._clean} of {self.arm_cycles} clean cycles"
        self.state = RUNNING
        return ""

    def disable(self):
        """Operator's request: running -> armed (commands safe, the rig stays ready)."""
        if self.state != RUNNING:
            return f"not running (state {STATE_NAMES[self.state]})"
        self.state = ARMED
        return ""

    def trip(self, reason):
        """Latch the safe state (the reason goes to the log with the event). Returns True on
        a transition."""
        if self.state != SAFE:
            self.state = SAFE
            return True
        return False

    def reset(self):
        """Operator reset: safe -> init. Returns True on a transition."""
        if self.state == SAFE:
            self.state = INIT
            return True
        return False


class BenchSafety:
    """The bench's safety inputs as the loop reads them from the safety controller's frame:
    `check(values, state)` returns the fault a state cannot go on with ("" if none): an open
    E-stop chain in any state but safe, an open enable switch or interlock while running.
    `blocker(values)` says what keeps the rig from running (for enable and reset)."""

    def __init__(self, estop, enable, interlocks):
        self.estop, self.enable = estop, enable
        self.interlocks = tuple(interlocks)

    def check(self, values, state):
        if state == SAFE:
            return ""
        if values.get(self.estop, 0.0) < 0.5:
            return FAULT_ESTOP
        if state == RUNNING:
            if values.get(self.enable, 0.0) < 0.5:
                return FAULT_ENABLE
            for name in self.interlocks:
                if values.get(name, 0.0) < 0.5:
                    return f"{FAULT_INTERLOCK} {name}"
        return ""

    def inputs(self, values):
        """{"estop", "enable", interlock...: "closed" | "open" | "unknown"} as the operator
        sees them (unknown: no safety frame received yet)."""
        def word(name):
            if name not in values:
                return "unknown"
            return "closed" if values[name] >= 0.5 else "open"
        return {"estop": word(self.estop), "enable": word(self.enable),
                **{name: word(name) for name in self.interlocks}}

    def blocker(self, values):
        if values.get(self.estop, 0.0) < 0.5:
            return "the E-stop chain is open"
        if values.get(self.enable, 0.0) < 0.5:
            return "the enable switch is open"
        for name in self.interlocks:
            if values.get(name, 0.0) < 0.5:
                return f"interlock {name} is open"
        return ""


class FrozenSensorCheck:
    """Plausibility of live sensors: a value that stays bit-identical for `frozen_s` while
    the signal it must move with changes by more than `min_change` is a stuck sensor behind
    a healthy frame (its alive counter runs, its CRC is right), which no receive check sees.
    checks: PlausibilityCheck-like objects (signal, moves_with, min_change, frozen_s)."""

    def __init__(self, checks):
        self.checks = tuple((c.signal, c.moves_with, c.min_change, c.frozen_s) for c in checks)
        self.reset()

    def reset(self):
        # per check: (value, time it took that value, moves_with's value then)
        self._since = [None] * len(self.checks)

    def check(self, values, now_s):
        """Returns the name of a frozen signal (first found), or "" if all are plausible."""
        since = self._since
        for i, (name, other, min_change, frozen_s) in enumerate(self.checks):
            v = values[name]
            s = since[i]
            if s is None or v != s[0]:
                since[i] = (v, now_s, values[other])
            elif now_s - s[1] >= frozen_s and abs(values[other] - s[2]) > min_change:
                return name
        return ""


class CommandLimits:
    """The article's command interfaces: clamp each command to [min, max]; a command that is
    not finite sends every command to its safe value (and is a fault)."""

    def __init__(self, decls):
        self.lo = tuple(float(c.min) for c in decls)
        self.hi = tuple(float(c.max) for c in decls)
        self.safe = tuple(float(c.safe) for c in decls)
        self._bounds = tuple(zip(self.lo, self.hi))

    def apply(self, cmd):
        """Returns (commands, fault): fault is FAULT_COMMAND with the safe commands if any
        value is not finite, else OK with the clamped values."""
        if len(cmd) != len(self.lo) or not math.isfinite(sum(cmd)):
            return self.safe, FAULT_COMMAND
        return tuple([lo if v < lo else (hi if v > hi else v)
                      for v, (lo, hi) in zip(cmd, self._bounds)]), OK
