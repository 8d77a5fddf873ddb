"""`rig test PLAN.toml --dut SERIAL`: a test plan run against one unit, a verdict per step,
and a record that traces it.

A plan (TOML) names its article's bench and a list of steps:

    name = "boost-curve conformity"
    bench = "../bench.toml"                     # relative to the plan file
    [[steps]]
    name = "zero the torque sensor"
    kind = "tare"                               # scenario (default) | manual | tare
    signals = ["torsion_bar_torque_nm"]
    [[steps]]
    name = "boost curve, slow ramp"
    scenario = "../scenarios/ramp.toml"
    set = ["scenario.duration_s=3.0"]           # --set overrides for this step
    on_fail = "stop"                            # continue (default) | stop: the rig safe
    [[steps.measures]]
    measure = "load_pressure_at_torque_bar"     # rig/studies/measures.py
    torque_nm = 2.0
    branch = "rising"
    ref = 30.0                                  # within tol of ref; or min / max / equals
    tol = 3.0

Steps run one after the other on the bench (`BenchDaemon` on the real clock and the
bench's bus) or, with --sim, against the simulated plant in lockstep (the same daemon on a
virtual bus, its clock stepping the plant: no waiting) — the same plan, the same measures
and the same verdict logic, which is OpenHTF's: each step is an OpenHTF phase, each
measure an OpenHTF measurement with its validator, the unit's serial the test record's DUT
id. From that record the run's folder is written: a log per step, `record.json`,
`junit.xml` and a self-contained `report.html` (rig/bench/report.py).

- **scenario** step: the scenario's profile. Where a steering robot drives it
  (the article's DRIVES_PROFILE) it runs unattended; otherwise it is the operator's part:
  the step's instruction (or the scenario's) is shown and the step's clock starts when the
  operator confirms (on the simulated plant its driver does it). Confirming is the
  operator's enable request for that step.
- **manual** step: an instruction and a duration, the rig enabled; on the simulated plant
  the step's scenario (default: the article's `scenarios/at_rest.toml`) stands in for the
  operator.
- **tare** step: zero offsets at rest (rig.bench.calibration), the rig armed and never enabled;
  the new offsets are in force for every later step, written to the run's folder
  (`calibration.toml`), and in the record.

Everything is validated before a step runs (every step's configuration, scenario,
measures, limits): a bad plan is one line, exit 2, nothing run.
"""
import datetime
import re
import select
import signal
import socket
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

from pydantic import Field

from rig.config.schema import Strict
from rig.errors import RigInputError, check_text, one_line

UTC = datetime.UTC
NAME = r"^[a-z][a-z0-9_]*$"
DUT = r"^[A-Za-z0-9][A-Za-z0-9._-]{0,63}$"


class MeasureSpec(Strict):
    measure: str = Field(min_length=1)
    # the measurement's name in the record (default: the measure and its arguments)
    name: str | None = Field(None, pattern=NAME, max_length=80)
    torque_nm: float | None = Field(None, ge=-1.0e3, le=1.0e3)
    force_n: float | None = Field(None, ge=-1.0e7, le=1.0e7)
    branch: Literal["rising", "falling"] | None = None
    min: float | None = Field(None, ge=-1.0e12, le=1.0e12)
    max: float | None = Field(None, ge=-1.0e12, le=1.0e12)
    equals: str | None = Field(None, min_length=1, max_length=80)
    ref: float | None = Field(None, ge=-1.0e12, le=1.0e12)
    tol: float | None = Field(None, ge=0.0, le=1.0e12)

    @property
    def args(self):
        return {k: getattr(self, k) for k in ("torque_nm", "force_n", "branch")
                if getattr(self, k) is not None}

    @property
    def key(self):
        if self.name:
            return self.name
        parts = [self.measure]
        for k, v in self.args.items():
            parts.append(v if isinstance(v, str) else f"{v:g}{k.rsplit('_', 1)[-1]}"
                         .replace("-", "m").replace(".", "p"))
        return "_".join(parts)

    def bounds(self):
        """(lo, hi) of a numeric limit: min/max, or ref -/+ tol."""
        if self.ref is not None:
            return self.ref - self.tol, self.ref + self.tol
        return self.min, self.max

    def limit(self):
        out = {k: getattr(self, k) for k in ("min", "max", "equals", "ref", "tol")
               if getattr(self, k) is not None}
        return out

    def limit_text(self):
        if self.equals is not None:
            return f"== {self.equals!r}"
        if self.ref is not None:
            return f"{self.ref:g} ± {self.tol:g}"
        lo, hi = self.min, self.max
        if lo is not None and hi is not None:
            return f"in [{lo:g}, {hi:g}]"
        return f"<= {hi:g}" if hi is not None else f">= {lo:g}"


