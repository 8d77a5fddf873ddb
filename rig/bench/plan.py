"""A test plan: its file's schema, and the plan as it will run, every step's configuration,
scenario, measures and limits validated before anything runs (load_plan); the unit's and
operator's identity.
"""
import datetime
import re
import socket
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

from pydantic import Field

from rig.config.schema import Strict
from rig.errors import RigInputError, check_text

UTC = datetime.UTC


def now_utc():
    """The wall clock's UTC time, to the millisecond, as a record states it."""
    return datetime.datetime.now(UTC).isoformat(timespec="milliseconds")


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
        from rig.studies.measures import limit_bounds
        return limit_bounds(self.limit())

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


def plot_specs(st):
    if st.spec.plot:
        return list(st.spec.plot)
    a = st.setup.bench.article
    return ([f"sensors.{d.name}" for d in a.derived] + [f"sensors.{m}" for m in
                                                         a.measurements[:2]]
            + [f"commands.{st.setup.command_names[0]}"])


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


def effective_sha256(setup):
    """SHA-256 of the configuration a step ran with, after every override: its documents
    (rig.config.RigSetup.documents: bench, plant, tables, scenario, DBC) as canonical
    JSON. Two runs with the same hash ran the same configuration, whatever files and
    --set made it."""
    import hashlib
    import json
    docs = {k: v for k, v in setup.documents().items() if k != "overrides"}
    return hashlib.sha256(json.dumps(docs, sort_keys=True).encode()).hexdigest()
