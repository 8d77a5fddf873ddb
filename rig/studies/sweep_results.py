"""A sweep's results: a row per run in results.jsonl (appended as runs end, read back
strictly on --resume), each measure's verdict against its limits, and the outputs made
from the rows: results.csv, junit.xml and a plot per measure (rig.studies.sweep tells
the whole story).
"""
import csv
import json
import math
from pathlib import Path

from rig.errors import RigInputError
from rig.outputs import save_figure, write_text_output
from rig.strict_json import dumps
from rig.studies.measures import every_measure

RESULTS = "results.jsonl"
# the sweep's identity in its folder: its UUID (its key in a results store), its file and
# the file's SHA-256 when it started; a resumed sweep keeps it
IDENTITY = "sweep.json"


def sweep_identity(out_dir, sweep_path, resume):
    """The sweep's identity (a dict), written into its folder when it starts; read back on
    --resume (a sweep of another file, or of this file changed since, is refused)."""
    import datetime
    import uuid

    from rig.results.record_in import file_sha256
    path = Path(out_dir) / IDENTITY
    sha = file_sha256(sweep_path)[0]
    if resume and path.exists():
        ident = read_identity(out_dir)
        if ident["file_sha256"] != sha:
            raise RigInputError(path, f"the sweep in this folder ran another file, or "
                                      f"{Path(sweep_path).name} changed since: --resume "
                                      f"finishes the same sweep")
        return ident
    ident = {"sweep_id": str(uuid.uuid4()), "file": str(Path(sweep_path).absolute()),
             "file_sha256": sha,
             "start_utc": datetime.datetime.now(datetime.UTC).isoformat(
                 timespec="milliseconds")}
    write_text_output(path, "--out", lambda fh: fh.write(dumps(ident, indent=1) + "\n"))
    return ident


def read_identity(out_dir):
    """A sweep folder's identity, checked: {sweep_id, file, file_sha256, start_utc}."""
    import uuid
    path = Path(out_dir) / IDENTITY
    try:
        ident = json.loads(path.read_bytes())
    except FileNotFoundError:
        raise RigInputError(out_dir, f"no {IDENTITY}: not a sweep's folder (or one from "
                                     f"before sweeps had an identity)") from None
    except (OSError, ValueError) as exc:
        raise RigInputError(path, f"not the sweep's identity: {exc}") from None
    ok = isinstance(ident, dict) and all(isinstance(ident.get(k), str) for k in
                                         ("sweep_id", "file", "file_sha256", "start_utc"))
    try:
        ok = ok and str(uuid.UUID(ident["sweep_id"])) == ident["sweep_id"]
    except ValueError:
        ok = False
    if not ok:
        raise RigInputError(path, "not the sweep's identity (sweep_id, file, file_sha256, "
                                  "start_utc)")
    return ident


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