class StepSpec(Strict):
    name: str = Field(min_length=1, max_length=80)
    kind: Literal["scenario", "manual", "tare"] = "scenario"
    scenario: str | None = Field(None, min_length=1)
    set: list[str] = Field(default_factory=list)
    instruction: str | None = Field(None, min_length=1, max_length=500)
    duration_s: float | None = Field(None, gt=0.0, le=86400.0)      # manual steps
    signals: list[str] = Field(default_factory=list)                     # tare steps
    seconds: float = Field(2.0, ge=0.05, le=600.0)                       # tare: sampling
    settle_s: float = Field(1.0, ge=0.0, le=600.0)                       # tare: settling
    on_fail: Literal["continue", "stop"] = "continue"
    measures: list[MeasureSpec] = Field(default_factory=list)
    # the report's figure of the step: TOPIC.FIELD signals as `rig inspect --plot` takes
    # them (default: the article's derived signals, its first two measurements, its first
    # command)
    plot: list[str] = Field(default_factory=list, max_length=8)


class PlanFile(Strict):
    name: str = Field(min_length=1, max_length=80)
    description: str = Field("", max_length=2000)
    bench: str = Field(min_length=1)
    # a step whose loop skipped more of its deadlines than this, or lost a frame, tested
    # nothing it can vouch for: ERROR (invalid test). 0.1 %: a second's worth in a quarter
    # of an hour at 1 kHz, far above what a loop that keeps time skips (none, here), far
    # below a loop starved by its machine
    max_skipped_percent: float = Field(0.1, ge=0.0, le=100.0)
    # frames a step may lose (counter jumps, timeouts of the sensor or safety frames) and
    # still vouch for its measures: none on a bench whose bus does not lose frames
    max_lost_frames: int = Field(0, ge=0, le=1_000_000)
    steps: list[StepSpec] = Field(min_length=1, max_length=200)


@dataclass
class PlannedStep:
    index: int
    spec: StepSpec
    setup: object                 # rig.config.RigSetup of the step (validated)
    duration_s: float             # the step's run time (settle + sampling for a tare)
    instruction: str | None    # shown to the operator before it runs (None: unattended)
    slug: str
    # the step's changes of the shipped bench's safety settings (rig.config.deviation), as
    # (key, shipped, effective, "tightened" | "loosened")
    safety_changes: list = field(default_factory=list)


@dataclass
class Plan:
    path: Path
    file: PlanFile
    steps: list
    sha256: str
    sim: bool
    overrides: list = field(default_factory=list)    # the run's --set, as given
    deviation: str | None = None                  # --deviation: why a limit is loosened


def _slug(text):
    return re.sub(r"[^a-z0-9]+", "-", text.lower()).strip("-")[:40] or "step"


def _check_measure(path, where, m, setup):
    from rig.studies.measures import measures_of
    measures = measures_of(setup.article)
    if m.measure not in measures:
        raise RigInputError(path, f"{where}.measure: {m.measure!r} is not one of "
                                  f"{', '.join(sorted(measures))} (article "
                                  f"{setup.article_name}'s)")
    spec = measures[m.measure]
    given, wanted = set(m.args), set(spec.params)
    if given - wanted:
        raise RigInputError(path, f"{where}: {m.measure} takes no {sorted(given - wanted)[0]}"
                                  + (f" (its arguments: {', '.join(spec.params)})"
                                     if spec.params else ""))
    if wanted - given:
        raise RigInputError(path, f"{where}: {m.measure} needs {sorted(wanted - given)[0]}")
    if not spec.bench:
        raise RigInputError(path, f"{where}: {m.measure} needs the simulated plant's truth, "
                                  f"which no bench log has: a plan runs on the bench too")
    kinds = [m.equals is not None, m.min is not None or m.max is not None,
             m.ref is not None or m.tol is not None]
    if sum(kinds) != 1:
        raise RigInputError(path, f"{where}: needs one limit: min and/or max, equals, or "
                                  f"ref with tol")
    if (m.ref is None) != (m.tol is None):
        raise RigInputError(path, f"{where}: ref and tol go together")
    if m.equals is not None and spec.numeric:
        raise RigInputError(path, f"{where}: {m.measure} is a number: give min/max or ref/tol")
    if m.equals is None and not spec.numeric:
        raise RigInputError(path, f"{where}: {m.measure} is a word: give equals")
    if m.min is not None and m.max is not None and m.min > m.max:
        raise RigInputError(path, f"{where}: min {m.min:g} is above max {m.max:g}")


