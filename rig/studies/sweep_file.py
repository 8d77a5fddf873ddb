"""A sweep file: its schema (bench, scenarios, a grid of --set values, cases, measures,
limits, marks), validated, and its plan of runs, each with the id that names its log and
its row (rig.studies.sweep tells the whole story).
"""
import hashlib
import itertools
import json
import math
from pathlib import Path
from typing import Literal

from pydantic import Field

from rig.config.schema import Strict
from rig.errors import RigInputError
from rig.studies.measures import every_measure


class CaseSpec(Strict):
    name: str = Field(min_length=1)
    set: list[str] = Field(default_factory=list)


class LimitSpec(Strict):
    min: float | None = Field(None, ge=-1e12, le=1e12)
    max: float | None = Field(None, ge=-1e12, le=1e12)
    equals: str | None = None


class MarkSpec(Strict):
    """A point to mark on the heat maps: (first swept key, second swept key) in a case."""
    case: str
    x: float = Field(ge=-1e12, le=1e12)
    y: float = Field(ge=-1e12, le=1e12)
    label: str


class SweepFile(Strict):
    name: str = Field(min_length=1)
    bench: str = Field(min_length=1)
    scenarios: list[str] = Field(min_length=1)
    keep_logs: Literal["all", "failed", "none"] = "failed"
    set: list[str] = Field(default_factory=list)
    measures: list[str] = Field(min_length=1)
    grid: dict[str, list] = Field(default_factory=dict)
    cases: list[CaseSpec] = Field(default_factory=list)
    limits: dict[str, LimitSpec] = Field(default_factory=dict)
    marks: list[MarkSpec] = Field(default_factory=list)


def load_sweep(path):
    """The sweep file, validated, and its plan: a list of run specs (dicts)."""
    from rig.config.files import read_toml, validate
    path = Path(path)
    doc = read_toml(path)
    sw = validate(SweepFile, doc, path, {})
    # the bench's project folder first (a lab's own article and its measures)
    from rig.config.articles import add_project, project_of
    add_project(project_of(path.parent / sw.bench))
    measures = every_measure()
    unknown = [m for m in sw.measures if m not in measures]
    if unknown:
        raise RigInputError(path, f"measures: {unknown[0]!r} is not one of {sorted(measures)}")
    with_args = [m for m in sw.measures if measures[m].params]
    if with_args:
        raise RigInputError(path, f"measures: {with_args[0]!r} takes arguments "
                                  f"({', '.join(measures[with_args[0]].params)}), which a "
                                  f"sweep does not give: it is a test plan's measure")
    for m, lim in sw.limits.items():
        if m not in sw.measures:
            raise RigInputError(path, f"limits.{m}: not one of the sweep's measures")
        if lim.min is None and lim.max is None and lim.equals is None:
            raise RigInputError(path, f"limits.{m}: needs min, max or equals")
    for key, values in sw.grid.items():
        if not values:
            raise RigInputError(path, f"grid.{key}: needs at least one value")
        for v in values:
            if isinstance(v, (dict, list)) or (isinstance(v, float) and not math.isfinite(v)):
                raise RigInputError(path, f"grid.{key}: {v!r} is not a finite number, a string "
                                          f"or a boolean")
    if sw.marks:
        # a mark is a point of the heat map over two numeric keys: checked now, not after
        # every run has finished
        if len(sw.grid) != 2:
            raise RigInputError(path, "marks: a mark is a point of a heat map, which needs "
                                      "a grid of two keys")
        for key, values in sw.grid.items():
            if not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in values):
                raise RigInputError(path, f"marks: grid.{key} is not numeric: a mark has no "
                                          f"place on it")
    base = path.parent
    bench = (base / sw.bench).resolve()
    scenarios = [(base / s).resolve() for s in sw.scenarios]
    for p in [bench] + scenarios:
        if not p.is_file():
            raise RigInputError(path, f"{p} not found")
    keys = list(sw.grid)
    combos = list(itertools.product(*(sw.grid[k] for k in keys))) or [()]
    cases = sw.cases or [CaseSpec(name="-")]
    plan = []
    for scenario in scenarios:
        for case in cases:
            for combo in combos:
                grid_sets = [f"{k}={_toml(v)}" for k, v in zip(keys, combo)]
                overrides = list(sw.set) + list(case.set) + grid_sets
                spec = {"bench": str(bench), "scenario": str(scenario), "case": case.name,
                        "grid": dict(zip(keys, combo)), "overrides": overrides,
                        "measures": list(sw.measures),
                        "limits": {k: v.model_dump() for k, v in sw.limits.items()},
                        "keep_logs": sw.keep_logs}
                spec["id"] = run_id(spec)
                spec["index"] = len(plan)
                plan.append(spec)
    ids = [s["id"] for s in plan]
    if len(set(ids)) != len(ids):
        raise RigInputError(path, "two runs of the plan are the same (duplicate grid values "
                                  "or cases)")
    # every run's configuration is checked before any runs: a bad override is one line now
    from rig.config import RigSetup, parse_overrides
    for spec in plan:
        try:
            RigSetup(spec["bench"], spec["scenario"], parse_overrides(spec["overrides"]))
        except RigInputError as exc:
            raise RigInputError(path, f"run {spec['index']} ({spec['case']}, "
                                      f"{spec['grid']}): {exc}") from None
    return sw, plan


def _toml(v):
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        return json.dumps(v)
    return repr(v)


def run_id(spec):
    text = json.dumps([Path(spec["scenario"]).name, spec["overrides"]], sort_keys=True)
    return hashlib.sha256(text.encode()).hexdigest()[:12]
