"""The rig's own tables of a bench file (can, loop, limits, realtime, log, bench_io, operator,
calibration, the article's interface) and the scenario's base: pydantic schemas, the same
for every article. An article adds its own tables (rig.config.articles)."""
import re
from typing import Annotated, Literal

from pydantic import Field, field_validator

from rig.config.schema import Strict, span, span0

MAX_BUS_LOAD = 0.80
IDENTIFIER = r"^[a-z][a-z0-9_]*$"


class CanSection(Strict):
    interface: str = Field("virtual", min_length=1)
    channel: str = Field("rig0", min_length=1)
    bitrate: int = Field(1_000_000, ge=10_000, le=1_000_000)        # ISO 11898-2 classic range
    fd: bool = False
    data_bitrate: int = Field(5_000_000, ge=1_000_000, le=8_000_000)  # CAN FD data phase
    reconnect_max_s: float = span(0, 60.0, 5.0)


class LoopSection(Strict):
    rate_hz: float = span(10.0, 20000.0, 1000.0, lo_open=False)
    # what a replay models of the bench's timing: "bench" = the commands computed from the
    # sensors sampled at t act on the plant from t + the sensor frames' bus time + the
    # loop's compute + the command frames' bus time (worst-case stuffing, at the configured
    # bitrates); "none" = from t (zero delay, the lockstep ideal)
    transport_delay: Literal["bench", "none"] = "bench"
    # the loop's compute per cycle on the bench: 100 us, about the daemon's median here
    # (benchmarks/loop_jitter.py); a bench PC with a core to itself is faster
    compute_s: float = span0(0.01, 1.0e-4)


class PlausibilityCheck(Strict):
    """A sensor whose value stays bit-identical (frozen) for `frozen_s` while the signal it
    must move with changes by more than `min_change` (SI units) is implausible: a sensor
    stuck on a live frame (its alive counter runs, its CRC is right). It trips safe."""
    signal: str = Field(min_length=1)
    moves_with: str = Field(min_length=1)
    min_change: float = span(0, 1.0e9)
    frozen_s: float = span(0, 60.0)


class SignalLimit(Strict):
    """A measurement outside [min, max] (SI units, either may be left out) trips safe with
    the fault named `fault`."""
    min: float | None = Field(None, ge=-1.0e12, le=1.0e12)
    max: float | None = Field(None, ge=-1.0e12, le=1.0e12)
    fault: str = Field(pattern=IDENTIFIER)


class LimitsSection(Strict):
    sensor_timeout_s: float = span(0, 1.0, 0.005)                # at least one period: checked
    max_consecutive_rejects: int = Field(3, ge=1, le=10000)
    watchdog_s: float = span(0, 10.0, 0.02)                      # at least one period: checked
    arm_cycles: int = Field(10, ge=0, le=1_000_000)
    plausibility: list[PlausibilityCheck] = Field(default_factory=list)   # [[limits.plausibility]]
    signal: dict[str, SignalLimit] = Field(default_factory=dict)          # [limits.signal.NAME]


class RealtimeSection(Strict):
    priority: int = Field(0, ge=0, le=99)       # SCHED_FIFO priority; 0 = normal scheduling
    cpu: int = Field(-1, ge=-1, le=4095)        # pin to this CPU; -1 = no affinity
    lock_memory: bool = False                   # mlockall(MCL_CURRENT | MCL_FUTURE)
    # the loop thread's timer slack, ns; 0 = leave as is (the kernel's 50 us for a normally
    # scheduled thread; a SCHED_FIFO thread has none)
    timer_slack_ns: int = Field(0, ge=0, le=50_000_000)
    # busy-wait this long before each deadline instead of sleeping to it, us; 0 = sleep
    # to the deadline. At most a quarter of the period: checked
    spin_us: float = span0(10_000.0, 0.0)


class LogSection(Strict):
    directory: str = Field("runs", min_length=1)
    flush_interval_s: float = span(0, 1.0, 0.5)
    # json: every channel a JSON object (any tool reads it); cdr: the numeric channels as
    # flat ROS 2 messages (natively typed for ROS 2 tools, 0.95 of JSON's size: docs/logs.md),
    # events and CAN frames still JSON. rig inspect, export, sweeps, the live view read both
    encoding: Literal["json", "cdr"] = "json"
    # rotation of the bench daemon's log (rig run, rig test): a new file once the open one
    # holds split_every_s of log time or split_bytes (0: never), each complete and readable
    # alone, RUN-0000.mcap, RUN-0001.mcap, ..., read as one run by RUN.mcap. At least a
    # second (many flush intervals) and a megabyte (the chunk): smaller is no log. A replay
    # writes one file
    split_every_s: float = Field(0.0, ge=0.0, le=7 * 86400.0)
    split_bytes: int = Field(0, ge=0, le=1 << 44)
    # disk space, for the bench daemon: it refuses to start where the free space lasts less
    # than min_free_s at the log's estimated rate (an hour: time to notice and make room),
    # and stops the run safe, every file complete, once the free space falls to
    # stop_free_bytes (256 MiB: room to finish the open file, whose summary and last chunk
    # are a few MB, and for the system's own writes)
    min_free_s: float = Field(3600.0, ge=0.0, le=30 * 86400.0)
    stop_free_bytes: int = Field(256 << 20, ge=1 << 20, le=1 << 44)

    @property
    def split(self):
        """Whether the daemon's log is split into a sequence of files."""
        return bool(self.split_every_s or self.split_bytes)