def load_plan(path, sim, overrides=(), deviation=None):
    """The plan at path, validated with every step's configuration (the bench's overrides
    `overrides` applied to each), or RigInputError: nothing runs on a bad plan. A step
    (its `set`, or `overrides`) that loosens a safety setting of the shipped bench is
    refused unless `deviation` gives the reason (rig.config.deviation)."""
    from rig.config import RigSetup, parse_overrides
    from rig.config.deviation import change_text, loosened, safety_changes
    from rig.config.files import read_toml, validate
    if deviation is not None:
        check_text(deviation, "--deviation", 500, "the reason, 1 to 500 printable "
                                                  "characters, not blank")
    path = Path(path)
    digests = {}
    doc = read_toml(path, digests=digests)
    plan = validate(PlanFile, doc, path, {})
    base = path.parent
    bench = (base / plan.bench).resolve()
    if not bench.is_file():
        raise RigInputError(path, f"bench: {bench} not found")
    shipped_setup = RigSetup(bench, None, {})            # the bench as its file says
    shipped = shipped_setup.bench
    over_keys = {o.split("=", 1)[0].strip() for o in overrides}
    names = set()
    steps = []
    for i, s in enumerate(plan.steps):
        where = f"steps[{i}] ({s.name})"
        if s.name in names:
            raise RigInputError(path, f"{where}: two steps have this name")
        names.add(s.name)
        scenario = (base / s.scenario).resolve() if s.scenario else None
        if s.kind == "scenario" and scenario is None:
            raise RigInputError(path, f"{where}: a scenario step needs its scenario")
        if s.kind == "manual":
            if s.instruction is None or s.duration_s is None:
                raise RigInputError(path, f"{where}: a manual step needs its instruction and "
                                          f"duration_s")
            if scenario is None:
                scenario = (bench.parent / "scenarios" / "at_rest.toml").resolve()
        if s.kind == "tare":
            if not s.signals:
                raise RigInputError(path, f"{where}: a tare step needs the signals to zero")
            if s.measures:
                raise RigInputError(path, f"{where}: a tare step's outcome is its offsets: no "
                                          f"measures")
            if scenario is None:
                scenario = (bench.parent / "scenarios" / "at_rest.toml").resolve()
        elif s.signals:
            raise RigInputError(path, f"{where}: signals are for a tare step")
        if s.kind != "manual" and s.duration_s is not None:
            raise RigInputError(path, f"{where}: duration_s is for a manual step (a scenario "
                                      f"step runs its scenario's; set scenario.duration_s)")
        if scenario is not None and not scenario.is_file():
            raise RigInputError(path, f"{where}: scenario {scenario} not found")
        sets = list(s.set)
        if s.kind == "manual":
            sets.append(f"scenario.duration_s={s.duration_s!r}")
        try:
            setup = RigSetup(bench, scenario, parse_overrides(list(overrides) + sets))
        except RigInputError as exc:
            raise RigInputError(path, f"{where}: {exc}") from None
        changes = safety_changes(shipped, setup.bench, (shipped_setup.bench_io_timeout_s,
                                                        setup.bench_io_timeout_s))
        loose = loosened(changes)
        if loose and deviation is None:
            key = loose[0][0]
            by_set = next((k for k in over_keys if key == k or key.startswith(k + ".")
                           or k.startswith(key + ".")), None)
            source = f"--set {by_set}" if by_set else path
            raise RigInputError(source, f"{where}: {change_text(loose[0])}: loosening a "
                                        f"safety setting is a deviation (run with "
                                        f"--deviation \"REASON\", which the record and the "
                                        f"report show)")
        keys = set()
        for j, m in enumerate(s.measures):
            mwhere = f"{where}.measures[{j}]"
            _check_measure(path, mwhere, m, setup)
            if m.key in keys:
                raise RigInputError(path, f"{mwhere}: two measures are named {m.key} (give "
                                          f"one a name)")
            keys.add(m.key)
        for spec in s.plot:
            problem = _plot_problem(spec, setup)
            if problem:
                raise RigInputError(path, f"{where}.plot: {spec!r}: {problem}")
        for name in s.signals:
            if name not in setup.measurements:
                raise RigInputError(path, f"{where}: {name} is not one of the article's "
                                          f"measurements ({', '.join(setup.measurements)})")
            if name not in setup.bench.calibration.tare_max_std:
                raise RigInputError(path, f"{where}: {name} has no tare bound "
                                          f"(calibration.tare_max_std in {bench.name})")
        if s.kind == "tare":
            duration = s.settle_s + s.seconds
            instruction = s.instruction or (f"Let go of the steering wheel and keep the unit "
                                            f"at rest for {duration:g} s (tare of "
                                            f"{', '.join(s.signals)})")
        else:
            duration = setup.scenario.duration_s
            instruction = s.instruction or (None if s.kind == "scenario" and
                                            setup.article.robot_driven else
                                            setup.scenario.instruction or
                                            f"Drive scenario {setup.scenario.name} by hand for "
                                            f"{duration:g} s")
        steps.append(PlannedStep(i, s, setup, duration, instruction,
                                 f"{i + 1:02d}-{_slug(s.name)}", changes))
    articles = {st.setup.article_name for st in steps}
    if len(articles) != 1:
        raise RigInputError(path, "the steps are of more than one article")
    if deviation is not None and not any(loosened(st.safety_changes) for st in steps):
        raise RigInputError("--deviation", "the run loosens no safety setting: there is no "
                                           "deviation to record")
    return Plan(path, plan, steps, next(iter(digests.values())), sim, list(overrides),
                deviation)


