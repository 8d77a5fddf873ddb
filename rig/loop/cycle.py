"""The controller side of the rig: one fixed-rate cycle, clock and bus injected.

    rx frames -> receive checks (decode, CRC, counter, range) -> supervisor -> controller
    -> command limits -> encode -> tx frames -> log hand-off

`ControlLoop.cycle(now_s)` is one period; whoever owns time calls it: the lockstep replay
with virtual time, the bench daemon on a real clock. The loop never reads a clock itself
except perf_counter for its own compute-time figure.
"""
import datetime
from operator import itemgetter
from time import perf_counter_ns

from rig.canbus.codec import STATUS_FRAME
from rig.logs import channels as ch
from rig.loop.safety import (
    ARMED,
    FAULT_BENCH_IO_LOST,
    FAULT_DUPLICATE,
    FAULT_ERROR_FRAME,
    FAULT_FROZEN,
    FAULT_REJECTS,
    FAULT_STALL,
    FAULT_TIMEOUT,
    FAULT_UNKNOWN_ID,
    OK,
    RUNNING,
    SAFE,
    STATE_NAMES,
    TIME_EPS_S,
    BenchSafety,
    CommandLimits,
    FrozenSensorCheck,
    ReceiveChecker,
    Supervisor,
)


class ControlLoop:
    """auto_enable: run without an operator's request, once, as soon as the rig is armed
    for arm_cycles clean cycles (replays; `rig run --enable` where the bench allows it).
    Otherwise the rig stays armed until `operator_request("enable", t)`."""

    def __init__(self, setup, bus, controller, log, auto_enable=False, calibration=None,
                 utc_anchor=None, sender_class=None):
        """sender_class: what encodes and sends the loop's own frames: a FrameSender on the
        bus (None, the default), or the sweep mode's (rig.sim.sweep_mode), which hands them
        over without one (bus None: nor python-can imported)."""
        if sender_class is None:
            from rig.canbus.canio import FrameSender as sender_class
        self.setup = setup
        # (UTC datetime, log time s) of the run's start: each event's date is that plus its
        # log time since (rig.logs.channels.utc_anchor); None: events without a date ("")
        self.utc_anchor = utc_anchor
        self.bus = bus
        self.controller = controller
        self.log = log
        codec = setup.codec
        measurements = setup.measurements
        lim = setup.bench.limits
        io = setup.bench.safety_io
        self.bench_io_id = setup.bench_io_frame.frame_id if io is not None else None
        self.bench_safety = BenchSafety(io.estop, io.enable, io.interlocks) \
            if io is not None else None
        self.checker = ReceiveChecker(
            setup.rig_rx_frames, lim.sensor_timeout_s,
            {self.bench_io_id: setup.bench_io_timeout_s} if io is not None else None)
        self.bench_values = {}
        # sensor calibration (rig.bench.calibration.Calibration): applied to every accepted
        # frame's values between decode and the checks
        self.calibration = calibration if calibration is not None and calibration.gains \
            else None
        self.supervisor = Supervisor(lim.arm_cycles, auto_enable)
        self.safe_reason = ""              # why the rig went safe last (not a shutdown)
        self.armed_ever = False
        self.max_rejects = lim.max_consecutive_rejects
        self.watchdog_s = lim.watchdog_s
        own = codec.sent_by("RIG")
        self.command_frames = codec.pickers("RIG", setup.command_names, every_cycle_only=True)
        self.status_frame = codec.frame(STATUS_FRAME)      # its signals: checked at set-up
        self.status_every = max(1, round(self.status_frame.cycle_time_s * setup.bench.loop.rate_hz))
        self.sender = sender_class(own)
        self.sent = self.sender.sent
        self.latest = {name: 0.0 for name in measurements}
        # per-signal limits in the article's bench.toml: (name, min, max, fault)
        inf = float("inf")
        self.signal_limits = tuple(
            (name, -inf if s.min is None else s.min, inf if s.max is None else s.max, s.fault)
            for name, s in lim.signal.items())
        self.command_limits = CommandLimits(setup.bench.article.commands)
        self.safe_commands = self.command_limits.safe
        self.derived = tuple((d.plus, d.minus) for d in setup.bench.article.derived)
        self.derived_names = tuple(d.name for d in setup.bench.article.derived)
        self.mode_code = getattr(controller, "mode_code", 0)
        self.cycle_index = 0
        self.fault_count = 0
        self.faults_by_kind = {}         # fault kind (rig.loop.safety's FAULT_ words): count
        self.overruns = 0
        self._unknown_reported = set()
        # frames with our own ids coming back (udp_multicast loops them back): not a fault
        self.own_ids = set(self.sent)
        self.measurement_names = tuple(measurements)
        names = self.measurement_names
        # the logged measurements out of `latest`, in their order, as a tuple (itemgetter
        # gives a bare value for one name)
        self._pick_measurements = itemgetter(*names) if len(names) > 1 else \
            (lambda d, n=names[0]: (d[n],))
        self.period_s = setup.period_s
        self.frozen = FrozenSensorCheck(lim.plausibility)
        self._estop_was_open = False
        # a second sender's rate is judged over about a second of the loop's own cycles
        self.rate_every = max(1, round(1.0 / setup.period_s))
        self._overruns_at_rate = 0

    def event(self, t_ns, kind, detail):
        self.log.record(ch.I_EVENTS, t_ns, (kind, detail, STATE_NAMES[self.supervisor.state],
                                            self._utc(t_ns)))

    def _utc(self, t_ns):
        if self.utc_anchor is None:
            return ""
        start, t0_s = self.utc_anchor
        return (start + datetime.timedelta(seconds=t_ns * 1e-9 - t0_s)).isoformat(
            timespec="microseconds")

    def _trip(self, t_ns, reason):
        if self.supervisor.trip(reason):
            self.safe_reason = reason
            self.event(t_ns, "state", f"safe: {reason}")
            return True
        return False

    def _count(self, kind):
        """One fault more, of kind (its first word: `frozen_sensor`, not its signal)."""
        self.fault_count += 1
        kind = kind.split(" ", 1)[0].split(":", 1)[0]
        self.faults_by_kind[kind] = self.faults_by_kind.get(kind, 0) + 1

    def _trip_on(self, t_ns, reason):
        """A condition that persists while it lasts: a fault once, when it trips."""
        if self._trip(t_ns, reason):
            self._count(reason)

    def trip(self, now_s, reason):
        """Put the rig in its safe state from outside the cycle (bus error, signal)."""
        self._count(reason)
        self._trip(int(round(now_s * 1e9)), reason)

    def shutdown(self, now_s):
        """End of a run: safe state, not counted as a fault."""
        if self.supervisor.trip("shutdown"):
            self.event(int(round(now_s * 1e9)), "state", "safe: shutdown")

    def reset(self, now_s, by="operator"):
        """Operator reset of a latched safe state, once its cause has cleared: back to init;
        every sensor must be seen again before the rig arms. Returns "" when done, else
        why not."""
        sup = self.supervisor
        if sup.state != SAFE:
            return f"not safe (state {STATE_NAMES[sup.state]})"
        cause = self.reset_blocker(now_s)
        if cause:
            return f"the cause persists: {cause}"
        sup.reset()
        self.checker.reset()
        self.frozen.reset()
        self.controller.reset()
        self.bench_values = {}
        self.safe_reason = ""
        self.event(int(round(now_s * 1e9)), "state", f"init: reset by {by}")
        return ""

    def reset_blocker(self, now_s):
        """What still holds the rig safe: a frame that stays missing, a measurement outside
        its limits, the bench's safety inputs."""
        checker = self.checker
        twice = checker.duplicate_blocker(now_s)    # (its frames refused: before "no frame")
        if twice:
            return "a second sender of " + ", ".join(f"0x{fid:03x}" for fid in twice)
        lost = [fid for fid, t in checker.last_ok_s.items()
                if t is None or now_s - t > checker.timeouts[fid] + TIME_EPS_S]
        if lost:
            return "no frame " + ", ".join(f"0x{fid:03x}" for fid in sorted(lost))
        latest = self.latest
        for name, lo, hi, fault in self.signal_limits:
            if not lo <= latest[name] <= hi:
                return f"{fault} ({name} = {latest[name]:.6g})"
        if self.bench_safety is not None:
            return self.bench_safety.blocker(self.bench_values)
        return ""

    def operator_request(self, word, now_s, by="operator"):
        """An operator's request (enable, disable, reset, status), answered as a dict; the
        event log keeps every request, who made it (`by`: the socket's peer, "operator"
        for one without: a signal, a test) and its answer."""
        sup = self.supervisor
        t_ns = int(round(now_s * 1e9))
        why = ""
        if word == "enable":
            why = self.bench_safety.blocker(self.bench_values) \
                if self.bench_safety is not None and sup.state == ARMED else ""
            why = why or sup.enable()
            if not why:
                self.controller.reset()
                self.event(t_ns, "state", f"running: enabled by {by}")
        elif word == "disable":
            why = sup.disable()
            if not why:
                self.event(t_ns, "state", f"armed: disabled by {by}")
        elif word == "reset":
            why = self.reset(now_s, by)
        elif word != "status":
            why = "unknown request"
        if word != "status":
            self.event(t_ns, "operator", f"{word} by {by}: {why or 'done'}")
        reply = {"ok": not why, "request": word, "state": STATE_NAMES[sup.state],
                 "t_s": now_s, "faults": self.fault_count, "overruns": self.overruns,
                 "cycles": self.cycle_index, "faults_by_kind": dict(self.faults_by_kind)}
        if self.bench_safety is not None:
            reply["bench_io"] = self.bench_safety.inputs(self.bench_values)
        if why:
            reply["refused"] = why
        if sup.state == SAFE:
            reply["safe_reason"] = self.safe_reason
        if word == "status":
            # the measurements of the last cycle (SI) and what the article derives of them,
            # as logged, for a station's live view: a few floats, made only when asked
            latest = self.latest
            reply["values"] = {**latest, **{name: latest[a] - latest[b] for name, (a, b)
                                            in zip(self.derived_names, self.derived)}}
        return reply

    def _rx_fault(self, t_ns, fid, fault, accepted):
        """A received frame's fault: counted, reported (an unknown id once), and the trips
        it makes: a second sender at once, a rejected frame once its id has been rejected
        max_consecutive_rejects times in a row."""
        self._count(fault)
        if fault != FAULT_UNKNOWN_ID or fid not in self._unknown_reported:
            if fault == FAULT_UNKNOWN_ID:
                self._unknown_reported.add(fid)
            self.event(t_ns, "rx_fault", f"{fault} id=0x{fid:03x}")
        if fault == FAULT_DUPLICATE:
            self._trip(t_ns, f"{FAULT_DUPLICATE} id=0x{fid:03x}")
        elif not accepted and fault != FAULT_UNKNOWN_ID and \
                self.checker.consecutive_rejects[fid] >= self.max_rejects:
            self._trip(t_ns, f"{FAULT_REJECTS} ({fault}) id=0x{fid:03x}")

    def _error_frame(self, t_ns, msg, rx_log):
        fid = msg.arbitration_id
        self._count(FAULT_ERROR_FRAME)
        rx_log.append((fid, bytes(msg.data).hex(), False, FAULT_ERROR_FRAME))
        self.event(t_ns, "rx_fault", f"{FAULT_ERROR_FRAME} 0x{fid:08x}")
        self._trip(t_ns, FAULT_ERROR_FRAME)

    def cycle(self, now_s, lateness_s=0.0, period_s=None):
        t_start = perf_counter_ns()
        t_ns = int(round(now_s * 1e9))
        recv = self.bus.recv
        check = self.checker.check
        latest = self.latest
        own_ids, bench_io_id, calibration = self.own_ids, self.bench_io_id, self.calibration
        rx_log = []
        if lateness_s > self.watchdog_s:
            self._count(FAULT_STALL)       # each stall is a fault, tripped or not
            self._trip(t_ns, f"{FAULT_STALL} {1e3 * lateness_s:.1f} ms")
        while True:
            msg = recv(0.0)
            if msg is None:
                break
            if msg.is_error_frame:
                self._error_frame(t_ns, msg, rx_log)
                continue
            fid = msg.arbitration_id
            if fid in own_ids:
                continue
            data = bytes(msg.data)
            values, fault = check(fid, data, now_s)
            if values is not None:
                rx_log.append((fid, data.hex(), True, fault))
                if fid == bench_io_id:
                    self.bench_values = values
                else:
                    if calibration is not None:
                        values = calibration.apply(values)
                    latest.update(values)
                if fault:
                    self._rx_fault(t_ns, fid, fault, True)
            else:
                rx_log.append((fid, data.hex(), False, fault))
                self._rx_fault(t_ns, fid, fault, False)
        return self._control(t_start, t_ns, now_s, rx_log, lateness_s, period_s)

    def cycle_checked(self, now_s, frames):
        """One period of the sweep mode (rig.sim.sweep_mode), on a virtual clock: the same
        period as `cycle`, but for its frames, which come as [(frame id, alive counter,
        data, values)] straight from their sender in this process, each known to pass every
        receive check (in sequence, its CRC right by construction, its values inside their
        ranges: the sender checked them as it encoded them)."""
        t_start = perf_counter_ns()
        t_ns = int(round(now_s * 1e9))
        latest, bench_io_id, calibration = self.latest, self.bench_io_id, self.calibration
        self.checker.accept_checked(frames, now_s)
        rx_log = []
        # the accepted frame's values taken in as `cycle` takes them, inline as there (a call
        # a frame would cost either path a few per cent of its period)
        for fid, _counter, data, values in frames:
            rx_log.append((fid, data.hex(), True, OK))
            if fid == bench_io_id:
                self.bench_values = values
            else:
                if calibration is not None:
                    values = calibration.apply(values)
                latest.update(values)
        return self._control(t_start, t_ns, now_s, rx_log, 0.0, None)

    def _control(self, t_start, t_ns, now_s, rx_log, lateness_s, period_s):
        """The period after its frames were taken: the checks over time and values, the
        supervisor, the controller, the commands sent, the period's records."""
        record = self.log.record
        latest = self.latest
        bench_io_id = self.bench_io_id
        k = self.cycle_index
        sup = self.supervisor
        if rx_log:
            record(ch.I_RX, t_ns, (rx_log,))
        if k % self.rate_every == 0:
            for fid in self.checker.too_fast(now_s, self.overruns == self._overruns_at_rate):
                self._count(FAULT_DUPLICATE)
                self.event(t_ns, "rx_fault", f"{FAULT_DUPLICATE} id=0x{fid:03x} (frames "
                                             f"faster than the DBC's period)")
                self._trip(t_ns, f"{FAULT_DUPLICATE} id=0x{fid:03x}")
            self._overruns_at_rate = self.overruns
        for fid in self.checker.newly_timed_out(now_s):
            fault = FAULT_BENCH_IO_LOST if fid == bench_io_id else FAULT_TIMEOUT
            self._count(fault)
            self.event(t_ns, "rx_fault", f"{fault} id=0x{fid:03x}")
            self._trip(t_ns, f"{fault} id=0x{fid:03x}")
        # plausibility of the accepted values, in every state
        for name, lo, hi, fault in self.signal_limits:
            v = latest[name]
            if v < lo or v > hi:
                self._trip_on(t_ns, fault)
        all_seen = self.checker.all_seen()
        bench_safety = self.bench_safety
        if all_seen:
            frozen = self.frozen.check(latest, now_s)
            if frozen:
                self._trip_on(t_ns, f"{FAULT_FROZEN} {frozen}")
            if bench_safety is not None and self.bench_values:
                self._bench_inputs(t_ns, sup.state)
        # the automatic enable waits for the bench's safety inputs as an operator would
        may_run = bench_safety is None or not sup.auto_enable or sup.state != ARMED \
            or not bench_safety.blocker(self.bench_values)
        became = sup.step(all_seen, may_run)
        if became:
            if became == "armed":
                self.armed_ever = True
                self.controller.reset()
                self.event(t_ns, "state", "armed: all sensor frames received")
            else:
                self.controller.reset()
                self.event(t_ns, "state", "running")
        state = sup.state
        if state == RUNNING:
            cmd, fault = self.command_limits.apply(self.controller.step(latest))
            if fault:
                self._count(fault)
                self._trip(t_ns, fault)
                state = sup.state
        else:
            cmd = self.safe_commands
        send = self.sender.send
        bus = self.bus
        tx_log = [(frame.frame_id, send(bus, frame, pick(cmd), now_s).hex())
                  for frame, pick in self.command_frames]
        if k % self.status_every == 0:
            f = self.status_frame
            # the counts saturate in the encoder at their 16 bits (never wrap)
            status = {"rig_state": state, "mode": self.mode_code,
                      "fault_count": self.fault_count, "overrun_count": self.overruns}
            tx_log.append((f.frame_id, send(bus, f, [status[key] for key in f.keys],
                                            now_s).hex()))
        derived = self.derived
        sensors = (k, *self._pick_measurements(latest),
                   *[latest[a] - latest[b] for a, b in derived]) if derived else \
            (k, *self._pick_measurements(latest))
        command, internals = (k, *cmd, state), (k, *self.controller.internals)
        compute_s = (perf_counter_ns() - t_start) * 1e-9
        # the period's records in one hand-off (a list's extend, after the compute time)
        self.log.record_all((
            (ch.I_TX, t_ns, (tx_log,)), (ch.I_SENSORS, t_ns, sensors),
            (ch.I_COMMAND, t_ns, command), (ch.I_CONTROLLER, t_ns, internals),
            (ch.I_TIMING, t_ns, (k, compute_s, lateness_s,
                                 self.period_s if period_s is None else period_s,
                                 self.overruns))))
        self.cycle_index = k + 1
        return compute_s

    def _bench_inputs(self, t_ns, state):
        """The bench's safety inputs, every cycle once every frame has come: the fault they
        make in this state (tripped once), and an E-stop pressed while already safe (no
        state changes, but a lab's log shows it)."""
        bench_safety, values = self.bench_safety, self.bench_values
        fault = bench_safety.check(values, state)
        if fault:
            self._trip_on(t_ns, fault)
        estop_open = values.get(bench_safety.estop, 0.0) < 0.5
        if estop_open and not self._estop_was_open and self.supervisor.state == SAFE \
                and not fault:
            self.event(t_ns, "bench_io", f"E-stop opened while safe "
                                         f"({self.safe_reason or 'shutdown'})")
        self._estop_was_open = estop_open
