"""A run's record as the results store takes it: record.json read as hostile input (strict
types, finite numbers, the record's own sense across its fields) and its folder's files
checked against the hashes the record gives, then turned into the store's rows.

A record is refused, never half taken: a field of the wrong type, a verdict its steps do
not give, a measure's outcome its value and limit do not give, a file the record names that
is missing or not what it was when the run ended.
"""
import datetime
import hashlib
import json
import uuid
from pathlib import Path, PurePosixPath
from typing import Annotated, Literal

from pydantic import BaseModel, ConfigDict, Field

from rig.errors import RigInputError, check_text

RECORD_TAG = "ehps-rig bench test"
OUTCOMES = ("pass", "fail", "error", "aborted", "not run")
Outcome = Literal["pass", "fail", "error", "aborted", "not run"]
HEX64 = r"^[0-9a-f]{64}$"
# the files a run writes after its record, hashed when the run is imported
AFTER_RECORD = ("junit.xml", "report.html")


# the record's texts, of at most so many characters. They hold what the rig takes (a
# plan's names may hold any character; the console and junit.xml escape them); pydantic
# refuses what is no Unicode text (a lone surrogate), and a NUL, which PostgreSQL cannot
# hold, is stored as U+FFFD (run_rows)
Word16 = Annotated[str, Field(max_length=16)]
Word16_1 = Annotated[str, Field(min_length=1, max_length=16)]
Version32 = Annotated[str, Field(min_length=1, max_length=32)]
Kind64 = Annotated[str, Field(min_length=1, max_length=64)]
Text80 = Annotated[str, Field(max_length=80)]
Name80 = Annotated[str, Field(min_length=1, max_length=80)]
Text120 = Annotated[str, Field(max_length=120)]
Text200 = Annotated[str, Field(max_length=200)]
Path255 = Annotated[str, Field(min_length=1, max_length=255)]
Reason500 = Annotated[str, Field(min_length=1, max_length=500)]
Text1000 = Annotated[str, Field(max_length=1000)]
Para2000 = Annotated[str, Field(max_length=2000)]
Para4000 = Annotated[str, Field(max_length=4000)]


# counts as a loop gives them, within SQL's 64-bit integers
Count = Annotated[int, Field(ge=0, le=2**62)]
# a number as a measure gives it: finite (allow_inf_nan), and an integer a double holds
Number = Annotated[float, Field(ge=-1e300, le=1e300)]


class _In(BaseModel):
    # the fields the store keeps, strictly typed; the record's other fields are its own
    model_config = ConfigDict(extra="ignore", frozen=True, strict=True, allow_inf_nan=False)


class PlanIn(_In):
    name: Name80
    sha256: str = Field(pattern=HEX64)


class SoftwareIn(_In):
    # the git commit, or "unknown" where the software is not a checkout (a wheel)
    commit: str | None = Field(None, pattern=r"^([0-9a-f]{40}|unknown)$")
    dirty: bool | None = None
    ehps_rig: Version32


Scalar = Text200 | bool | Annotated[int, Field(ge=-2**53, le=2**53)] | Number | None


class LoosenedIn(_In):
    step: Text80
    key: Text120
    shipped: Scalar
    effective: Scalar


class DeviationIn(_In):
    reason: Reason500
    loosened: list[LoosenedIn] = Field(max_length=1000)


class ArtifactIn(_In):
    sha256: str = Field(pattern=HEX64)
    bytes: Count


class LoopIn(_In):
    cycles: Count
    skipped: Count
    skipped_percent: float = Field(ge=0.0, le=100.0)
    lateness_p99_s: Number | None = None
    compute_p99_s: Number | None = None
    faults_by_kind: dict[Kind64, Count] = Field(max_length=1000)
    lost_frames: Count


class LimitIn(_In):
    min: Number | None = None
    max: Number | None = None
    equals: Text80 | None = None
    ref: Number | None = None
    tol: Number | None = Field(None, ge=0.0)


class MeasureIn(_In):
    name: Name80
    measure: Name80
    value: bool | Annotated[int, Field(ge=-2**53, le=2**53)] | Number | Text80 | None
    unit: Word16 | None = None
    reason: Para2000 | None = None
    limit: LimitIn
    limit_text: Text120
    outcome: Outcome


class StepIn(_In):
    name: Name80
    kind: Literal["scenario", "manual", "tare"]
    outcome: Outcome
    reason: Para4000
    start_utc: str | None = None
    end_utc: str | None = None
    final_state: Word16 | None = None
    log: Path255 | None = None
    loop: LoopIn | None = None
    measures: list[MeasureIn] = Field(max_length=1000)