def _plot_problem(spec, setup):
    """Why a plot signal (TOPIC.FIELD, as `rig inspect --plot` takes it) is none of the
    bench log's, or None. A bench log has no /plant/truth."""
    from rig.logs import channels as ch
    from rig.logs.fields import resolve_field
    if "." not in spec:
        return "not TOPIC.FIELD (e.g. sensors.load_pressure_bar)"
    topic, name = spec.rsplit(".", 1)
    by_topic = {c.topic: c for c in ch.channels_for(setup)}
    c = next((by_topic[t] for t in (topic, f"/{topic}", f"/rig/{topic}") if t in by_topic),
             None)
    if c is None or c.item_fields:
        return f"no numeric topic {topic!r} in a bench log (sensors, commands, controller, " \
               f"loop_timing)"
    if resolve_field(c.fields, name) is None:
        return f"{c.topic} has no field {name!r}"
    return None


# -- the operator ---------------------------------------------------------------------------
class ConsoleOperator:
    """The operator at the bench's terminal: an instruction is shown, Enter confirms (the
    step's clock starts then), `a` aborts the plan, as does the end of the input or a stop
    signal while it waits."""

    def __init__(self, stop, stdin=None, out=None):
        self.stop = stop
        self.stdin = stdin or sys.stdin
        self.out = out or sys.stdout

    def confirm(self, step, instruction):
        self.out.write(f"  operator: {one_line(instruction)}\n  press Enter to start the step "
                       f"(its clock starts then), or a + Enter to abort the plan\n")
        self.out.flush()
        while not self.stop.is_set():
            try:
                ready, _, _ = select.select([self.stdin], [], [], 0.2)
            except (OSError, ValueError):
                return False
            if not ready:
                continue
            line = self.stdin.readline()
            if line == "":
                self.out.write("  no operator at the console (end of input): aborted\n")
                return False
            return line.strip().lower() not in ("a", "abort")
        return False


class SimulatedOperator:
    """--sim: the simulated plant's driver does the operator's part; nothing waits."""

    def __init__(self, out=None):
        self.out = out or sys.stdout

    def confirm(self, step, instruction):
        self.out.write(f"  operator (the simulated driver): {one_line(instruction)}\n")
        return True


# -- running a step -------------------------------------------------------------------------
_channels = iter(range(10 ** 9))


@dataclass
class StepRun:
    log: Path | None = None
    start_utc: str = ""
    end_utc: str = ""
    final_state: str = ""
    fault_count: int = 0
    ended_on: str = ""
    aborted: bool = False
    values: dict = field(default_factory=dict)
    reasons: dict = field(default_factory=dict)
    offsets: dict = field(default_factory=dict)
    error: str = ""
    read: object = field(default=None, repr=False)     # the log as read for the measures
    loop: dict | None = None                        # loop_health() of its run


# faults that mean a frame the step needed did not arrive: a step with any of them tested
# the unit on data it did not have
LOST_FRAME_FAULTS = ("counter_jump", "sensor_timeout", "bench_io_lost")


def loop_health(summary):
    """A step's loop figures, from its run's summary (rig.bench.daemon.RunSummary): cycles,
    skipped deadlines (count and percent of the deadlines there were), lateness and compute
    p99 (s), faults by kind and `lost_frames`: the faults that say frames were lost (a
    counter jump over several frames is one)."""
    deadlines = summary.cycles + summary.overruns
    L, C = summary.lateness, summary.compute
    faults = dict(summary.faults_by_kind)
    return {"cycles": summary.cycles, "skipped": summary.overruns,
            "skipped_percent": 100.0 * summary.overruns / deadlines if deadlines else 0.0,
            "lateness_p99_s": L.percentile(99) if L.n else None,
            "compute_p99_s": C.percentile(99) if C.n else None,
            "faults_by_kind": faults,
            "lost_frames": sum(faults.get(k, 0) for k in LOST_FRAME_FAULTS)}


