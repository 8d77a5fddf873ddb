"""Configuration: TOML files validated on load, `--set key=value` overrides, and the test
article they describe.

A bench file (config/<article>/bench.toml) names its article in `[article]`: the plant
module `plant_models.<name>` and the controller module `controllers.<name>`, chosen by that
string as python-can chooses an interface, and the article's interface in data: the
measurements it reads, the commands it writes (range and safe value), the internals it
logs, derived signals. The rig's own tables (can, loop, limits, realtime, log) are the same
for every article; the article's modules add their own tables (BENCH_SECTIONS, PLANT_CONFIG,
TABLE_FILES, SCENARIO_SECTIONS) and checks. Files: the bench file names the DBC, the plant
parameters and the article's table files (paths relative to it); a scenario gives the
driver's or steering robot's profile and duration.

A bad file is refused with one message naming the file (or the `--set` option), the key and
what was expected. `--set` addresses keys as `can.bitrate=500000`,
`controller.prefilter=lowpass`, `plant.mechanics.column_friction_nm=0`,
`boost_curves.flat.closing_torque_nm=3`, `scenario.duration_s=2`.
"""
import csv
import functools
import hashlib
import importlib
import math
import re
import tomllib
from pathlib import Path
from typing import Annotated, Literal, Optional

from pydantic import Field, ValidationError, create_model, field_validator

from rig.article import Controller, ControllerModule, Plant, PlantModule, missing_parts
from rig.codec import DBC_ENCODING, FD_LENGTHS, STATUS_FIELDS, STATUS_FRAME, RigCodec
from rig.errors import RigInputError, toml_problem
from rig.schema import MAX_WHEEL_DEG, Strict, span, span0

BAR = 1.0e5
DEG = math.pi / 180.0
MAX_BUS_LOAD = 0.80
CONFIG_ROOT = Path(__file__).resolve().parents[1] / "config"
DEFAULT_ARTICLE = "closed_centre_ehps"
IDENTIFIER = r"^[a-z][a-z0-9_]*$"


# --- the rig's own tables --------------------------------------------------------------------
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
    min: Optional[float] = Field(None, ge=-1.0e12, le=1.0e12)
    max: Optional[float] = Field(None, ge=-1.0e12, le=1.0e12)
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
    # flat ROS 2 messages (a fraction of the size and of the writer's cost: long runs),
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
    timeout_s: Optional[float] = Field(None, gt=0, le=1.0)       # >= one period: checked


class OperatorSection(Strict):
    # `rig run --enable` (an unattended bench: running without an operator's request, once
    # at start) is refused unless the bench allows it here
    auto_enable: bool = False
    # who may enable and reset through the control socket besides root and the daemon's
    # user: a group of this machine (a lab's `rigops`); none: anyone who can connect
    group: Optional[str] = Field(None, pattern=r"^[a-z_][a-z0-9_-]{0,31}$")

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
    default_scenario: Optional[str] = Field(None, min_length=1)   # relative to bench.toml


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
    bench_io: Optional[BenchIoSection | str] = None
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
    estop_at_s: Optional[float] = Field(None, ge=0, le=86400)
    estop_released_at_s: Optional[float] = Field(None, ge=0, le=86400)
    enable_open_at_s: Optional[float] = Field(None, ge=0, le=86400)
    door_open_at_s: Optional[float] = Field(None, ge=0, le=86400)
    frame_lost_at_s: Optional[float] = Field(None, ge=0, le=86400)


class ScenarioBase(Strict):
    name: str = Field(min_length=1)
    duration_s: float = Field(gt=0, le=86400)      # at least one loop period: checked
    # what the operator does on a bench where no robot drives the profile (shown before
    # the run, whose clock starts when they confirm)
    instruction: Optional[str] = Field(None, min_length=1, max_length=500)
    bench: Optional[BenchEvents] = None