class EngineIn(_In):
    outcome: Word16_1                 # OpenHTF's own outcome of the run


class RecordIn(_In):
    record: Literal["ehps-rig bench test"]
    run_id: str = Field(min_length=36, max_length=36)
    plan: PlanIn
    mode: Literal["bench", "sim"]
    article: str = Field(pattern=r"^[a-z][a-z0-9_]*$", max_length=80)
    dut: str = Field(pattern=r"^[A-Za-z0-9][A-Za-z0-9._-]{0,63}$")
    operator: str
    station: str
    start_utc: str = Field(max_length=40)
    end_utc: str = Field(max_length=40)
    software: SoftwareIn
    overrides: list[Text1000] = Field(max_length=1000)
    deviation: DeviationIn | None
    rework: str | None = Field(None, max_length=500)
    aborted: bool
    openhtf: EngineIn
    artifacts: dict[Path255, ArtifactIn] = Field(max_length=10000)
    steps: list[StepIn] = Field(min_length=1, max_length=200)
    verdict: Outcome


# a measure's unit from its name's last word, the rig's naming (load_pressure_at_torque_bar,
# step_rise_time_s); a count has none
UNIT_SUFFIXES = {"bar": "bar", "pa": "Pa", "hz": "Hz", "s": "s", "ms": "ms",
                 "percent": "%", "nm": "N m", "n": "N", "db": "dB", "deg": "deg",
                 "rad": "rad", "m": "m", "mm": "mm", "rpm": "rpm", "w": "W", "j": "J",
                 "g": "g", "lpm": "L/min"}


def measure_unit(measure):
    """The unit of a measure (by its name, e.g. boost_hysteresis_bar: bar), or None."""
    return UNIT_SUFFIXES.get(measure.rsplit("_", 1)[-1]) if "_" in measure else None


def utc(text, source, what):
    """An ISO 8601 time with its zone, as a naive UTC datetime (the store's times)."""
    try:
        t = datetime.datetime.fromisoformat(text)
        if t.tzinfo is None:
            raise RigInputError(source, f"{what}: {text!r} has no time zone")
        return t.astimezone(datetime.UTC).replace(tzinfo=None)
    except (TypeError, ValueError, OverflowError):
        raise RigInputError(source, f"{what}: {text!r} is not an ISO 8601 time within the "
                                    f"calendar") from None


def measure_outcome(m):
    """The outcome a measure's value and limit give (pass / fail), None where the value is
    missing (then the record's own error or not run stands)."""
    from rig.studies.measures import meets_limit
    if m.value is None:
        return None
    return "pass" if meets_limit(m.value, m.limit.model_dump()) else "fail"


def expected_verdict(outcomes, aborted, engine_outcome):
    """A run's verdict (rig.bench.record.build_record's, and what an import checks):
    aborted if the run was stopped; else error if a step erred, fail if one failed; else
    pass where every step passed and OpenHTF's own outcome (engine_outcome) is PASS, fail
    where that is FAIL, and error otherwise (the engine's error, or steps not run)."""
    if aborted:
        return "aborted"
    if "error" in outcomes:
        return "error"
    if "fail" in outcomes:
        return "fail"
    if engine_outcome == "PASS":
        return "pass" if all(o == "pass" for o in outcomes) else "error"
    return "fail" if engine_outcome == "FAIL" else "error"