def invalid_loop(health, max_skipped_percent, max_lost_frames=0):
    """Why a step's loop makes it an invalid test (ERROR), or "": more deadlines skipped
    or frames lost than the plan allows."""
    if health is None:
        return ""
    why = []
    if health["skipped_percent"] > max_skipped_percent:
        why.append(f"the loop skipped {health['skipped']} of "
                   f"{health['cycles'] + health['skipped']} deadlines "
                   f"({health['skipped_percent']:.3g} %, the plan allows "
                   f"{max_skipped_percent:g} %)")
    if health["lost_frames"] > max_lost_frames:
        kinds = ", ".join(f"{k} {health['faults_by_kind'][k]}" for k in LOST_FRAME_FAULTS
                          if health["faults_by_kind"].get(k))
        why.append(f"{health['lost_frames']} frames lost ({kinds}"
                   + (f"; the plan allows {max_lost_frames}" if max_lost_frames else "")
                   + ")")
    return "invalid test: " + "; ".join(why) if why else ""


def _now_utc():
    return datetime.datetime.now(UTC).isoformat(timespec="milliseconds")


class PlanRunner:
    """Runs a validated Plan; see the module docstring (the bench's --interface/--channel
    overrides are already in the steps' setups). realtime: apply [realtime] (the bench)."""

    def __init__(self, plan, out_dir, dut, operator_name, station, stop, operator,
                 calibration=None, realtime=False, progress=None, control_dir=None,
                 sim_clock=None):
        self.plan = plan
        # --sim: the clock the daemon and the simulated plant share, made per step as
        # sim_clock(plant runner, period s) (rig.sim.plant_runner.LockstepClock by default)
        self.sim_clock = sim_clock
        self.out = Path(out_dir)
        self.dut, self.operator_name, self.station = dut, operator_name, station
        self.stop = stop
        self.operator = operator
        self.calibration = calibration
        self.calibration_start = calibration
        self.realtime = realtime
        self.progress = progress or (lambda line: None)
        self.control_dir = control_dir
        self.runs = {}
        self.aborted = False
        self.start_utc = self.end_utc = ""

    @property
    def unit(self):
        return {"dut": self.dut, "operator": self.operator_name, "station": self.station}

    def _daemon(self, st, log_path, sampler=None, enable=True):
        """The step's BenchDaemon: on the bench's bus and clock, or (--sim) against the
        simulated plant on a virtual bus in lockstep."""
        from rig.bench.daemon import BenchDaemon
        from rig.canbus.canio import open_bus
        setup = st.setup
        # the step's log says what it ran with beside the record: its plan and step, the
        # run's --set and the step's set, the deviation (rig inspect shows them)
        notes = {"plan": self.plan.file.name, "step": st.spec.name,
                 "set": " ".join(list(self.plan.overrides) + list(st.spec.set)) or "none",
                 "deviation": self.plan.deviation or "none"}
        kw = dict(duration_s=st.duration_s, install_signals=False, stop=self.stop,
                  auto_enable=enable, calibration=self.calibration, sampler=sampler,
                  unit=self.unit, notes=notes)
        if not self.plan.sim:
            # on the bench a step runs for as long as its profile (hours, for a durability
            # test): the daemon's status line shows where it is
            from rig.bench.operator import StatusConsole
            return BenchDaemon(setup, log_path, realtime=self.realtime,
                               control_dir=self.control_dir, console=StatusConsole(),
                               **kw), (lambda: None)
        import can

        from rig.sim.plant_runner import LockstepClock, PlantRunner
        channel = f"rig-test-{next(_channels)}"
        plant_bus = can.Bus(interface="virtual", channel=channel, preserve_timestamps=True)
        runner = PlantRunner(setup, plant_bus)
        clock = (self.sim_clock or LockstepClock)(runner, setup.period_s)
        runner.node.publish(0.0)
        sensor_ids = {f.frame_id for f in setup.rig_rx_frames}
        can_cfg = setup.bench.can.model_copy(update={"interface": "virtual",
                                                     "channel": channel})
        daemon = BenchDaemon(setup, log_path, clock=clock, realtime=False,
                             bus_factory=lambda: open_bus(can_cfg, sensor_ids), **kw)
        return daemon, plant_bus.shutdown

    def run_step(self, st):
        """One step: the operator's confirmation where one is needed, the run, the measures.
        Returns a StepRun (never raises for what the rig reports: an error is its reason)."""
        from rig.bench.calibration import (
            RestSampler,
            read_calibration,
            sensor_spans,
            tare_offsets,
            write_calibration,
        )
        from rig.logs.reader import read_log
        from rig.studies.measures import measure
        run = StepRun()
        self.runs[st.index] = run
        s = st.spec
        if st.instruction is not None and not self.operator.confirm(s.name, st.instruction):
            run.aborted = True
            return run
        if self.stop.is_set():
            run.aborted = True
            return run
        log_path = self.out / f"{st.slug}.mcap"
        sampler = RestSampler(s.signals, s.settle_s) if s.kind == "tare" else None
        daemon, close = self._daemon(st, log_path, sampler, enable=s.kind != "tare")
        run.start_utc = _now_utc()
        t0 = time.monotonic()
        self.progress(f"step {st.index + 1}/{len(self.plan.steps)} {s.name}: {s.kind}, "
                      f"{st.duration_s:g} s")
        try:
            summary = daemon.run()
        finally:
            close()
        run.end_utc = _now_utc()
        run.log = log_path
        run.final_state, run.fault_count = summary.state_at_end, summary.fault_count
        run.loop = loop_health(summary)
        run.ended_on = summary.ended_on
        if daemon.log_error:
            run.error = f"the log could not be written ({daemon.log_error})"
            return run
        if summary.stopped:
            run.aborted = True
            return run
        if s.kind == "tare":
            if summary.ended_on or not summary.armed:
                run.error = f"the rig did not stay armed during the tare ({summary.verdict()})"
                return run
            try:
                offsets = tare_offsets(sampler.samples, st.setup.bench.calibration.tare_max_std)
            except RigInputError as exc:
                run.error = exc.problem
                return run
            path = self.out / "calibration.toml"
            from rig.bench.calibration import Calibration
            write_calibration(path, self.calibration or Calibration(), offsets,
                              self.operator_name, 1.0)
            self.calibration = read_calibration(path, sensor_spans(st.setup))
            run.offsets = offsets
        log = run.read = read_log(log_path)
        # the measures see the state the step ended in, before the rig was put safe
        result = StepResult(run.final_state, run.fault_count)
        for m in s.measures:
            run.values[m.key], reason = measure(m.measure, log, result, st.setup, **m.args)
            if reason is not None:
                run.reasons[m.key] = reason
        self.progress(f"step {st.index + 1}/{len(self.plan.steps)} {s.name}: done in "
                      f"{time.monotonic() - t0:.1f} s")
        return run

    # -- OpenHTF ------------------------------------------------------------------------
    def _phase(self, htf, st):
        s = st.spec
        measurements = []
        for m in s.measures:
            meas = htf.Measurement(m.key).doc(m.measure)
            if m.equals is not None:
                meas = meas.equals(m.equals)
            else:
                lo, hi = m.bounds()
                meas = meas.in_range(minimum=lo, maximum=hi)
            measurements.append(meas)

        def phase(test):
            run = self.run_step(st)
            if run.aborted or self.stop.is_set():
                self.aborted = True
                return htf.PhaseResult.STOP
            if run.error:
                raise StepError(run.error)
            for key, value in run.values.items():
                if value is not None:
                    test.measurements[key] = value
            return htf.PhaseResult.CONTINUE

        phase.__name__ = f"step_{st.index + 1:02d}"
        phase = htf.measures(*measurements)(phase) if measurements else phase
        return htf.PhaseOptions(name=s.name, stop_on_measurement_fail=s.on_fail == "stop")(
            phase)

    def run(self):
        """Every step in order; returns the record (a strict-JSON dict)."""
        htf = openhtf()
        records = []
        test = htf.Test(*[self._phase(htf, st) for st in self.plan.steps],
                        test_name=self.plan.file.name,
                        test_description=self.plan.file.description)
        test.add_output_callbacks(records.append)
        from openhtf.util import configuration
        configuration.CONF.load(station_id=self.station)
        self.start_utc = _now_utc()
        test.execute(test_start=lambda: self.dut)
        self.end_utc = _now_utc()
        return self.record(records[0])

    def record(self, tr):
        from rig.provenance import provenance
        from rig.strict_json import clean
        by_name = {p.name: p for p in tr.phases}
        steps = []
        configs = {}
        for st in self.plan.steps:
            s = st.spec
            run = self.runs.get(st.index)
            phase = by_name.get(s.name)
            configs.update(provenance(st.setup)["config_sha256"])
            row = {"name": s.name, "kind": s.kind, "log": None, "start_utc": None,
                   "end_utc": None, "final_state": None, "fault_count": None,
                   "ended_on": None, "instruction": st.instruction, "set": list(s.set),
                   "safety_changes": [{"key": k, "shipped": a, "effective": b, "how": how}
                                      for k, a, b, how in st.safety_changes],
                   "config_effective_sha256": effective_sha256(st.setup),
                   "scenario": st.setup.scenario.name if st.setup.scenario else None,
                   "measures": [], "outcome": "not run", "reason": ""}
            if run is not None:
                row.update(log=run.log.name if run.log else None, start_utc=run.start_utc or None,
                           end_utc=run.end_utc or None, final_state=run.final_state or None,
                           fault_count=run.fault_count if run.log else None,
                           ended_on=run.ended_on or None)
                if run.offsets:
                    row["tare_offsets"] = run.offsets
                row["loop"] = run.loop
            for m in s.measures:
                item = {"name": m.key, "measure": m.measure, "args": m.args, "limit": m.limit(),
                        "limit_text": m.limit_text(), "value": None, "reason": None,
                        "outcome": "not run"}
                if run is not None and m.key in run.values:
                    item["value"] = run.values[m.key]
                    item["reason"] = run.reasons.get(m.key)
                    pm = phase.measurements.get(m.key) if phase is not None else None
                    item["outcome"] = MEASURE_OUTCOMES[pm.outcome.name] if pm is not None \
                        else "not run"
                    if item["outcome"] == "error" and not item["reason"]:
                        item["reason"] = "the measure gave no value"
                row["measures"].append(item)
            if phase is not None and run is not None:
                # the step's outcome from its measurements' (OpenHTF's validators); an
                # exception in the phase (OpenHTF's ERROR) is the step's error, and so is a
                # measure that could not be computed (the step tested nothing of it)
                failed = [f"{i['name']} = {_value_text(i)} outside {i['limit_text']}"
                          for i in row["measures"] if i["outcome"] == "fail"]
                unmeasured = [f"{i['name']}: {i['reason']}" for i in row["measures"]
                              if i["outcome"] == "error"]
                invalid = invalid_loop(run.loop, self.plan.file.max_skipped_percent,
                                       self.plan.file.max_lost_frames)
                if run.aborted:
                    row["outcome"] = "aborted"
                elif invalid:
                    row["outcome"], row["reason"] = "error", "; ".join([invalid] + failed)
                elif run.error or phase.outcome.name == "ERROR" and not run.log:
                    row["outcome"], row["reason"] = "error", run.error or _error_text(tr)
                elif phase.outcome.name == "ERROR" and not failed and not unmeasured:
                    row["outcome"], row["reason"] = "error", _error_text(tr)
                elif unmeasured:
                    row["outcome"], row["reason"] = "error", "; ".join(unmeasured + failed)
                else:
                    row["outcome"] = "fail" if failed else "pass"
                    row["reason"] = "; ".join(failed)
            steps.append(row)
        if self.aborted:
            verdict = "aborted"
        elif any(r["outcome"] == "error" for r in steps):
            verdict = "error"
        elif any(r["outcome"] == "fail" for r in steps):
            verdict = "fail"
        else:
            verdict = {"PASS": "pass", "FAIL": "fail"}.get(tr.outcome.name, "error")
        prov = provenance(self.plan.steps[0].setup, **self.unit)
        from importlib.metadata import version
        rec = {"record": "ehps-rig bench test", "plan": {"name": self.plan.file.name,
                                                       "description": self.plan.file.description,
                                                       "file": str(self.plan.path),
                                                       "sha256": self.plan.sha256},
               "mode": "sim" if self.plan.sim else "bench",
               "article": self.plan.steps[0].setup.article_name,
               "dut": self.dut, "operator": self.operator_name, "station": self.station,
               "start_utc": self.start_utc, "end_utc": self.end_utc,
               "software": {"commit": prov["commit"], "dirty": prov["dirty"],
                            "ehps_rig": _version("ehps-rig"), "openhtf": version("openhtf")},
               "config_sha256": dict(sorted(configs.items())),
               "overrides": list(self.plan.overrides),
               "bench_io_waiver": self.plan.steps[0].setup.bench.safety_io_waiver,
               "deviation": None if self.plan.deviation is None else {
                   "reason": self.plan.deviation,
                   "loosened": [{"step": st.spec.name, "key": k, "shipped": a,
                                 "effective": b} for st in self.plan.steps
                                for k, a, b, how in st.safety_changes if how == "loosened"]},
               "calibration": {"at_start": _cal(self.calibration_start),
                               "at_end": _cal(self.calibration)},
               "openhtf": {"outcome": tr.outcome.name, "dut_id": tr.dut_id,
                           "station_id": tr.station_id,
                           "start_time_millis": tr.start_time_millis,
                           "end_time_millis": tr.end_time_millis},
               "steps": steps, "verdict": verdict}
        return clean(rec)


