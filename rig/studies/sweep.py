"""`rig sweep`: many replays, one engine (Dask distributed), one row per run.

A sweep file (TOML) names the bench, the scenario(s), the overrides as a grid (every
combination) and/or a list of cases, the measures to compute on each run and the limits
each must meet:

    name = "smoke"
    bench = "../closed_centre_ehps/bench.toml"          # relative to the sweep file
    scenarios = ["../closed_centre_ehps/scenarios/step_10deg.toml"]
    keep_logs = "failed"                               # all | failed | none
    set = ["scenario.duration_s=0.5"]                  # for every run
    measures = ["oscillation_envelope_bar", "fault_events", "final_state"]
    [grid]
    "controller.prefilter_break_hz" = [20.0, 50.0]
    [[cases]]
    name = "flat curve"
    set = ["controller.boost_curve=flat"]
    [limits]
    oscillation_envelope_bar = {max = 1.0}
    final_state = {equals = "running"}

A run is a pure function (bench, scenario, overrides) -> measures (+ its log). Runs go to
a Dask cluster: by default a local one of worker processes (dashboard off, bound to
127.0.0.1), or an existing one by its address. Each row is written to DIR/results.jsonl as
its run finishes (flushed and synced), so a sweep killed at any point resumes with
--resume and runs only what is missing; a worker that dies is replaced and its runs
retried; a run that fails is a failed row with its reason. At the end: results.json,
results.csv, junit.xml, and a heat map (two swept keys) or line plot (one) per measure.
"""
import csv
import hashlib
import itertools
import json
import math
import os
import time
from pathlib import Path
from typing import Literal

from pydantic import Field

from rig.config.schema import Strict
from rig.errors import RigInputError
from rig.outputs import OutputFile, save_figure, write_text_output
from rig.strict_json import clean, dumps
from rig.studies.measures import compute, every_measure

RESULTS = "results.jsonl"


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


def run_case(spec, log_dir):
    """One run: replay, measures, verdicts. Never raises: a failure is a row with a reason."""
    import tempfile

    from rig.config import RigSetup, parse_overrides
    from rig.logs.reader import read_log
    from rig.sim.replay import replay
    t0 = time.perf_counter()
    row = {"index": spec["index"], "id": spec["id"], "case": spec["case"],
           "scenario": Path(spec["scenario"]).stem, "grid": spec["grid"],
           "overrides": spec["overrides"], "measures": {}, "verdicts": {},
           "status": "passed", "reason": "", "log": None, "worker_pid": os.getpid()}
    log_path = Path(log_dir) / f"{spec['index']:04d}-{spec['id']}.mcap"
    try:
        setup = RigSetup(spec["bench"], spec["scenario"], parse_overrides(spec["overrides"]))
        with tempfile.TemporaryDirectory() as tmp:
            out = Path(tmp) / "run.mcap"
            result = replay(setup, out)
            log = read_log(out)
            row["measures"] = compute(spec["measures"], log, result, setup)
            for name, lim in spec["limits"].items():
                row["verdicts"][name] = verdict(row["measures"].get(name), lim)
            if not all(row["verdicts"].values()):
                row["status"] = "failed"
                row["reason"] = "; ".join(f"{n} = {row['measures'].get(n)!r} outside "
                                          f"{_limit_text(spec['limits'][n])}"
                                          for n, ok in row["verdicts"].items() if not ok)
            keep = spec["keep_logs"] == "all" or (spec["keep_logs"] == "failed"
                                                   and row["status"] != "passed")
            if keep:
                with OutputFile(log_path, "sweep log") as o:
                    os.replace(out, o.temp)
                    o.commit()
                row["log"] = str(log_path)
    except RigInputError as exc:
        row["status"], row["reason"] = "error", str(exc)
    except Exception as exc:   # a run that breaks is a row, never a failed sweep
        row["status"], row["reason"] = "error", f"{type(exc).__name__}: {exc}"
    row["wall_s"] = time.perf_counter() - t0
    return clean(row)