def check_record(doc, source):
    """The record (a parsed record.json) validated: a RecordIn, or RigInputError(source)."""
    from rig.config.files import validate
    if not isinstance(doc, dict):
        raise RigInputError(source, "not a test run's record (a JSON object)")
    if doc.get("record") != RECORD_TAG:
        raise RigInputError(source, f"not a test run's record ('record' is not {RECORD_TAG!r})")
    if "run_id" not in doc:
        raise RigInputError(source, "the record has no run_id: written by an ehps-rig from "
                                    "before the results store, which the store does not take")
    rec = validate(RecordIn, doc, source, {})
    try:
        if str(uuid.UUID(rec.run_id)) != rec.run_id:
            raise ValueError
    except ValueError:
        raise RigInputError(source, f"run_id: {rec.run_id!r} is not a UUID") from None
    # as rig test takes them (rig.bench.plan.check_identity): printable, a blank allowed
    check_text(rec.operator, f"{source}: operator", 64, "1 to 64 printable characters",
               blank_ok=True)
    check_text(rec.station, f"{source}: station", 64, "1 to 64 printable characters",
               blank_ok=True)
    if rec.rework is not None:
        check_text(rec.rework, f"{source}: rework", 500, "1 to 500 printable characters")
    start, end = utc(rec.start_utc, source, "start_utc"), utc(rec.end_utc, source, "end_utc")
    if end < start:
        raise RigInputError(source, "end_utc is before start_utc")
    slack = datetime.timedelta(seconds=1)        # the times are the wall clock's, to 1 ms
    for st in rec.steps:
        times = [utc(t, source, f"step {st.name!r}") for t in (st.start_utc, st.end_utc)
                 if t is not None]
        if any(not start - slack <= t <= end + slack for t in times) or \
                len(times) == 2 and times[1] < times[0]:
            raise RigInputError(source, f"step {st.name!r}: its times are not within the "
                                        f"run's, in order")
        outcomes = []
        for m in st.measures:
            got = measure_outcome(m)
            if got is not None and m.outcome not in (got, "not run") or \
                    got is None and m.outcome in ("pass", "fail"):
                raise RigInputError(source, f"step {st.name!r}: measure {m.name}: outcome "
                                            f"{m.outcome!r} is not what its value "
                                            f"{m.value!r} and limit {m.limit_text} give")
            outcomes.append(m.outcome)
        if st.outcome == "pass" and any(o != "pass" for o in outcomes):
            raise RigInputError(source, f"step {st.name!r}: passed with a measure that did not")
        if "fail" in outcomes and st.outcome not in ("fail", "error", "aborted"):
            raise RigInputError(source, f"step {st.name!r}: outcome {st.outcome!r} with a "
                                        f"failed measure")
        if st.outcome == "fail" and "fail" not in outcomes:
            raise RigInputError(source, f"step {st.name!r}: failed with no failed measure")
        if st.log is not None and st.log not in rec.artifacts:
            raise RigInputError(source, f"step {st.name!r}: its log {st.log!r} is not among "
                                        f"the record's files")
    expected = expected_verdict([st.outcome for st in rec.steps], rec.aborted,
                                rec.openhtf.outcome)
    if rec.verdict != expected:
        raise RigInputError(source, f"verdict {rec.verdict!r} is not what its steps give "
                                    f"({expected})")
    for name in rec.artifacts:
        p = PurePosixPath(name)
        if p.is_absolute() or ".." in p.parts or "\\" in name \
                or name in ("record.json",) + AFTER_RECORD:
            raise RigInputError(source, f"artifacts: {name!r} is not a file of the run's folder")
    return rec


def file_sha256(path):
    """(SHA-256 hex, bytes) of a file, read in 1 MiB blocks."""
    h, n = hashlib.sha256(), 0
    with open(path, "rb") as fh:
        while block := fh.read(1 << 20):
            h.update(block)
            n += len(block)
    return h.hexdigest(), n


def folder_artifacts(folder, skip=("record.json",) + AFTER_RECORD):
    """{relative path: {"sha256", "bytes"}} of the regular files of a run's folder (the
    record's `artifacts`), less `skip` and temporary or hidden files."""
    folder = Path(folder)
    out = {}
    for p in sorted(folder.rglob("*")):
        rel = p.relative_to(folder).as_posix()
        if not p.is_file() or p.is_symlink() or rel in skip or ".partial" in p.name \
                or any(part.startswith(".") for part in PurePosixPath(rel).parts):
            continue
        sha, n = file_sha256(p)
        out[rel] = {"sha256": sha, "bytes": n}
    return out