# OpenHTF's measurement outcomes in the record's words: a measure that was not set (its
# value could not be computed: the record says why) or partly set is an error, a skipped
# one was not run. Every outcome the engine has is here (tests/test_bench_test.py).
MEASURE_OUTCOMES = {"PASS": "pass", "FAIL": "fail", "UNSET": "error",
                    "PARTIALLY_SET": "error", "SKIPPED": "not run"}
# every outcome a step, a measure or a verdict can have in a record
OUTCOMES = ("pass", "fail", "error", "aborted", "not run")


@dataclass(frozen=True)
class StepResult:
    """What a measure reads of a step's run besides its log (as of a replay's result)."""
    final_state: str
    fault_count: int


class StepError(Exception):
    """A step that could not give its measures (the log, the tare, the rig): the phase's
    error, its text the record's reason."""


def _error_text(tr):
    for d in getattr(tr, "outcome_details", []) or []:
        return str(getattr(d, "description", d))
    return "error"


def _value_text(item):
    v = item["value"]
    if v is None:
        return f"none ({item['reason']})" if item.get("reason") else "none"
    return f"{v:.4g}" if isinstance(v, float) else repr(v)


def _cal(cal):
    return cal.record() if cal is not None and cal.entries else None


def _version(dist):
    from importlib.metadata import PackageNotFoundError, version
    try:
        return version(dist)
    except PackageNotFoundError:
        return "not installed"