class BenchIoSection(Strict):
    """The bench's safety controller as an input frame (sent by the DBC node BENCH, with
    alive counter and CRC like every sensor frame): the E-stop chain, the enable switch and
    interlocks such as the door, each a 1-bit signal that reads 1 when closed (healthy). An
    open E-stop chain trips safe in any state, an open enable switch or interlock while
    running; the rig enables only with all of them closed. A frame missing for longer than
    timeout_s trips safe (default: 1.5 periods, the second frame missed)."""
    frame: str = Field(min_length=1)
    estop: str = Field("estop_chain_closed", pattern=IDENTIFIER)
    enable: str = Field("enable_switch_closed", pattern=IDENTIFIER)
    interlocks: list[str] = Field(default_factory=list)
    timeout_s: float | None = Field(None, gt=0, le=1.0)       # >= one period: checked


class OperatorSection(Strict):
    # `rig run --enable` (an unattended bench: running without an operator's request, once
    # at start) is refused unless the bench allows it here
    auto_enable: bool = False
    # who may enable and reset through the control socket besides root and the daemon's
    # user: a group of this machine (a lab's `rigops`); none: anyone who can connect
    group: str | None = Field(None, pattern=r"^[a-z_][a-z0-9_-]{0,31}$")

    @field_validator("group")
    @classmethod
    def _group_exists(cls, v):
        import grp
        if v is not None:
            try:
                grp.getgrnam(v)
            except KeyError:
                raise ValueError(f"no group {v!r} on this machine") from None
        return v


class CalibrationSection(Strict):
    """The bench's calibration file (relative to bench.toml; used when it exists) and the
    tare's bounds: the largest standard deviation (SI) a signal may show at rest, per
    measurement; a signal without a bound cannot be tared."""
    file: str = Field("calibration.toml", min_length=1)
    tare_max_std: dict[str, Annotated[float, Field(gt=0, le=1.0e9)]] = \
        Field(default_factory=dict)


class CommandDecl(Strict):
    """One command interface of the article: its range (the loop clamps to it) and the value
    it takes in init and safe."""
    name: str = Field(pattern=IDENTIFIER)
    min: float = Field(ge=-1.0e12, le=1.0e12)
    max: float = Field(ge=-1.0e12, le=1.0e12)
    safe: float = Field(ge=-1.0e12, le=1.0e12)


class DerivedDecl(Strict):
    """A logged sensor value computed from two measurements: plus - minus."""
    name: str = Field(pattern=IDENTIFIER)
    plus: str
    minus: str


class ArticleSection(Strict):
    name: str = Field(pattern=IDENTIFIER)
    description: str = ""
    measurements: list[str] = Field(min_length=1)
    commands: list[CommandDecl] = Field(min_length=1)
    internals: list[str] = Field(default_factory=list)
    derived: list[DerivedDecl] = Field(default_factory=list)
    commands_description: str = "Commands sent"
    default_scenario: str | None = Field(None, min_length=1)   # relative to bench.toml


class RigBench(Strict):
    """The part of bench.toml every article has; an article's model adds its tables."""
    article: ArticleSection
    dbc: str = Field(min_length=1)
    plant: str = Field("plant.toml", min_length=1)
    can: CanSection = CanSection()
    loop: LoopSection = LoopSection()
    limits: LimitsSection = LimitsSection()
    realtime: RealtimeSection = RealtimeSection()
    log: LogSection = LogSection()
    # the bench's safety controller's frame, or "none: REASON" where a bench has none (on a
    # real bus the rig runs without one only when its bench file says why)
    bench_io: BenchIoSection | str | None = None
    operator: OperatorSection = OperatorSection()
    calibration: CalibrationSection = CalibrationSection()

    @field_validator("bench_io", mode="before")
    @classmethod
    def _waiver(cls, v):
        if isinstance(v, str) and not (re.fullmatch(r"none: \S.{2,199}", v)
                                       and v.isprintable()):
            raise ValueError('a [bench_io] table, or "none: REASON": why this bench has no '
                             'safety controller, 3 to 200 printable characters')
        return v

    @property
    def safety_io(self):
        """The [bench_io] section, or None (no safety controller frame)."""
        return self.bench_io if isinstance(self.bench_io, BenchIoSection) else None

    @property
    def safety_io_waiver(self):
        """Why this bench has no safety controller ("none: REASON"'s reason), or None."""
        return self.bench_io[len("none: "):] if isinstance(self.bench_io, str) else None


class BenchEvents(Strict):
    """What the simulated bench's safety controller does during a scenario (times from the
    plant's start, s): the E-stop pressed (and released), the enable switch or the door
    opened, the safety frame no longer sent. Left out: never."""
    estop_at_s: float | None = Field(None, ge=0, le=86400)
    estop_released_at_s: float | None = Field(None, ge=0, le=86400)
    enable_open_at_s: float | None = Field(None, ge=0, le=86400)
    door_open_at_s: float | None = Field(None, ge=0, le=86400)
    frame_lost_at_s: float | None = Field(None, ge=0, le=86400)


class ScenarioBase(Strict):
    name: str = Field(min_length=1)
    duration_s: float = Field(gt=0, le=86400)      # at least one loop period: checked
    # what the operator does on a bench where no robot drives the profile (shown before
    # the run, whose clock starts when they confirm)
    instruction: str | None = Field(None, min_length=1, max_length=500)
    bench: BenchEvents | None = None