def read_run_folder(folder, hashed=None):
    """(RecordIn, record.json's SHA-256, [artifact rows]) of a run's folder: its record
    validated and every file it names there as it was when the run ended. hashed: the
    artifacts this process hashed as it wrote the record (rig test storing its own run),
    whose files are then not read again where their sizes agree (a day's log is GB)."""
    folder = Path(folder)
    path = folder / "record.json"
    source = str(path)
    if not folder.is_dir():
        raise RigInputError(folder, "not a folder (a test run's folder holds record.json)")
    try:
        raw = path.read_bytes()
    except FileNotFoundError:
        raise RigInputError(folder, "no record.json: not a test run's folder") from None
    except OSError as exc:
        raise RigInputError(source, exc.strerror or str(exc)) from None
    try:
        doc = json.loads(raw, parse_constant=_no_constant)
    except (ValueError, UnicodeDecodeError) as exc:
        raise RigInputError(source, f"not strict JSON: {exc}") from None
    rec = check_record(doc, source)
    rows = []
    inside = folder.resolve()
    for name, art in sorted(rec.artifacts.items()):
        p = folder / name
        if not p.resolve().is_relative_to(inside):
            raise RigInputError(source, f"{name}: outside the run's folder (a link)")
        if not p.is_file() or p.is_symlink():
            raise RigInputError(source, f"{name}: named in the record, missing from its folder")
        mine = (hashed or {}).get(name)
        if mine == {"sha256": art.sha256, "bytes": art.bytes} and \
                p.stat().st_size == art.bytes:
            sha, n = art.sha256, art.bytes
        else:
            sha, n = file_sha256(p)
        if (sha, n) != (art.sha256, art.bytes):
            raise RigInputError(source, f"{name}: not the file the run wrote (its SHA-256 or "
                                        f"size differs from the record's)")
        rows.append({"path": name, "sha256": sha, "bytes": n})
    for name in AFTER_RECORD:
        p = folder / name
        if p.is_file() and not p.is_symlink():
            sha, n = file_sha256(p)
            rows.append({"path": name, "sha256": sha, "bytes": n})
    return rec, hashlib.sha256(raw).hexdigest(), rows


def _no_constant(name):
    raise ValueError(f"{name} is not JSON")


def run_rows(rec, record_sha256, folder, now):
    """The store's rows of one validated record: (run, [step], [measurement])."""
    from rig.studies.measures import limit_bounds
    dev = rec.deviation
    run = {"run_id": rec.run_id, "record_sha256": record_sha256, "dut": rec.dut,
           "plan_name": rec.plan.name, "plan_sha256": rec.plan.sha256,
           "article": rec.article, "mode": rec.mode, "station": rec.station,
           "operator": rec.operator, "software_version": rec.software.ehps_rig,
           "software_commit": rec.software.commit, "software_dirty": rec.software.dirty,
           "start_utc": utc(rec.start_utc, "", ""), "end_utc": utc(rec.end_utc, "", ""),
           "verdict": rec.verdict,
           "failed_measures": sum(m.outcome == "fail" for st in rec.steps for m in st.measures),
           "deviation": dev.reason if dev else None,
           "loosened": json.dumps([x.model_dump() for x in dev.loosened]) if dev else None,
           "overrides": json.dumps(list(rec.overrides)), "rework": rec.rework,
           "folder": str(folder), "imported_utc": now}
    steps, meas = [], []
    for i, st in enumerate(rec.steps):
        lp = st.loop
        steps.append({"run_id": rec.run_id, "step": i, "name": st.name, "kind": st.kind,
                      "outcome": st.outcome, "reason": st.reason,
                      "start_utc": utc(st.start_utc, "", "") if st.start_utc else None,
                      "end_utc": utc(st.end_utc, "", "") if st.end_utc else None,
                      "final_state": st.final_state, "log": st.log,
                      "cycles": lp.cycles if lp else None,
                      "skipped": lp.skipped if lp else None,
                      "skipped_percent": lp.skipped_percent if lp else None,
                      "lateness_p99_s": lp.lateness_p99_s if lp else None,
                      "compute_p99_s": lp.compute_p99_s if lp else None,
                      "lost_frames": lp.lost_frames if lp else None,
                      "faults_by_kind": json.dumps(lp.faults_by_kind) if lp else None})
        for j, m in enumerate(st.measures):
            numeric = isinstance(m.value, (int, float)) and not isinstance(m.value, bool)
            lo, hi = limit_bounds(m.limit.model_dump())
            meas.append({"run_id": rec.run_id, "step": i, "item": j, "name": m.name,
                         "measure": m.measure,
                         "value": float(m.value) if numeric else None,
                         "value_text": None if numeric or m.value is None
                         else str(m.value)[:80],
                         "unit": m.unit if m.unit is not None else measure_unit(m.measure),
                         "limit_lo": lo, "limit_hi": hi, "limit_equals": m.limit.equals,
                         "limit_text": m.limit_text, "outcome": m.outcome,
                         "reason": m.reason})
    return _storable(run), [_storable(r) for r in steps], [_storable(r) for r in meas]


def _storable(row):
    """A row's texts with NUL as U+FFFD: the one character a PostgreSQL text cannot hold
    (junit.xml does the same for what XML cannot)."""
    return {k: v.replace("\0", "\ufffd") if isinstance(v, str) else v
            for k, v in row.items()}