# --- articles ------------------------------------------------------------------------------
class Article:
    """A test article's two packages, found by name (plant_models.<name>,
    controllers.<name>), checked against the article protocol (rig.article), and the
    schemas they add."""

    def __init__(self, name, source):
        self.name = name
        modules = []
        for package, protocol in (("plant_models", PlantModule),
                                  ("controllers", ControllerModule)):
            module_name = f"{package}.{name}"
            try:
                module = importlib.import_module(module_name)
            except ModuleNotFoundError as exc:
                if exc.name not in (package, module_name):
                    raise              # the article's own import failed: a bug, not input
                raise RigInputError(source, f"article.name: no test article {name!r} (no "
                                            f"module {exc.name}); known: "
                                            f"{', '.join(known_articles())}") from None
            missing = missing_parts(module, protocol)
            if missing:
                raise RigInputError(source, f"article.name: {module_name} is not a test "
                                            f"article's entry point: it lacks {missing[0]} "
                                            f"(rig.article.{protocol.__name__})")
            modules.append(module)
        self.plant, self.controller = modules
        sections = {k: (m, m()) for k, m in self.controller.BENCH_SECTIONS.items()}
        files = {k: (str, Field(default, min_length=1))
                 for k, (default, _) in getattr(self.plant, "TABLE_FILES", {}).items()}
        self.bench_model = create_model(f"{name}_bench", __base__=RigBench, **sections, **files)
        self.scenario_model = create_model(
            f"{name}_scenario", __base__=ScenarioBase,
            **{k: (m, ...) for k, m in self.plant.SCENARIO_SECTIONS.items()})
        # plant.toml: the article's tables, and the rig's own [sensor_offsets] (SI, by
        # measurement: what the simulated bench's sensors add to the truth before their
        # frames go out; the tare's test object)
        self.plant_model = create_model(
            f"{name}_plant", __base__=self.plant.PLANT_CONFIG,
            sensor_offsets=(dict[str, float], Field(default_factory=dict)))
        self.table_files = getattr(self.plant, "TABLE_FILES", {})
        # the plant's integration substep: plant.toml's [simulation] substep_s, unless the
        # plant module says otherwise (substep_s(setup))
        self.substep_s = getattr(self.plant, "substep_s", _simulation_substep)
        # who drives the scenario's profile on a bench: the rig computer (a steering robot:
        # the controller says DRIVES_PROFILE = True), or an operator by hand, to whom a
        # step's instruction is shown (the simulated plant's driver stands in for them)
        self.robot_driven = bool(getattr(self.controller, "DRIVES_PROFILE", False))


def _simulation_substep(setup):
    return setup.plant.simulation.substep_s


@functools.lru_cache(maxsize=None)
def _article(name, source):
    """An Article per name (its schemas are built once per process)."""
    return Article(name, source)


def known_articles():
    """Names of the articles that have a package pair (plant_models/<name>/ and
    controllers/<name>/)."""
    root = CONFIG_ROOT.parent
    return sorted(p.parent.name for p in (root / "plant_models").glob("*/__init__.py")
                  if (root / "controllers" / p.parent.name / "__init__.py").is_file())


def article_of_scenario(scenario_path):
    """The bench file of the article folder a scenario lies in (config/<article>/scenarios/),
    or None."""
    p = Path(scenario_path).resolve()
    bench = p.parent.parent / "bench.toml"
    return bench if p.parent.name == "scenarios" and bench.is_file() else None


def default_bench(article=DEFAULT_ARTICLE):
    return CONFIG_ROOT / article / "bench.toml"


SIMULATED_INTERFACES = ("virtual", "lockstep")


def safety_controller_line(setup, simulated):
    """A bench on a real bus runs with its safety controller's frame (the E-stop), or with
    `bench_io = "none: REASON"`: then the line a console shows (and None with one). Refused
    without either; a simulated bus needs neither."""
    if setup.bench.safety_io is not None or simulated \
            or setup.bench.can.interface in SIMULATED_INTERFACES:
        return None
    waiver = setup.bench.safety_io_waiver
    if waiver is None:
        raise RigInputError(setup.bench_path, "bench_io: this bench has no safety controller "
                            "frame (no E-stop the rig reads): on a real bus it runs with one, "
                            "or with bench_io = \"none: REASON\"")
    return f"no bench safety controller (no E-stop the rig reads): {waiver}"


def default_scenario(bench_path):
    """The scenario a bench file names as its article's default (article.default_scenario)."""
    doc = _read_toml(bench_path)
    rel = doc.get("article", {}).get("default_scenario") if isinstance(doc.get("article"),
                                                                       dict) else None
    if not isinstance(rel, str):
        raise RigInputError(bench_path, "article.default_scenario: needed when no --scenario "
                                        "is given")
    return Path(bench_path).parent / rel


# --- loading -------------------------------------------------------------------------------
def parse_overrides(items):
    """['a.b=1', ...] -> {('a', 'b'): 1}; values are TOML literals, bare words are strings."""
    out = {}
    for item in items or ():
        if "=" not in item:
            raise RigInputError("--set", f"{item!r} is not key=value")
        key, raw = item.split("=", 1)
        key = key.strip()
        if not key or any(not part for part in key.split(".")):
            raise RigInputError("--set", f"{item!r} has an empty key")
        try:
            value = tomllib.loads(f"v = {raw}")["v"]
        except tomllib.TOMLDecodeError:
            value = raw
        except (ValueError, RecursionError) as exc:     # an integer past 4300 digits; depth
            raise RigInputError("--set", f"{key}: {toml_problem(exc)}") from None
        out[tuple(key.split("."))] = value
    return out