def verdict(value, lim):
    if lim.get("equals") is not None:
        return value == lim["equals"]
    if not isinstance(value, (int, float)) or isinstance(value, bool) or value is None:
        return False
    if lim.get("min") is not None and value < lim["min"]:
        return False
    if lim.get("max") is not None and value > lim["max"]:
        return False
    return True


def _limit_text(lim):
    """A limit as a person reads it: "== x", "<= 1", ">= 0.5", "in [0.5, 1]"."""
    if lim.get("equals") is not None:
        return f"== {lim['equals']!r}"
    lo, hi = lim.get("min"), lim.get("max")
    if lo is not None and hi is not None:
        return f"in [{lo:g}, {hi:g}]"
    if hi is not None:
        return f"<= {hi:g}"
    if lo is not None:
        return f">= {lo:g}"
    return "none"


MAX_ROW_BYTES = 1 << 20          # a row is some hundreds of bytes; a megabyte is not one
ROW_STATUS = ("passed", "failed", "error")


def _is_value(v):
    """A measure's value as run_case writes it: a finite number, text, a truth value or
    nothing."""
    if isinstance(v, bool) or v is None or isinstance(v, str):
        return True
    return isinstance(v, (int, float)) and math.isfinite(v)


def _row_problem(row, spec, measures):
    """Why a row read back from results.jsonl is not one that run_case wrote for `spec`
    (None if it is)."""
    if not isinstance(row, dict):
        return "not a JSON object"
    if spec is None:
        return f"id {row.get('id')!r} is no run of this sweep"
    for key in ("index", "case", "scenario", "grid", "overrides"):
        want = spec["index"] if key == "index" else (
            Path(spec["scenario"]).stem if key == "scenario" else spec[key])
        if row.get(key) != json.loads(json.dumps(want)):       # as JSON writes it
            return f"{key} is not this sweep's for run {spec['id']}"
    if row.get("status") not in ROW_STATUS:
        return f"status must be one of {', '.join(ROW_STATUS)}"
    m, v = row.get("measures"), row.get("verdicts")
    if not isinstance(m, dict) or not all(isinstance(k, str) and _is_value(x)
                                          for k, x in m.items()):
        return "measures must be an object of finite numbers, text, true/false or null"
    if not isinstance(v, dict) or not all(isinstance(k, str) and isinstance(x, bool)
                                          for k, x in v.items()):
        return "verdicts must be an object of true/false"
    if row["status"] != "error" and set(m) != set(measures):
        return f"measures must be this sweep's: {', '.join(measures)}"
    if not isinstance(row.get("reason"), str) or not (row.get("log") is None
                                                      or isinstance(row["log"], str)):
        return "reason must be text, log text or null"
    w = row.get("wall_s")
    if isinstance(w, bool) or not isinstance(w, (int, float)) or not (math.isfinite(w)
                                                                       and w >= 0):
        return "wall_s must be a finite number of seconds"
    return None


def read_rows(out_dir, plan=None, measures=()):
    """Rows already written (a resumed sweep): {id: row}. A torn last line (no newline: the
    line a killed sweep was writing) is dropped. With the sweep's plan, every other line
    must be a row that run_case wrote for one of its runs: anything else (not UTF-8, not
    JSON, nested past reason, a row without its fields or of another sweep) is refused,
    naming the line, before anything is written."""
    path = Path(out_dir) / RESULTS
    rows = {}
    if not path.exists():
        return rows
    specs = {s["id"]: s for s in plan} if plan is not None else None
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise RigInputError(path, f"cannot read: {exc.strerror}") from None
    lines = data.split(b"\n")
    lines.pop()                     # after the last newline: nothing, or a torn line
    for n, raw in enumerate(lines, start=1):
        where = f"{path}:{n}"
        if specs is None:
            try:
                row = json.loads(raw)
            except (ValueError, RecursionError):
                continue
            if isinstance(row, dict) and "id" in row:
                rows[row["id"]] = row
            continue
        if len(raw) > MAX_ROW_BYTES:
            raise RigInputError(where, f"a line of {len(raw)} bytes is no row")
        try:
            row = json.loads(raw.decode("utf-8"))
        except UnicodeDecodeError:
            raise RigInputError(where, "not UTF-8 text") from None
        except RecursionError:
            raise RigInputError(where, "nested too deeply") from None
        except ValueError as exc:
            raise RigInputError(where, f"not JSON: {exc}") from None
        spec = specs.get(row.get("id")) if isinstance(row, dict) and isinstance(
            row.get("id"), str) else None
        why = _row_problem(row, spec, measures)
        if why:
            raise RigInputError(where, f"not a row of this sweep: {why}")
        rows[row["id"]] = row
    return rows