def openhtf():
    """OpenHTF, imported quietly: no banner on stdout, and the SIGINT handler it installs
    when imported replaced by whatever was there (the rig's own stop)."""
    previous = signal.getsignal(signal.SIGINT)
    import logging

    import openhtf as htf
    from openhtf.util import console_output
    signal.signal(signal.SIGINT, previous)
    console_output.CLI_QUIET = True
    logging.getLogger("openhtf").setLevel(logging.ERROR)
    return htf


def check_identity(dut, operator, station):
    """The unit's serial (a folder name: letters, digits, . _ -), operator and station
    (printable, at most 64 characters)."""
    if not isinstance(dut, str) or not re.fullmatch(DUT, dut):
        raise RigInputError("--dut", f"{dut!r}: a serial number of letters, digits, '.', "
                                     f"'_' or '-', at most 64 characters")
    for opt, v in (("--operator", operator), ("--station", station)):
        check_text(v, opt, 64, "1 to 64 printable characters", blank_ok=True)


def default_station():
    return socket.gethostname() or "station"


def out_folder(out, plan, dut):
    """The run's folder: given (empty or new), or runs/test-PLAN-DUT-UTCSTAMP."""
    if out is None:
        stamp = datetime.datetime.now(UTC).strftime("%Y%m%dT%H%M%SZ")
        out = Path("runs") / f"test-{_slug(plan.file.name)}-{dut}-{stamp}"
    out = Path(out)
    if out.exists():
        if not out.is_dir():
            raise RigInputError("--out", f"{out} exists and is not a folder")
        if any(out.iterdir()):
            raise RigInputError("--out", f"{out} is not empty: a test run's folder is its own "
                                         f"(nothing in it is replaced)")
    else:
        try:
            out.mkdir(parents=True)
        except OSError as exc:
            raise RigInputError("--out", f"{out}: cannot create: {exc.strerror}") from None
    return out