def _read_toml(path, source=None, digests=None):
    """A TOML file as a dict; source names who asked for it (a --set option) in errors;
    digests (a dict), where given, gets the SHA-256 of the very bytes parsed, by path."""
    path = Path(path)
    where = f"{source}: {path}" if source else path
    if not path.exists():
        raise RigInputError(where, "file not found")
    if not path.is_file():
        raise RigInputError(where, "not a regular file")
    try:
        with path.open("rb") as fh:
            raw = fh.read()
        doc = tomllib.loads(raw.decode())
        if digests is not None:
            digests[str(path.resolve())] = hashlib.sha256(raw).hexdigest()
        return doc
    except tomllib.TOMLDecodeError as exc:
        raise RigInputError(where, f"not valid TOML: {exc}") from None
    except UnicodeDecodeError as exc:               # (a ValueError: before that clause)
        raise RigInputError(where, f"not valid TOML: not UTF-8 text (byte {exc.start})") \
            from None
    except (ValueError, RecursionError) as exc:     # an integer past 4300 digits; depth
        raise RigInputError(where, f"not valid TOML: {toml_problem(exc)}") from None
    except OSError as exc:
        raise RigInputError(where, f"cannot read: {exc.strerror}") from None


def _apply(doc, overrides, prefix):
    """Apply the overrides whose key starts with prefix; returns the keys applied."""
    applied = {}
    for key, value in overrides.items():
        if key[:len(prefix)] != prefix:
            continue
        rest = key[len(prefix):]
        if not rest:
            continue
        node = doc
        for part in rest[:-1]:
            nxt = node.setdefault(part, {})
            if not isinstance(nxt, dict):
                raise RigInputError("--set", f"{'.'.join(key)}: {part} is not a table")
            node = nxt
        node[rest[-1]] = value
        applied[rest] = ".".join(key)
    return applied


def _validate(model, doc, path, applied, prefix=()):
    """Validate doc; applied: {key within doc: --set name} of the overrides in it; prefix:
    where doc sits in its file (for the message)."""
    try:
        return model.model_validate(doc)
    except ValidationError as exc:
        err = exc.errors()[0]
        loc = tuple(str(p) for p in err["loc"])
        key = ".".join(prefix + loc) or "(top level)"
        if err["type"] == "extra_forbidden":
            problem = f"unknown key {key!r}"
        elif err["type"] == "missing":
            problem = f"missing key {key!r}"
        else:
            got = repr(err.get("input"))
            problem = f"{key}: {err['msg']} (got {got if len(got) <= 60 else got[:57] + '...'})"
        source = path
        for k, name in applied.items():
            n = min(len(k), len(loc))
            if n and loc[:n] == k[:n]:
                source = f"--set {name}"
        more = len(exc.errors()) - 1
        raise RigInputError(source, problem + (f" (and {more} more)" if more else "")) from None


