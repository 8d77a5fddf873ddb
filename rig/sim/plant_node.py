"""The simulated plant behind a CAN node: decode commands, step the plant, encode sensors.

It speaks the same frames as the rig hardware, on its own python-can bus object and with
its own codec instance: plant and controller share no Python objects. Like real valve
amplifiers, it puts every command to the article's safe value when command frames stop or fail
their checks for longer than `command_timeout_s`.
"""
import collections
import math

from rig.canbus.codec import RigCodec
from rig.canbus.sender import FrameSource
from rig.errors import RigInputError
from rig.loop.safety import ReceiveChecker

BENCH_EVENT_EPS_S = 1e-12    # a bench event at t counts from a period stamped t, rounding aside


class PlantDiverged(Exception):
    """The plant's state became non-finite: what it was given cannot be simulated."""


def diverged_refusal(setup, exc, after=""):
    """The one-line refusal of a plant that diverged, naming its plant file and the --set
    overrides of the plant or scenario that were given (the likely cause)."""
    sets = [k for k in setup.overrides if k.split(".")[0] in ("plant", "scenario")]
    given = f" (with --set {', '.join(sets)})" if sets else ""
    return RigInputError(setup.plant_path, f"{exc}{given}{after}")


class PlantNode:
    def __init__(self, setup, bus, command_timeout_s=0.02, tamper=None, tamper_rx=None,
                 transport_delay_s=0.0):
        self.bus = bus
        self.codec = RigCodec(setup.dbc_path)        # own instance, parsed from the file
        self.plant = setup.make_plant()
        self.truth_names = self.plant.TRUTH
        self.sensor_frames = self.codec.pickers("PLANT", self.truth_names)
        commands = [f for f in self.codec.sent_by("RIG") if f.every_cycle]
        self.checker = ReceiveChecker(self.codec.sent_by("RIG"), command_timeout_s)
        self.command_ids = {f.frame_id for f in commands}
        self.command_timeout_s = command_timeout_s
        order = self.plant.COMMANDS
        safe = dict(zip(setup.command_names, setup.safe_commands))
        missing = [n for n in order if n not in safe]
        if missing:
            setup.refuse(("article", "commands"), f"article.commands: the plant takes "
                         f"{missing[0]}, which the article does not declare")
        self.safe_commands = [safe[n] for n in order]
        self.valves = list(self.safe_commands)
        # the bench's safety controller's frame, where the bench has one (sent beside the
        # sensor frames: the simulated bench is one node)
        io = setup.bench.safety_io
        self.bench_frame = None if io is None else \
            next(f for f in self.codec.sent_by("BENCH") if f.name == io.frame)
        # at its DBC period: every cycle, or every n-th where its period is longer (the
        # CAN FD bench's, 1 ms at 5 kHz)
        self.bench_every = 1 if self.bench_frame is None or self.bench_frame.every_cycle \
            else max(1, round(self.bench_frame.cycle_time_s / setup.period_s))
        self._publishes = 0
        # fault injection: tamper(frame_id, data, now_s) -> data to send, or None to drop.
        # bus None: the sweep mode's node, whose frames are handed over (no python-can, and
        # no fault injection: the sweep mode refuses it)
        own = [f for f, _ in self.sensor_frames] + ([self.bench_frame] if self.bench_frame
                                                    else [])
        if bus is None:
            self.sender = FrameSource(own)
        else:
            from rig.canbus.canio import FrameSender
            self.sender = FrameSender(own, tamper)
        self.sent = self.sender.sent
        self.dropped = self.sender.dropped
        self.commands_safe = True
        self.went_safe_at_s = None
        self._last_cmd_s = None
        self._valve_keys = {f.frame_id: tuple((k, order.index(k)) for k in f.keys
                                              if k in order) for f in commands}
        self.outputs = list(self.plant.outputs())
        self.substep_s = setup.article.substep_s(setup)
        # command loss: tamper_rx(frame_id, data, now_s) -> data, or None to lose the frame
        self.tamper_rx = tamper_rx
        # the bench's transport delay (lockstep replays): the commands taken at t act from
        # t + delay, in whole plant substeps: `periods` whole periods and `substeps` more
        n_sub = round(setup.period_s / self.substep_s)    # whole: RigSetup checks it
        delay = round(transport_delay_s / self.substep_s)
        self.delay_periods, self.delay_substeps = divmod(delay, n_sub)
        self.transport_delay_s = delay * self.substep_s
        self._history = collections.deque([list(self.safe_commands)] * (self.delay_periods + 2),
                                          maxlen=self.delay_periods + 2)
        # the simulated sensors' offsets (plant.toml [sensor_offsets]): added to the truth
        # in the frames only, the logged truth stays true
        self.sensor_offsets = tuple((self.truth_names.index(n), v)
                                    for n, v in setup.plant.sensor_offsets.items())
        # the bench's safety controller, where the bench has one: its frame with every
        # input closed, but for what the scenario's [bench] does
        self._t0 = None                  # the node's first publish: the bench events' zero
        # the simulated bench's panel, worked by hand (`rig run --sim-plant --sim-panel`):
        # {signal: 0 or 1} over what the scenario's events say; replaced whole, never changed
        self.panel = {}
        if io is not None:
            self.bench_events = setup.scenario.bench if setup.scenario is not None else None
            self._bench_keys = (io.estop, io.enable, tuple(io.interlocks))
            # where bench_inputs can change: each event's time as it compares it (every
            # BenchEvents field is a time, *_at_s); the values kept between (_bench_values)
            ev = self.bench_events
            self._bench_edges = () if ev is None else tuple(
                t - BENCH_EVENT_EPS_S for name, t in ev if t is not None)
            self._bench_kept = None

    PANEL_INPUTS = ("estop", "enable", "door")

    def work_panel(self, what, closed):
        """Open (closed=False) or close an input of the simulated bench's safety controller:
        the E-stop chain, the enable switch or the door interlocks (PANEL_INPUTS)."""
        if self.bench_frame is None:
            raise ValueError("this bench has no safety controller's frame")
        estop, enable, interlocks = self._bench_keys
        names = {"estop": (estop,), "enable": (enable,), "door": interlocks}[what]
        self.panel = {**self.panel, **{n: int(closed) for n in names}}

    def bench_inputs(self, t_s):
        """{signal: 0 or 1} of the bench's safety inputs t_s after the node's start, or None
        when its frame is not sent (lost)."""
        ev = self.bench_events
        estop, enable, interlocks = self._bench_keys
        values = {k: 1 for k in self.bench_frame.keys}

        def after(t):
            return t is not None and t_s >= t - BENCH_EVENT_EPS_S
        if ev is not None:
            if after(ev.frame_lost_at_s):
                return None
            if after(ev.estop_at_s) and not after(ev.estop_released_at_s):
                values[estop] = 0
            if after(ev.enable_open_at_s):
                values[enable] = 0
            if after(ev.door_open_at_s):
                for name in interlocks:
                    values[name] = 0
        if self.panel:
            values.update(self.panel)
        return values

    def _bench_values(self, t_s):
        """bench_inputs(t_s) as its frame's values (None: not sent), one list kept for as
        long as they cannot change: until the next of the scenario's bench events (their
        times, as bench_inputs compares them) or a new panel. Never changed by its users
        (the encoders only read it)."""
        kept = self._bench_kept
        if kept is not None and kept[0] <= t_s < kept[1] and kept[2] is self.panel:
            return kept[3]
        inputs = self.bench_inputs(t_s)
        values = None if inputs is None else [inputs[k] for k in self.bench_frame.keys]
        edges = self._bench_edges
        self._bench_kept = (max((e for e in edges if e <= t_s), default=-math.inf),
                            min((e for e in edges if e > t_s), default=math.inf),
                            self.panel, values)
        return values

    def sensor_values(self):
        """The plant's present outputs as its sensors give them: with their offsets."""
        y = self.outputs
        if self.sensor_offsets:
            y = list(y)
            for i, v in self.sensor_offsets:
                y[i] += v
        return y

    def bench_payload(self, now_s):
        """A publish at now_s, counted: the values of the bench's safety controller's
        frame where the bench has one and it is sent now (at its period, unless lost), else
        None."""
        if self._t0 is None:
            self._t0 = now_s
        k = self._publishes
        self._publishes += 1
        if self.bench_frame is not None and k % self.bench_every == 0:
            return self._bench_values(now_s - self._t0)
        return None

    def payloads(self, now_s):
        """What the node sends at now_s, in its order: [(frame, values in the order of
        frame.keys)]: the bench's safety controller's frame (where the bench has one, at
        its period, unless lost), then the sensor frames of the plant's present outputs."""
        y = self.sensor_values()
        values = self.bench_payload(now_s)
        out = [] if values is None else [(self.bench_frame, values)]
        out.extend([(frame, pick(y)) for frame, pick in self.sensor_frames])
        return out

    def publish(self, now_s):
        """Send the sensor frames of the plant's present outputs, stamped now_s."""
        send, bus = self.sender.send, self.bus
        for frame, values in self.payloads(now_s):
            send(bus, frame, values, now_s)

    def receive(self, now_s):
        """Take every pending command frame; go safe if commands are stale."""
        while True:
            msg = self.bus.recv(0.0)
            if msg is None:
                break
            data = bytes(msg.data)
            if self.tamper_rx is not None:
                data = self.tamper_rx(msg.arbitration_id, data, now_s)
                if data is None:
                    continue
            values, _ = self.checker.check(msg.arbitration_id, data, now_s)
            if values is None or msg.arbitration_id not in self.command_ids:
                continue
            self.take(msg.arbitration_id, values, now_s)
        self.time_out(now_s)

    def take(self, frame_id, values, now_s):
        """A command frame that passed the node's checks: the valves its values set."""
        for k, i in self._valve_keys[frame_id]:
            self.valves[i] = values[k]
        self._last_cmd_s = now_s
        self.commands_safe = False

    def time_out(self, now_s):
        """After the period's command frames: every valve to its safe value once commands
        have been missing for longer than command_timeout_s."""
        if self._last_cmd_s is None or now_s - self._last_cmd_s > self.command_timeout_s:
            if not self.commands_safe:
                self.valves[:] = self.safe_commands
                self.commands_safe = True
                self.went_safe_at_s = now_s

    def advance(self, k):
        """Integrate control period k with the commands in effect (the present ones, or
        with a transport delay those taken `delay` earlier); returns the plant's outputs
        (its TRUTH, sensors first) at its end as a list."""
        if self.transport_delay_s == 0.0:
            y = self.plant.step(self.valves, k)
        else:
            h = self._history
            h.append(list(self.valves))
            now, earlier = h[-1 - self.delay_periods], h[-2 - self.delay_periods]
            y = self.plant.step(now, k, (earlier, self.delay_substeps))
        if not math.isfinite(sum(y)):
            bad = [n for n, v in zip(self.truth_names, y) if not math.isfinite(v)]
            raise PlantDiverged(f"the simulated plant diverged (non-finite {', '.join(bad)}): "
                                f"its parameters or overrides make it unstable at the "
                                f"substep {self.substep_s:g} s")
        self.outputs = y
        return y