def plot_specs(st):
    if st.spec.plot:
        return list(st.spec.plot)
    a = st.setup.bench.article
    return ([f"sensors.{d.name}" for d in a.derived] + [f"sensors.{m}" for m in
                                                         a.measurements[:2]]
            + [f"commands.{st.setup.command_names[0]}"])


def write_outputs(plan, record, out, runs=None):
    """record.json, junit.xml and report.html in the run's folder, each complete or not
    at all. runs: the PlanRunner's {step index: StepRun}, whose logs are read already."""
    from rig.bench.report import junit, report_html, step_plot
    from rig.logs.reader import read_log
    from rig.outputs import write_text_output
    from rig.strict_json import dumps
    write_text_output(out / "record.json", "--out",
                      lambda fh: fh.write(dumps(record, indent=2) + "\n"))
    write_text_output(out / "junit.xml", "--out", lambda fh: fh.write(junit(record)))
    plots = {}
    for st, row in zip(plan.steps, record["steps"]):
        if row["log"]:
            log = getattr((runs or {}).get(st.index), "read", None)
            try:
                log = log or read_log(out / row["log"])
            except RigInputError:
                continue           # an unreadable log has no figure; its step says why
            plots[row["name"]] = step_plot(log, plot_specs(st), f"{st.index + 1}. "
                                                                f"{row['name']}")
    write_text_output(out / "report.html", "--out",
                      lambda fh: fh.write(report_html(record, plots)))


EXIT_STATUS = {"pass": 0, "fail": 1, "error": 3, "aborted": 3}


def verdict_text(record):
    """The verdict as people read it: PASS, FAIL, ERROR, ABORTED, and "PASS with deviation"
    (or FAIL ...) where the run loosened a safety setting with a reason."""
    text = record["verdict"].upper()
    return f"{text} with deviation" if record.get("deviation") else text


def effective_sha256(setup):
    """SHA-256 of the configuration a step ran with, after every override: its documents
    (rig.config.RigSetup.documents: bench, plant, tables, scenario, DBC) as canonical
    JSON. Two runs with the same hash ran the same configuration, whatever files and
    --set made it."""
    import hashlib
    import json
    docs = {k: v for k, v in setup.documents().items() if k != "overrides"}
    return hashlib.sha256(json.dumps(docs, sort_keys=True).encode()).hexdigest()


def exit_status(verdict):
    """0 pass, 1 fail (a unit out of its limits), 3 error or aborted (an invalid test, a
    step that could not run, a plan stopped: the rig left safe, the unit not judged); bad
    input is 2, before anything runs."""
    return EXIT_STATUS[verdict]