def start_client(scheduler=None, workers=None):
    """A Dask client: to `scheduler` (tcp://HOST:PORT), else a local cluster of worker
    processes on 127.0.0.1 with no dashboard."""
    import logging

    from dask.distributed import Client, LocalCluster
    logging.getLogger("distributed").setLevel(logging.ERROR)
    os.environ.setdefault("NUMBA_CACHE_DIR", str(Path.home() / ".cache" / "ehps-rig" / "numba"))
    if scheduler:
        try:
            return Client(scheduler, timeout=30), None
        except (OSError, TimeoutError, ValueError) as exc:
            raise RigInputError("--scheduler", f"cannot reach {scheduler}: {exc}") from None
    n = workers or min(os.cpu_count() or 1, 4)
    # everything on loopback: the scheduler's HTTP server (dashboard, health) too, which
    # would otherwise try 8787 on every interface. The workers' own log only at CRITICAL: a
    # run's failure comes back through its future (retried, then raised), and at a stop
    # (SIGTERM, Ctrl-C) a worker whose heartbeat meets the scheduler already closed logged
    # an ERROR with its traceback under the sweep's one-line refusal
    cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                           dashboard_address="127.0.0.1:0", host="127.0.0.1",
                           worker_dashboard_address=None, silence_logs=logging.CRITICAL)
    return Client(cluster), cluster


def run_sweep(sweep_path, out_dir, *, scheduler=None, workers=None, resume=False,
              progress=True):
    """Run (or finish) a sweep; returns (sweep, plan, rows in plan order)."""
    from dask.distributed import as_completed
    sw, plan = load_sweep(sweep_path)
    out_dir = Path(out_dir)
    results = out_dir / RESULTS
    if out_dir.exists() and not out_dir.is_dir():
        raise RigInputError("--out", f"{out_dir} is not a folder")
    if results.exists() and not resume:
        raise RigInputError("--out", f"{results} exists: --resume finishes that sweep, or "
                                     f"choose another --out")
    done = read_rows(out_dir, plan, sw.measures) if resume else {}
    (out_dir / "logs").mkdir(parents=True, exist_ok=True)
    todo = [s for s in plan if s["id"] not in done]
    lock = OutputFile(out_dir / "sweep.lock", "--out").acquire()   # one sweep per folder
    try:
        if todo:
            client, cluster = start_client(scheduler, workers)
            try:
                futures = [client.submit(run_case, s, str(out_dir / "logs"), key=f"run-{s['id']}",
                                         retries=3, pure=False) for s in todo]
                bar = None
                if progress:
                    from tqdm import tqdm
                    bar = tqdm(total=len(plan), initial=len(plan) - len(todo), unit="run",
                               desc=f"sweep {sw.name}")
                with results.open("a") as fh:
                    for fut in as_completed(futures):
                        row = fut.result()
                        fh.write(dumps(row) + "\n")
                        fh.flush()
                        os.fsync(fh.fileno())
                        done[row["id"]] = row
                        if bar is not None:
                            bar.update(1)
                if bar is not None:
                    bar.close()
            finally:
                client.close()
                if cluster is not None:
                    cluster.close()
    finally:
        lock.release()
    rows = [done[s["id"]] for s in plan]
    write_outputs(sw, plan, rows, out_dir)
    return sw, plan, rows


def table_rows(rows):
    """The rows without what varies between runs of the same sweep (wall time, worker)."""
    return [{k: v for k, v in r.items() if k not in ("wall_s", "worker_pid")} for r in rows]