class RigSetup:
    """Everything a run needs, validated: the article, bench, plant, the article's table
    files, an optional scenario, the DBC codec.

    Each `--set` key lands in the file its first part names (`plant.`, `scenario.`, a table
    file's key such as `boost_curves.`; anything else is the bench file); `--set plant=FILE`
    (likewise `dbc=` and the table-file keys) names another file, relative to the working
    directory. An error caused by an override names the `--set` option, otherwise the file.
    """

    def __init__(self, bench_path, scenario_path=None, overrides=None):
        overrides = dict(overrides or {})
        self._overridden = {k: ".".join(k) for k in overrides}
        self.bench_path = Path(bench_path)
        # SHA-256 of every configuration file this setup was read from, by resolved path
        # (traceability: a test record and every log name the exact files)
        self.file_sha256 = {}
        bench_doc = _read_toml(self.bench_path, digests=self.file_sha256)
        name = bench_doc.get("article", {}).get("name") if isinstance(
            bench_doc.get("article"), dict) else None
        if ("article", "name") in overrides:
            name = overrides[("article", "name")]
        if not isinstance(name, str) or not re.fullmatch(IDENTIFIER, name):
            self.refuse(("article", "name"), "article.name: the bench file must name its test "
                        f"article (one of {', '.join(known_articles())})")
        self.article = _article(name, str(self._set_name(("article", "name")) or self.bench_path))
        own_files = ("plant", "scenario") + tuple(self.article.table_files)
        bench_over = {k: v for k, v in overrides.items() if k[0] not in own_files or len(k) == 1}
        applied = _apply(bench_doc, bench_over, ())
        self.bench = _validate(self.article.bench_model, bench_doc, self.bench_path, applied)
        base = self.bench_path.parent
        self.dbc_path = self._file_ref("dbc", base)
        self.plant_path = self._file_ref("plant", base)
        plant_doc = _read_toml(self.plant_path, self._set_name(("plant",)), self.file_sha256)
        applied = _apply(plant_doc, overrides, ("plant",))
        self.plant = _validate(self.article.plant_model, plant_doc, self.plant_path, applied)
        self.tables, self.table_paths = {}, {}
        for key, (_, model) in self.article.table_files.items():
            self.tables[key], self.table_paths[key] = self._read_tables(key, model, base, overrides)
        self.scenario = None
        self.scenario_path = None
        self.scenario_table = None
        if scenario_path is not None:
            self.scenario_path = Path(scenario_path)
            doc = _read_toml(self.scenario_path, digests=self.file_sha256)
            applied = _apply(doc, overrides, ("scenario",))
            try:
                self.scenario = _validate(self.article.scenario_model, doc, self.scenario_path,
                                          applied)
            except RigInputError:
                self._check_scenario_article(doc)      # another article's: say so
                raise
            prof = getattr(self.scenario, "profile", None)
            if getattr(prof, "kind", None) == "table":
                self.scenario_table = self._read_table()
        unknown = [".".join(k) for k in overrides if k[0] in ("scenario",) and scenario_path is None]
        if unknown:
            raise RigInputError("--set", f"{unknown[0]}: no scenario in this run")
        self.overrides = {".".join(k): v for k, v in overrides.items()}
        self._check_consistency()

    def _read_tables(self, key, model, base, overrides):
        """A table file of the article: every top-level table validated by `model`."""
        path = self._file_ref(key, base)
        doc = _read_toml(path, self._set_name((key,)), self.file_sha256)
        applied = _apply(doc, overrides, (key,))
        out = {}
        for name, table in doc.items():
            if not isinstance(table, dict):
                # a --set that replaced the table is named, not the file it was in
                source = f"--set {applied[(name,)]}" if (name,) in applied else path
                raise RigInputError(source, f"{name!r} must be a table")
            sub = {k[1:]: v for k, v in applied.items() if k[0] == name}
            out[name] = _validate(model, table, path, sub, prefix=(name,))
        return out, path

    # -- where a value came from -----------------------------------------------------
    def _set_name(self, key):
        name = self._overridden.get(key)
        return f"--set {name}" if name else None

    def _file_ref(self, key, base):
        """The path a bench file key names: relative to the bench file, or to the working
        directory when it comes from --set."""
        value = getattr(self.bench, key)
        path = Path(value) if self._set_name((key,)) else base / value
        return path.resolve()

    def _check_scenario_article(self, doc):
        """A scenario that this article's schema refuses and that was written for another
        article (it lies in that article's folder, or its tables are that article's) is
        refused as such, not by the schema's error."""
        own = set(self.article.scenario_model.model_fields)
        folder = self.scenario_path.resolve().parent
        home = folder.parent.name if folder.name == "scenarios" else None
        if home in known_articles() and home != self.article.name:
            raise RigInputError(self.scenario_path, f"this scenario is for article {home}, "
                                f"and the bench is for {self.article.name}")
        if not set(doc) <= own:
            for other in known_articles():
                if other == self.article.name:
                    continue
                try:
                    fields = set(_article(other, "scenario").scenario_model.model_fields)
                except RigInputError:
                    continue
                if set(doc) <= fields:
                    raise RigInputError(self.scenario_path, f"this scenario is for article "
                                        f"{other}, and the bench is for {self.article.name}")

    def refuse(self, keys, problem, path=None):
        """Raise for a problem involving these keys (tuples as --set spells them; bench keys
        without prefix): the --set option if one of them was overridden, else the file."""
        if keys and isinstance(keys[0], str):
            keys = (keys,)
        for k in keys:
            k = tuple(k)
            for over, name in self._overridden.items():   # the key, a table above or below it
                n = min(len(k), len(over))
                if k[:n] == over[:n]:
                    raise RigInputError(f"--set {name}", problem)
        raise RigInputError(path or self.bench_path, problem)

    # -- checks every article gets -----------------------------------------------------
    def require_below_nyquist(self, keys):
        """Each (section, key) of the bench, a frequency in Hz, below the loop's Nyquist."""
        nyquist = 0.5 * self.bench.loop.rate_hz
        for section, key in keys:
            value = getattr(getattr(self.bench, section), key)
            if value >= nyquist:
                self.refuse(((section, key), ("loop", "rate_hz")),
                            f"{section}.{key} = {value:g} Hz is not below the loop's Nyquist "
                            f"frequency {nyquist:g} Hz (loop.rate_hz = {self.bench.loop.rate_hz:g})")

    def signal_info(self, name):
        """(SI key, DBC signal name, DBC unit, SI per DBC unit, min SI, max SI) of a signal,
        or None."""
        return self._signals.get(name)

    def require_in_signal_range(self, name, value, cfg_key, what):
        """value (SI) of signal `name` must lie within its DBC range: a limit outside it
        never trips (the value saturates first); a plant value outside it is clipped."""
        info = self.signal_info(name)
        if info is None:
            return
        _, sig, unit, factor, lo, hi = info
        if not lo <= value <= hi:
            self.refuse((cfg_key, ("dbc",)),
                        f"{what} ({value / factor:g} {unit}) lies outside the DBC range "
                        f"[{lo / factor:g}|{hi / factor:g}] of signal {sig} in "
                        f"{self.dbc_path.name}")

    def _check_consistency(self):
        b = self.bench
        period = 1.0 / b.loop.rate_hz
        if 0.0 < b.log.split_every_s < 1.0:
            self.refuse(("log", "split_every_s"), f"log.split_every_s = "
                        f"{b.log.split_every_s:g} s: a file of less than a second is no log "
                        f"(0 for one file)")
        if 0 < b.log.split_bytes < 1 << 20:
            self.refuse(("log", "split_bytes"), f"log.split_bytes = {b.log.split_bytes}: a "
                        f"file smaller than the 1 MiB chunk is no log (0 for one file)")
        rate = ("loop", "rate_hz")
        substep = self.article.substep_s(self)
        n_sub = period / substep
        if abs(n_sub - round(n_sub)) > 1e-6:
            self.refuse((rate, ("plant", "simulation", "substep_s")),
                        f"loop.rate_hz: period {period} s is not a whole number of plant "
                        f"substeps ({substep} s)")
        for key in ("sensor_timeout_s", "watchdog_s"):
            value = getattr(b.limits, key)
            if value < period:
                self.refuse((("limits", key), rate),
                            f"limits.{key} = {value:g} s is shorter than one loop period "
                            f"({period:g} s): it would trip on every cycle")
        for i, chk in enumerate(b.limits.plausibility):
            if chk.frozen_s < 2 * period:
                self.refuse((("limits", "plausibility"), rate),
                            f"limits.plausibility[{i}].frozen_s = {chk.frozen_s:g} s is shorter "
                            f"than two loop periods")
        if b.realtime.spin_us * 1e-6 > 0.25 * period:
            self.refuse((("realtime", "spin_us"), rate),
                        f"realtime.spin_us = {b.realtime.spin_us:g} us is more than a quarter "
                        f"of the loop period ({1e6 * period:g} us): the loop would spin "
                        f"most of its time")
        if b.can.fd and b.can.data_bitrate < b.can.bitrate:
            self.refuse((("can", "data_bitrate"), ("can", "bitrate")),
                        "can.data_bitrate is below can.bitrate")
        if self.scenario is not None and self.scenario.duration_s < period:
            self.refuse(("scenario", "duration_s"),
                        f"duration_s = {self.scenario.duration_s:g} s is shorter than one loop "
                        f"period ({period:g} s)", self.scenario_path)
        self._check_declaration()
        try:
            self.codec = RigCodec(self.dbc_path)
            # the codec decoded the file's bytes whole: encoding them back gives those bytes
            self.file_sha256[str(self.dbc_path)] = hashlib.sha256(
                self.codec.text.encode(DBC_ENCODING)).hexdigest()
        except RigInputError as exc:
            name = self._set_name(("dbc",))
            if name:
                raise RigInputError(name, f"{exc.source}: {exc.problem}") from None
            raise
        self._signals = {info[0]: info for f in self.codec.sent_by("PLANT")
                         for info in f.signal_info()}
        self._check_dbc_against_config()
        self._check_bench_io(period)
        ev = self.scenario.bench if self.scenario is not None else None
        if ev is not None:
            if self.bench.safety_io is None:
                self.refuse(("scenario", "bench"), "bench: this bench has no safety "
                            "controller ([bench_io]) to press", self.scenario_path)
            if ev.estop_released_at_s is not None and (
                    ev.estop_at_s is None or ev.estop_released_at_s <= ev.estop_at_s):
                self.refuse(("scenario", "bench", "estop_released_at_s"),
                            "bench.estop_released_at_s: needs an earlier estop_at_s",
                            self.scenario_path)
        self.article.plant.check(self)
        self.article.controller.check(self)
        load, rows = self.codec.bus_load(b.loop.rate_hz, b.can.bitrate, b.can.fd,
                                         b.can.data_bitrate)
        self.bus_load = load
        self.bus_load_rows = rows
        self.transport_delay_s = self._transport_delay()
        if load > MAX_BUS_LOAD:
            self.refuse((rate, ("can", "bitrate"), ("dbc",)),
                        f"bus load {100 * load:.1f} % at {b.loop.rate_hz:g} Hz and "
                        f"{b.can.bitrate} bit/s exceeds {100 * MAX_BUS_LOAD:.0f} % "
                        f"(worst-case stuffing, from {self.dbc_path.name})")

    def _transport_delay(self):
        """Sensor sampling to command application on the bench (loop.transport_delay): the
        plant's frames in one burst, the loop's compute, the rig's every-cycle frames."""
        b = self.bench
        if b.loop.transport_delay == "none":
            return 0.0
        return self.codec.transport_delay_s(b.can.bitrate, b.loop.compute_s, b.can.fd,
                                            b.can.data_bitrate)

    def _check_declaration(self):
        """The article's interface in bench.toml against its modules: what the plant
        produces and takes, what the controller logs."""
        a = self.bench.article
        for i, c in enumerate(a.commands):
            if not c.min <= c.safe <= c.max:
                self.refuse(("article", "commands"),
                            f"article.commands[{i}] {c.name}: needs min <= safe <= max")
        names = a.measurements + [c.name for c in a.commands] + [d.name for d in a.derived]
        dup = sorted({n for n in names if names.count(n) > 1})
        if dup:
            self.refuse(("article",), f"article: {dup[0]} is declared twice")
        for d in a.derived:
            for n in (d.plus, d.minus):
                if n not in a.measurements:
                    self.refuse(("article", "derived"),
                                f"article.derived {d.name}: {n!r} is not a measurement")
        for name in self.bench.calibration.tare_max_std:
            if name not in a.measurements:
                self.refuse(("calibration", "tare_max_std", name),
                            f"calibration.tare_max_std.{name}: not one of the article's "
                            f"measurements")
        for name, value in self.plant.sensor_offsets.items():
            if name not in a.measurements:
                self.refuse(("plant", "sensor_offsets", name),
                            f"sensor_offsets.{name}: not one of the article's measurements",
                            self.plant_path)
            if abs(value) > 1.0e9:
                self.refuse(("plant", "sensor_offsets", name),
                            f"sensor_offsets.{name}: |{value:g}| is beyond any sensor",
                            self.plant_path)
        for name, lim in self.bench.limits.signal.items():
            if name not in a.measurements:
                self.refuse(("limits", "signal", name),
                            f"limits.signal.{name}: not one of the article's measurements")
            if lim.min is None and lim.max is None:
                self.refuse(("limits", "signal", name), f"limits.signal.{name}: needs min or max")
            if lim.min is not None and lim.max is not None and not lim.min < lim.max:
                self.refuse(("limits", "signal", name), f"limits.signal.{name}: needs min < max")
        for i, chk in enumerate(self.bench.limits.plausibility):
            for n in (chk.signal, chk.moves_with):
                if n not in a.measurements:
                    self.refuse(("limits", "plausibility"),
                                f"limits.plausibility[{i}]: {n!r} is not one of the article's "
                                f"measurements")

    def _check_dbc_against_config(self):
        b = self.bench
        a = b.article
        period = 1.0 / b.loop.rate_hz
        for f in self.codec.frames:
            # the DBC's periods are what bus tools read (CANoe's simulation, CANdb++'s bus
            # load): an every-cycle frame goes at the loop's period, any other at a whole
            # number of periods
            periods = f.cycle_time_s / period
            if f.every_cycle and abs(periods - 1.0) > 1e-9:
                self.refuse((("loop", "rate_hz"), ("dbc",)),
                            f"frame {f.name} goes every loop cycle (RigEveryCycle) but its "
                            f"GenMsgCycleTime is {1e3 * f.cycle_time_s:g} ms, and the loop's "
                            f"period at {b.loop.rate_hz:g} Hz is {1e3 * period:g} ms",
                            self.dbc_path)
            if not f.every_cycle and (periods < 1.0 - 1e-9
                                      or abs(periods - round(periods)) > 1e-6 * periods):
                self.refuse((("loop", "rate_hz"), ("dbc",)),
                            f"frame {f.name}: GenMsgCycleTime {1e3 * f.cycle_time_s:g} ms is "
                            f"not a whole number of loop periods ({1e3 * period:g} ms at "
                            f"{b.loop.rate_hz:g} Hz)", self.dbc_path)
            if f.length > 8 and not b.can.fd:
                self.refuse((("can", "fd"), ("dbc",)),
                            f"frame {f.name} has {f.length} bytes: classic CAN carries 8 "
                            f"(set can.fd = true for CAN FD)", self.dbc_path)
            if f.length not in FD_LENGTHS:
                self.refuse(("dbc",), f"frame {f.name} has {f.length} bytes: a CAN FD frame "
                            f"carries one of {', '.join(map(str, FD_LENGTHS[9:]))}",
                            self.dbc_path)
        sensor_keys = set(self._signals)
        missing = [n for n in a.measurements if n not in sensor_keys]
        if missing:
            raise RigInputError(self.dbc_path, f"no sensor signal for {missing[0]} in frames "
                                               f"sent by PLANT")
        status = self.codec.frame(STATUS_FRAME)
        extra = [k for k in status.keys if k not in STATUS_FIELDS]
        if extra:
            raise RigInputError(self.dbc_path, f"frame {STATUS_FRAME}: signal {extra[0]} is not "
                                               f"one the rig writes ({', '.join(STATUS_FIELDS)})")
        command_keys = {k for f in self.codec.sent_by("RIG") for k in f.keys}
        missing = [c.name for c in a.commands if c.name not in command_keys]
        if missing:
            raise RigInputError(self.dbc_path, f"no command signal for {missing[0]} in frames "
                                               f"sent by RIG")
        # a tool that starts the bus from the DBC (CANoe's simulation of the RIG node) sends
        # each command's GenSigStartValue: it must be the command's safe value
        for f in self.codec.sent_by("RIG"):
            infos = {info[0]: info for info in f.signal_info()}
            for c in a.commands:
                if c.name not in infos:
                    continue
                _key, signal, unit, factor, *_range = infos[c.name]
                start = f.start_values.get(c.name)
                step = next(s[5] for s in f.signals if s[0] == c.name)
                if start is None:
                    raise RigInputError(self.dbc_path, f"signal {f.name}.{signal}: no "
                                        f"GenSigStartValue (a tool starting the bus from the "
                                        f"DBC would send 0, not the safe {c.safe / factor:g} "
                                        f"{unit})")
                if abs(start - c.safe) > 0.5 * step:
                    self.refuse((("article", "commands"), ("dbc",)),
                                f"signal {f.name}.{signal}: GenSigStartValue is "
                                f"{start / factor:g} {unit}, but the command's safe value is "
                                f"{c.safe / factor:g} {unit}", self.dbc_path)
        for name, lim in b.limits.signal.items():
            for bound, value in (("min", lim.min), ("max", lim.max)):
                if value is not None:
                    self.require_in_signal_range(name, value, ("limits", "signal", name, bound),
                                                 f"limits.signal.{name}.{bound}")

    def _check_bench_io(self, period):
        """The bench's safety frame: declared in [bench_io] exactly when the DBC has a frame
        sent by BENCH; its signals one bit each; its timeout at least its interval."""
        io = self.bench.safety_io
        bench_frames = self.codec.sent_by("BENCH")
        self.bench_io_frame = None
        self.bench_io_timeout_s = None
        if io is None:
            if bench_frames:
                self.refuse(("bench_io",), f"bench_io: the DBC has the frame "
                            f"{bench_frames[0].name} of the bench's safety controller (sender "
                            f"BENCH): declare it in [bench_io]")
            return
        try:
            f = self.codec.frame(io.frame)
        except RigInputError:
            self.refuse((("bench_io", "frame"), ("dbc",)),
                        f"bench_io.frame: no frame {io.frame} in {self.dbc_path.name}")
        if f.senders != ("BENCH",):
            self.refuse((("bench_io", "frame"), ("dbc",)),
                        f"bench_io.frame: {io.frame} must be sent by BENCH alone (it is sent "
                        f"by {', '.join(f.senders) or 'nobody'})")
        if len(bench_frames) > 1:
            self.refuse(("dbc",), f"the DBC has {len(bench_frames)} frames sent by BENCH; "
                        f"the bench's safety controller sends one", self.dbc_path)
        by_key = {s[0]: s for s in f.signals}
        for key, name in [("estop", io.estop), ("enable", io.enable)] + \
                [(f"interlocks[{i}]", n) for i, n in enumerate(io.interlocks)]:
            s = by_key.get(name)
            if s is None:
                self.refuse((("bench_io", key.split("[")[0]), ("dbc",)),
                            f"bench_io.{key}: {io.frame} has no signal {name}")
            if s[2] != 1 or s[4] or s[5] != 1.0 or s[6] != 0.0:
                self.refuse((("bench_io", key.split("[")[0]), ("dbc",)),
                            f"bench_io.{key}: {io.frame}.{name} must be one unsigned bit "
                            f"(1 = closed)")
        names = [io.estop, io.enable] + list(io.interlocks)
        if len(set(names)) != len(names):
            self.refuse(("bench_io",), "bench_io: a signal is named twice")
        interval = period if f.every_cycle else f.cycle_time_s
        timeout = io.timeout_s if io.timeout_s is not None else 1.5 * interval
        if timeout < interval:
            self.refuse((("bench_io", "timeout_s"), ("loop", "rate_hz")),
                        f"bench_io.timeout_s = {timeout:g} s is shorter than the frame's "
                        f"interval ({interval:g} s): it would trip between two frames")
        self.bench_io_frame = f
        self.bench_io_timeout_s = timeout

    def _read_table(self):
        prof = self.scenario.profile
        if not prof.file:
            raise RigInputError(self.scenario_path, "profile.file: a table profile needs a CSV file")
        path = (self.scenario_path.parent / prof.file).resolve()
        if not path.is_file():
            raise RigInputError(path, "scenario table file not found (or not a regular file)")
        ts, angles = [], []
        try:
            self.file_sha256[str(path)] = hashlib.sha256(path.read_bytes()).hexdigest()
            with path.open(newline="") as fh:
                reader = csv.DictReader(fh)
                if reader.fieldnames is None or not {"time_s", "angle_deg"} <= set(reader.fieldnames):
                    raise RigInputError(path, "needs the columns time_s and angle_deg")
                for line, row in enumerate(reader, start=2):
                    try:
                        t, a = float(row["time_s"]), float(row["angle_deg"])
                    except (TypeError, ValueError):
                        raise RigInputError(path, f"line {line}: not a number") from None
                    if not (math.isfinite(t) and math.isfinite(a)):
                        raise RigInputError(path, f"line {line}: not a finite number")
                    if not (0.0 <= t <= 86400.0 and abs(a) <= MAX_WHEEL_DEG):
                        raise RigInputError(path, f"line {line}: time_s must lie in [0, 86400] "
                                                  f"and |angle_deg| <= {MAX_WHEEL_DEG:g}")
                    ts.append(t)
                    angles.append(a * DEG)
        except UnicodeDecodeError:
            raise RigInputError(path, "not a text CSV file") from None
        except csv.Error as exc:
            raise RigInputError(path, f"not a CSV table: {exc}") from None
        except OSError as exc:
            raise RigInputError(path, f"cannot read: {exc.strerror}") from None
        if len(ts) < 2 or any(b <= a for a, b in zip(ts, ts[1:])):
            raise RigInputError(path, "needs at least two rows with increasing time_s")
        return ts, angles

    # -- construction ------------------------------------------------------------------
    @property
    def period_s(self):
        return 1.0 / self.bench.loop.rate_hz

    @property
    def article_name(self):
        return self.article.name

    @property
    def measurements(self):
        return tuple(self.bench.article.measurements)

    @property
    def command_names(self):
        return tuple(c.name for c in self.bench.article.commands)

    @property
    def rig_rx_frames(self):
        """The frames the rig computer receives: the plant's (sensors) and the bench safety
        controller's, if the bench has one."""
        frames = self.codec.sent_by("PLANT")
        return frames + [self.bench_io_frame] if self.bench_io_frame is not None else frames

    @property
    def safe_commands(self):
        return tuple(float(c.safe) for c in self.bench.article.commands)

    def make_controller(self):
        ctrl = self.article.controller.make_controller(self)
        missing = missing_parts(ctrl, Controller)
        if missing:
            self.refuse(("article", "name"), f"article.name: controllers.{self.article.name}"
                        f".make_controller gives an object without {missing[0]} "
                        f"(rig.article.Controller)")
        declared = tuple(self.bench.article.internals)
        if tuple(ctrl.INTERNALS) != declared:
            self.refuse(("article", "internals"),
                        f"article.internals must list the controller's internals in its order: "
                        f"{', '.join(ctrl.INTERNALS)}")
        return ctrl

    def make_plant(self):
        plant = self.article.plant.make_plant(self)
        missing = missing_parts(plant, Plant)
        if missing:
            self.refuse(("article", "name"), f"article.name: plant_models.{self.article.name}"
                        f".make_plant gives an object without {missing[0]} "
                        f"(rig.article.Plant)")
        missing = [n for n in self.bench.article.measurements if n not in plant.SENSORS]
        if missing:
            self.refuse(("article", "measurements"), f"article.measurements: the plant does "
                        f"not produce {missing[0]} (it produces {', '.join(plant.SENSORS)})")
        unknown = [c for c in self.command_names if c not in plant.COMMANDS]
        if unknown:
            self.refuse(("article", "commands"), f"article.commands: the plant takes no "
                        f"{unknown[0]} (it takes {', '.join(plant.COMMANDS)})")
        return plant

    def documents(self):
        """The run's full configuration as text, for the log's metadata."""
        docs = {"bench.toml": self.bench.model_dump_json(),
                "plant.toml": self.plant.model_dump_json()}
        for key, (default, _) in self.article.table_files.items():
            docs[default] = "{" + ",".join(f'"{k}":{v.model_dump_json()}'
                                           for k, v in self.tables[key].items()) + "}"
        docs["overrides"] = repr(self.overrides)
        docs["dbc"] = self.codec.text
        if self.scenario:
            docs["scenario.toml"] = self.scenario.model_dump_json()
        return docs