def write_outputs(sw, plan, rows, out_dir):
    out_dir = Path(out_dir)
    write_text_output(out_dir / "results.json", "--out",
                      lambda fh: fh.write(dumps({"sweep": sw.name, "rows": rows}, indent=1)))
    keys = list(sw.grid)

    def csv_rows(fh):
        w = csv.writer(fh)
        w.writerow(["index", "case", "scenario"] + keys + sw.measures + ["status", "reason",
                                                                         "wall_s", "log"])
        for r in rows:
            w.writerow([r["index"], r["case"], r["scenario"]] + [r["grid"].get(k) for k in keys]
                       + [r["measures"].get(m) for m in sw.measures]
                       + [r["status"], r["reason"], f"{r.get('wall_s', 0):.3f}", r["log"] or ""])
    write_text_output(out_dir / "results.csv", "--out", csv_rows)
    write_text_output(out_dir / "junit.xml", "--out", lambda fh: fh.write(junit(sw, rows)))
    measures = every_measure()
    for m in sw.measures:
        if measures[m].numeric and keys:
            plot_measure(sw, rows, m, out_dir / f"{'heatmap' if len(keys) >= 2 else 'line'}_{m}.png",
                         marks=[(k.x, k.y, (k.case, k.label)) for k in sw.marks])


def junit(sw, rows):
    from xml.sax.saxutils import escape, quoteattr
    fails = sum(r["status"] == "failed" for r in rows)
    errors = sum(r["status"] == "error" for r in rows)
    out = ['<?xml version="1.0" encoding="UTF-8"?>',
           f'<testsuite name={quoteattr("sweep " + sw.name)} tests="{len(rows)}" '
           f'failures="{fails}" errors="{errors}" time="{sum(r.get("wall_s", 0) for r in rows):.3f}">']
    for r in rows:
        name = f"{r['index']:04d} {r['scenario']} {r['case']} " + \
            " ".join(f"{k}={v}" for k, v in r["grid"].items())
        out.append(f'  <testcase classname={quoteattr(sw.name)} name={quoteattr(name)} '
                   f'time="{r.get("wall_s", 0):.3f}">')
        out.append("    <properties>")
        for o in r["overrides"]:
            k, v = o.split("=", 1)
            out.append(f"      <property name={quoteattr('set ' + k)} value={quoteattr(v)}/>")
        for k, v in r["measures"].items():
            out.append(f"      <property name={quoteattr(k)} value={quoteattr(str(v))}/>")
        out.append("    </properties>")
        if r["status"] == "failed":
            out.append(f"    <failure message={quoteattr(r['reason'])}/>")
        elif r["status"] == "error":
            out.append(f"    <error message={quoteattr(r['reason'])}>{escape(r['reason'])}</error>")
        out.append("  </testcase>")
    out.append("</testsuite>")
    return "\n".join(out) + "\n"


def plot_measure(sw, rows, measure, out_png, marks=()):
    """Heat map of a measure over the first two swept keys (one panel per scenario and
    case), or a line per scenario/case over the one swept key. marks: (x, y, label) points
    to mark (e.g. the paper's cases)."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np
    keys = list(sw.grid)
    groups = {}
    for r in rows:
        groups.setdefault((r["scenario"], r["case"]), []).append(r)
    if len(keys) >= 2:
        kx, ky = keys[0], keys[1]
        xs, ys = sw.grid[kx], sw.grid[ky]
        fig, axes = plt.subplots(1, len(groups), figsize=(5.5 * len(groups), 4.5), squeeze=False)
        for ax, ((scen, case), rs) in zip(axes[0], groups.items()):
            z = np.full((len(ys), len(xs)), np.nan)
            for r in rs:
                v = r["measures"].get(measure)
                if isinstance(v, (int, float)) and v is not None:
                    z[ys.index(r["grid"][ky]), xs.index(r["grid"][kx])] = v
            finite = z[np.isfinite(z)]
            flat = finite.size == 0 or float(finite.min()) == float(finite.max())
            # a map of one value (all zero, say) is drawn as one colour with its value
            # written in, not stretched over a colour scale it does not have
            im = ax.imshow(z, origin="lower", aspect="auto", cmap="viridis",
                           extent=(-0.5, len(xs) - 0.5, -0.5, len(ys) - 0.5),
                           vmin=(float(finite.min()) - 1.0) if flat and finite.size else None,
                           vmax=(float(finite.max()) + 1.0) if flat and finite.size else None)
            ax.set_xticks(range(len(xs)), [f"{x:g}" if isinstance(x, float) else str(x) for x in xs])
            ax.set_yticks(range(len(ys)), [f"{y:g}" if isinstance(y, float) else str(y) for y in ys])
            ax.set_xlabel(kx)
            ax.set_ylabel(ky)
            ax.set_title(f"{scen}, {case}", fontsize=9)
            lim = sw.limits.get(measure)
            small = len(xs) * len(ys) <= 64       # room to write each cell's value
            for r in rs:
                ok = r["verdicts"].get(measure, True)
                v = r["measures"].get(measure)
                value = f"{v:.3g}" if small and isinstance(v, (int, float)) \
                    and not isinstance(v, bool) else ""
                ax.text(xs.index(r["grid"][kx]), ys.index(r["grid"][ky]),
                        value + ("" if ok else ("\n✗" if value else "✗")), ha="center",
                        va="center", color="w", fontsize=7 if value else 10)
            for mx, my, label in marks:
                if case == label[0]:
                    ax.plot(_pos(xs, mx), _pos(ys, my), "r*", ms=14)
                    ax.annotate(label[1], (_pos(xs, mx), _pos(ys, my)), color="r", fontsize=8,
                                xytext=(4, 4), textcoords="offset points")
            fig.colorbar(im, ax=ax, label=measure + (f" (limit {_limit_text(lim.model_dump())})"
                                                     if lim else "")
                         + (" (one value everywhere)" if flat and finite.size else ""))
    else:
        k = keys[0]
        fig, ax = plt.subplots(figsize=(7, 4.5))
        for (scen, case), rs in groups.items():
            rs = sorted(rs, key=lambda r: r["grid"][k])
            ax.plot([r["grid"][k] for r in rs], [r["measures"].get(measure) for r in rs], "o-",
                    label=f"{scen}, {case}")
        ax.set_xlabel(k)
        ax.set_ylabel(measure)
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=8)
    fig.suptitle(f"sweep {sw.name}: {measure}", fontsize=10)
    fig.tight_layout()
    save_figure(fig, out_png, "--out", dpi=100)
    plt.close(fig)


def _pos(values, v):
    """Position of v on a categorical axis of sorted numeric values (interpolated)."""
    import numpy as np
    try:
        return float(np.interp(v, values, range(len(values))))
    except TypeError:
        return values.index(v)


def summarize_log(path):
    """One row of `rig inspect DIR`: what the summary says of one log, or its problem."""
    from rig.logs.inspect import load_for, summarize
    try:
        s = summarize(load_for(path))
    except RigInputError as exc:
        return {"file": str(path), "problem": exc.problem}
    final = s["state_transitions"][-1]["detail"] if s["state_transitions"] else ""
    return {"file": str(path), "finished": s["finished"], "duration_s": s["duration_s"],
            "messages": s["messages"], "faults": sum(s["fault_events"].values()),
            "final": final, "article": s["run"].get("article"), "damage": len(s["damage"])}


def inspect_folder(folder, scheduler=None, workers=None):
    """Summaries of every *.mcap in a folder, on the sweep's engine; the files of a split
    log (RUN-0000.mcap, RUN-0001.mcap, ...) are one run, summarised as RUN.mcap."""
    from rig.logs.writer_process import segment_of, segment_path
    paths = set()
    for p in Path(folder).glob("*.mcap"):
        seg = segment_of(p)
        run = seg[0] if seg is not None else None
        paths.add(str(run if run is not None and not run.exists()
                      and Path(segment_path(run, 0)).exists() else p))
    paths = sorted(paths)
    if not paths:
        raise RigInputError(folder, "no .mcap logs in this folder")
    client, cluster = start_client(scheduler, workers)
    try:
        return client.gather(client.map(summarize_log, paths, pure=False))
    finally:
        client.close()
        if cluster is not None:
            cluster.close()
