"""`rig inspect`: what is in a rig log: topics, counts, duration, rates, faults, loop timing;
CSV export of a topic; plots of signals."""
import csv
import json
import math
import sys
from collections import Counter
from pathlib import Path

import numpy as np

from rig.errors import RigInputError
from rig.logs.columns import as_columns
from rig.logs.fields import axis_label, resolve_field, seconds_text, unit_suffix
from rig.outputs import save_figure

SUMMARY_TOPICS = ("/rig/events", "/rig/loop_timing", "/can/rx")


def _pct(values, q):
    return float(np.percentile(values, q)) if len(values) else float("nan")


def _dicts(payloads):
    return [p for p in payloads if isinstance(p, dict)]


def summarize(log, start_ns=None, end_ns=None, topics=None):
    """What the log holds (see print_summary), streamed: in [start_ns, end_ns] (log times,
    either end open) and of `topics` (names; None: all). Counts come from the message
    indexes, the events, loop timing and received frames are read a chunk at a time, and
    the loop timing's percentiles from a histogram (rig.logs.stream_stats.Quantiles, within
    0.05 %)."""
    from rig.logs.stream_stats import Quantiles
    log = as_columns(log)
    ranged = start_ns is not None or end_ns is not None
    chosen = list(log.topics) if topics is None else [log.topic(t).topic for t in topics]
    lo = log.start_ns if start_ns is None else max(log.start_ns, start_ns)
    hi = log.end_ns if end_ns is None else min(log.end_ns, end_ns)
    duration_s = max(hi - lo, 0) * 1e-9

    def wanted(topic):
        ch = log.topics.get(topic)
        return topic in chosen and ch is not None and ch.decodable

    events_rows = []
    if wanted("/rig/events"):
        for b in log.blocks("/rig/events", ("kind", "detail"), start_ns, end_ns):
            events_rows += zip(b.t_ns.tolist(), b.columns["kind"].tolist(),
                               b.columns["detail"].tolist())
    faults = Counter()
    transitions = []
    trips = []
    for t, kind, detail in events_rows:
        if not isinstance(detail, str):
            continue
        if kind == "rx_fault":
            faults[detail.split(" ")[0]] += 1
        elif kind == "state":
            t_s = round((t - log.start_ns) * 1e-9, 6)
            transitions.append({"t_s": t_s, "detail": detail})
            if detail.startswith("safe: ") and detail != "safe: shutdown":
                # what put the rig safe: a receive fault's trip, the E-stop, a limit
                trips.append({"t_s": t_s, "reason": detail[len("safe: "):]})
    frames = Counter()
    rejected = Counter()
    malformed_items = 0
    if wanted("/can/rx"):
        for b in log.blocks("/can/rx", ("items",), start_ns, end_ns):
            for items in b.columns["items"].tolist():
                for it in items if isinstance(items, list) else ():
                    if not (isinstance(it, dict) and type(it.get("id")) is int
                            and type(it.get("accepted")) is bool):
                        malformed_items += 1
                        continue
                    frames[it["id"]] += 1
                    if not it["accepted"]:
                        rejected[str(it.get("fault"))] += 1
    timing = {}
    if wanted("/rig/loop_timing") and {"compute_s", "lateness_s", "overruns"} <= set(
            log.topic("/rig/loop_timing").fields):
        comp, late = Quantiles(), Quantiles()
        overruns = None
        for b in log.blocks("/rig/loop_timing", ("compute_s", "lateness_s", "overruns"),
                            start_ns, end_ns):
            c, la = _floats(b.columns["compute_s"]), _floats(b.columns["lateness_s"])
            ok = np.isfinite(c) & np.isfinite(la)
            comp.add(c[ok] * 1e6)
            late.add(la[ok] * 1e6)
            if ok.any():
                last = b.columns["overruns"][ok][-1]
                overruns = int(last) if b.columns["overruns"].dtype.kind == "i" or (
                    isinstance(last, int) and not isinstance(last, bool)) else None
        if comp.n:
            timing = {"cycles": comp.n,
                      "compute_us": {"p50": comp.percentile(50), "p99": comp.percentile(99),
                                     "max": comp.max},
                      "lateness_us": {"p50": late.percentile(50), "p99": late.percentile(99),
                                      "max": late.max},
                      "overruns": overruns}
    log.verify()          # every chunk's CRC, so that damage and counts are the whole file's
    rows = []
    for topic in chosen:
        ch = log.topics[topic]
        count = log.count(topic, start_ns, end_ns) if ch.decodable else ch.count
        first = ch.first_ns if start_ns is None else max(ch.first_ns or 0, start_ns)
        last = ch.last_ns if end_ns is None else min(ch.last_ns or 0, end_ns)
        span = ((last or 0) - (first or 0)) * 1e-9
        rate = (count - 1) / span if count > 1 and span > 0 else 0.0
        row = {"topic": topic, "count": count, "rate_hz": round(rate, 3),
               "encoding": ch.encoding}
        if not ch.decodable:
            row["not_decoded"] = f"{ch.encoding!r} encoding is not one the rig decodes"
        if ch.malformed:
            row["malformed"] = ch.malformed
        rows.append(row)
    run = typed_run_metadata(log.metadata.get("rig.run", {}))
    damage = [dict(d, from_s=round((d["from_ns"] - log.start_ns) * 1e-9, 6),
                   to_s=round((d["to_ns"] - log.start_ns) * 1e-9, 6))
              if "from_ns" in d else d for d in log.damage]
    out = {"file": str(log.path), "finished": log.finished, "stop_reason": log.stop_reason,
           "damage": damage,
           "duration_s": round(duration_s, 6), "messages": sum(r["count"] for r in rows),
           "run": run, "topics": rows,
           "rx_frames_by_id": {f"0x{k:03x}": v for k, v in sorted(frames.items())},
           "rx_rejected_by_fault": dict(rejected), "fault_events": dict(faults),
           "trips": trips,
           "state_transitions": transitions, "loop_timing": timing,
           "versions": log.metadata.get("rig.versions", {}),
           "provenance": typed_provenance(log.metadata.get("rig.provenance", {})),
           "attachments": log.attachments}
    if ranged:
        out["range_s"] = [round((lo - log.start_ns) * 1e-9, 9),
                          round((hi - log.start_ns) * 1e-9, 9)]
    if malformed_items:
        out["rx_malformed_items"] = malformed_items
    return out


def _floats(column):
    """A column as floats: an object column's values that are not numbers as NaN."""
    if column.dtype != object:
        return column.astype(float)
    return np.array([v if isinstance(v, (int, float)) and not isinstance(v, bool) else math.nan
                     for v in column.tolist()], dtype=float)


RUN_NUMBERS = ("rate_hz", "bus_load_percent", "transport_delay_s", "log_time_at_start_s")


def typed_run_metadata(run):
    """The run's metadata (MCAP keeps strings) with its numbers as numbers and its
    calibration record as an object; a value that does not parse stays the string it is."""
    out = {}
    for k, v in run.items():
        if k in RUN_NUMBERS and isinstance(v, str):
            try:
                x = float(v)
                v = x if math.isfinite(x) else v
            except ValueError:
                pass
        elif k == "calibration" and isinstance(v, str) and v.startswith("{"):
            try:
                v = json.loads(v)
            except ValueError:
                pass
        out[k] = v
    return out


def typed_provenance(prov):
    """rig.provenance as written (strings) back to its types: the dirty flag a truth
    value (None where unknown), the configuration hashes an object; a value that does not
    parse stays the string it is (a foreign log's metadata is read, never trusted)."""
    out = {}
    for k, v in prov.items():
        if k == "dirty" and v in ("true", "false", "unknown"):
            v = {"true": True, "false": False, "unknown": None}[v]
        elif k == "config_sha256" and isinstance(v, str) and v.startswith("{"):
            try:
                parsed = json.loads(v)
                v = parsed if isinstance(parsed, dict) else v
            except (ValueError, RecursionError):
                pass
        elif k in ("dut", "operator", "station") and v == "none":
            v = None
        out[k] = v
    return out


def _numbers(payload, keys):
    return all(isinstance(payload.get(k), (int, float)) and not isinstance(payload.get(k), bool)
               for k in keys)


def print_summary(s, out=None):
    w = (out or sys.stdout).write
    w(f"{s['file']}\n")
    if not s["finished"]:
        w(f"  UNFINISHED log: {s['stop_reason'] or 'no footer'}; read as far as complete\n")
    for d in s["damage"]:
        if "missing" in d:
            span = f" (from {d['from_s']:.3f} s to {d['to_s']:.3f} s of the log)" \
                if "from_s" in d else ""
            w(f"  GAP: {d['problem']}{span}\n")
        else:
            w(f"  DAMAGED at byte {d['offset']}: {d['problem']}; {d['bytes']} bytes skipped\n")
    run = s["run"]
    if run:
        w("  run: " + ", ".join(f"{k}={v}" for k, v in run.items()) + "\n")
    prov = s.get("provenance") or {}
    if prov:
        dirty = {True: " (tree dirty)", False: "", None: " (tree state unknown)"}.get(
            prov.get("dirty"), "")
        unit = ", ".join(f"{k} {prov[k]}" for k in ("dut", "operator", "station")
                         if prov.get(k))
        version = (s.get("versions") or {}).get("ehps-rig")
        commit = prov.get("commit")
        # an installed rig has no git tree: its version says which software it was
        software = " ".join(x for x in (f"ehps-rig {version}" if version else None,
                                        None if commit in (None, "unknown") else commit) if x)
        w(f"  software {software or 'unknown'}{'' if commit in (None, 'unknown') else dirty}"
          + (f"; {unit}" if unit else "") + "\n")
        files = prov.get("config_sha256")
        if isinstance(files, dict):
            for name, digest in files.items():
                w(f"  config {name} sha256 {digest}\n")
    if s.get("attachments"):
        w("  attached: " + ", ".join(f"{a['name']} ({a['bytes']} B)" for a in s["attachments"])
          + "\n")
    if "range_s" in s:
        w(f"  from {s['range_s'][0]:.3f} s to {s['range_s'][1]:.3f} s of the log:\n")
    w(f"  duration {s['duration_s']:.3f} s, {s['messages']} messages\n")
    w(f"  {'topic':<20} {'count':>9} {'rate/Hz':>10}\n")
    for t in s["topics"]:
        note = f"  (not decoded: {t['encoding']})" if "not_decoded" in t else ""
        note += f"  ({t['malformed']} malformed)" if t.get("malformed") else ""
        w(f"  {t['topic']:<20} {t['count']:>9} {t['rate_hz']:>10.1f}{note}\n")
    if s["rx_frames_by_id"]:
        w("  frames received: " + ", ".join(f"{k}: {v}" for k, v in s["rx_frames_by_id"].items())
          + "\n")
    rej = s["rx_rejected_by_fault"]
    w("  frames rejected: " + (", ".join(f"{k}: {v}" for k, v in rej.items()) if rej else "none")
      + "\n")
    fe = s["fault_events"]
    w("  faults: " + (", ".join(f"{k}: {v}" for k, v in fe.items()) if fe else "none")
      + " (receive)\n")
    trips = s.get("trips", [])
    w("  tripped safe: " + (", ".join(f"{tr['reason']} at {tr['t_s']:.3f} s" for tr in trips)
                            if trips else "never") + "\n")
    for tr in s["state_transitions"]:
        w(f"  state at {tr['t_s']:.3f} s: {tr['detail']}\n")
    lt = s["loop_timing"]
    if lt:
        c, late = lt["compute_us"], lt["lateness_us"]
        w(f"  loop: {lt['cycles']} cycles, compute p50 {c['p50']:.1f} us, p99 {c['p99']:.1f} us, "
          f"max {c['max']:.0f} us; lateness p50 {late['p50']:.1f} us, p99 {late['p99']:.1f} us, "
          f"max {late['max']:.0f} us; overruns {lt['overruns']}\n")


def write_csv(log, topic, out, start_ns=None, end_ns=None, progress=None):
    """One topic as CSV, streamed a chunk at a time: log_time_s, its fields, and beside a
    state its name (the DBC's value table: rig_state, rig_state_name). A number logged as
    null (non-finite) is an empty cell. progress(messages): called after each block."""
    from rig.logs.export import value_tables, with_value_names
    log = as_columns(log)
    ch = log.topic(topic)
    tables = value_tables(log)
    writer = csv.writer(out)
    writer.writerow(["log_time_s"] + with_value_names(ch.fields, tables))
    for b in log.blocks(ch.topic, None, start_ns, end_ns):
        cols = []
        for f in ch.fields:
            c = b.columns[f]
            raw = c.tolist()
            if c.dtype.kind == "f":
                cols.append(["" if x != x else x for x in raw])
            elif c.dtype == object:
                cols.append(["" if x is None else json.dumps(x) if isinstance(x, (list, dict))
                             else x for x in raw])
            else:
                cols.append(raw)
            if f in tables:
                table = tables[f]
                cols.append([table.get(x, "") if type(x) is int else "" for x in raw])
        times = [seconds_text(t) for t in b.t_ns.tolist()]
        writer.writerows(zip(times, *cols))
        if progress is not None:
            progress(len(b))


def signal(log, spec, start_ns=None, end_ns=None):
    """'topic.field' -> (t_s array from the log's start, values in display units, label),
    of [start_ns, end_ns] where given."""
    log = as_columns(log)
    t_ns, v, field, factor = _signal_column(log, spec, start_ns, end_ns)
    if not len(v):
        raise RigInputError(log.path, f"{spec}: topic {spec.rsplit('.', 1)[0]} has no "
                                      f"messages" + (" in the time range" if start_ns is not None
                                                     or end_ns is not None else ""))
    t = (t_ns - log.start_ns) * 1e-9
    return t, v.astype(float) * factor, axis_label(field)


def _signal_column(log, spec, start_ns=None, end_ns=None, blocks=False):
    """(t_ns, raw values, field, display factor) of 'topic.field' (or with blocks, an
    iterator of (t_ns, values) blocks in their place), refusing a field that holds no
    numbers."""
    log = as_columns(log)
    if "." not in spec:
        raise RigInputError(log.path, f"signal {spec!r} is not TOPIC.FIELD "
                                      f"(e.g. sensors.load_pressure_bar)")
    topic, name = spec.rsplit(".", 1)
    ch = log.topic(topic)
    found = resolve_field(ch.fields, name)
    if found is None:
        raise RigInputError(log.path, f"topic {ch.topic} has no field {name!r}; fields: "
                                      f"{', '.join(ch.fields)}")
    field, factor, unit = found

    def numbers(b):
        c = b.columns[field]
        if c.dtype == object:
            bad = next((x for x in c if x is not None), None)
            if bad is not None:
                raise RigInputError(log.path, f"{spec}: field {field} holds "
                                              f"{type(bad).__name__} values, not numbers")
            c = np.full(len(c), math.nan)
        return b.t_ns, c
    if blocks:
        return (numbers(b) for b in log.blocks(ch.topic, (field,), start_ns, end_ns)), \
            field, factor
    return (*numbers(log.read(ch.topic, (field,), start_ns, end_ns)), field, factor)


PLOT_COLUMNS = 2000     # a 10-inch figure at 110 dpi is 1100 pixels wide: room to spare


def decimated(log, spec, start_ns=None, end_ns=None, columns=PLOT_COLUMNS):
    """(t_s, values in display units, label, samples) of a signal over [start_ns, end_ns]
    (default: the whole log) decimated to `columns` pixel columns (M4: each column's
    first, lowest, highest and last sample; rig.logs.stream_stats), streamed: a day's
    plot reads like a minute's and holds as much."""
    from rig.logs.stream_stats import MinMaxColumns
    log = as_columns(log)
    it, field, factor = _signal_column(log, spec, start_ns, end_ns, blocks=True)
    lo = log.start_ns if start_ns is None else max(start_ns, log.start_ns)
    hi = log.end_ns if end_ns is None else min(end_ns, log.end_ns)
    acc = MinMaxColumns((lo - log.start_ns) * 1e-9, max(hi - log.start_ns, lo - log.start_ns)
                        * 1e-9, columns)
    for t_ns, v in it:
        acc.add((t_ns - log.start_ns) * 1e-9, v.astype(float))
    t, v = acc.points()
    if not acc.samples:
        raise RigInputError(log.path, f"{spec}: no samples to plot" +
                            (" in the time range" if start_ns is not None or end_ns is not None
                             else ""))
    return t, v * factor, axis_label(field), acc.samples


def case_title(log):
    """A plot's title from the run's configuration: what it can say of it (a title never
    fails a plot: a log without a readable configuration gets the scenario's name)."""
    try:
        ctrl = (log.config("bench.toml") or {}).get("controller", {})
    except RigInputError:
        ctrl = {}
    run = log.metadata.get("rig.run", {})
    parts = [str(run.get("scenario", ""))]
    if isinstance(ctrl, dict) and ctrl:
        if ctrl.get("mode") == "open_centre":
            parts.append("open-centre system")
        else:
            pf = ctrl.get("prefilter")
            hz = ctrl.get("prefilter_break_hz")
            hz = f"{hz:g} Hz" if isinstance(hz, (int, float)) else "a"
            pf_text = {"lowpass": f"{hz} low-pass pre-filter",
                       "open_centre": "open-centre pre-filter",
                       "none": "no pre-filter"}.get(pf, str(pf))
            parts.append(f"closed-centre, {pf_text}, {ctrl.get('boost_curve')} boost curve")
    return " — ".join(p for p in parts if p)


def plot(log, specs, out_png, title=None, start_ns=None, end_ns=None):
    """The signals one above another over [start_ns, end_ns] (default: the whole log),
    each decimated to the figure's pixel columns (`decimated`)."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    log = as_columns(log)
    series = [decimated(log, s, start_ns, end_ns) for s in specs]
    fig, axes = plt.subplots(len(series), 1, sharex=True, figsize=(10, 2.4 * len(series) + 0.8),
                             squeeze=False)
    for ax, spec, (t, v, label, _) in zip(axes[:, 0], specs, series):
        ax.plot(t, v, lw=0.8, label=spec)
        ax.set_ylabel(label)
        ax.grid(True, alpha=0.3)
        # the legend where the data leave room, never over the run's last peak
        ax.legend(loc="best", fontsize=8, framealpha=0.8)
    axes[-1, 0].set_xlabel("time [s]")
    fig.suptitle(title or f"{log.path.name}: {case_title(log)}", fontsize=10, wrap=True)
    fig.tight_layout()
    save_figure(fig, out_png, "-o", dpi=110)
    plt.close(fig)


def load_for(path, everything=False):
    """Open a log for columnar, streamed reads (rig.logs.columns): nothing is decoded until
    a summary, export, plot or analysis asks for its topics. (`everything` is kept for
    callers of the dict reader's time; the columns read what is asked either way.)"""
    from rig.logs.columns import open_log
    return open_log(path)


def time_arg(log, text, what):
    """A --from / --to time as a log time (ns): seconds from the log's start (`12.5`), or a
    UTC date and time (`2026-12-24T10:15:00Z`, through the run's start_utc); None for
    None."""
    if text is None:
        return None
    log = as_columns(log)
    try:
        x = float(text)
    except ValueError:
        x = None
    if x is not None:
        if not math.isfinite(x) or abs(x) > 1e9:
            raise RigInputError(what, f"{text!r} is not a time in the log (seconds from its "
                                      f"start, or a UTC time)")
        return log.start_ns + int(round(x * 1e9))
    import datetime

    from rig.logs.channels import date_offset_ns
    try:
        when = datetime.datetime.fromisoformat(text.replace("Z", "+00:00"))
    except ValueError:
        raise RigInputError(what, f"{text!r} is neither seconds from the log's start nor a "
                                  f"UTC time (2026-12-24T10:15:00Z)") from None
    if when.tzinfo is None:
        raise RigInputError(what, f"{text!r}: a UTC time needs its zone (Z or +00:00)")
    offset = date_offset_ns(log)
    if offset is None:
        raise RigInputError(what, "the log does not record its wall-clock start "
                                  "(rig.run start_utc): give seconds from its start")
    epoch = datetime.datetime(1970, 1, 1, tzinfo=datetime.UTC)
    return (when - epoch) // datetime.timedelta(microseconds=1) * 1000 - offset


def article_plot(log, name, out_png):
    """A plot the log's article declares (PLOTS = {name: "module:function"} in one of its
    packages; function(log, out_png)), or RigInputError naming the ones it has."""
    import importlib

    from rig.config.articles import article, known_articles
    run = log.metadata.get("rig.run", {})
    who = run.get("article") if isinstance(run, dict) else None
    if who not in known_articles():
        raise RigInputError(log.path, f"the log names no known article (rig.run.article = "
                                      f"{who!r}): no article's plots for it")
    plots = article(who, str(log.path)).plots
    if name not in plots:
        have = [f"--{n}" for n in sorted(plots)] or ["none"]
        raise RigInputError(log.path, f"--{name}: a plot of another article; article {who} "
                                      f"has {', '.join(have)}")
    module, _, function = plots[name].partition(":")
    getattr(importlib.import_module(module), function)(log, out_png)


def oscillation_report(log, spec, threshold=None, start_ns=None, end_ns=None):
    t, v, label = signal(log, spec, start_ns, end_ns)
    if len(t) < 32:
        raise RigInputError(log.path, f"{spec}: too few samples for an oscillation analysis")
    if not t[-1] > t[0] or np.any(np.diff(t) < 0):
        raise RigInputError(log.path, f"{spec}: its samples do not move forward in time (a "
                                      f"log of one instant, or out of order): no sample rate")
    rate = (len(t) - 1) / (t[-1] - t[0])
    from rig.logs.signals import OSCILLATION_HIGHPASS_HZ
    if rate <= 4 * OSCILLATION_HIGHPASS_HZ:
        raise RigInputError(log.path, f"{spec}: sampled at {rate:.3g} Hz, too slowly for the "
                                      f"{OSCILLATION_HIGHPASS_HZ:g} Hz high-pass of the measure")
    if not np.isfinite(v).all():
        raise RigInputError(log.path, f"{spec}: the signal has undefined (null) samples")
    if threshold is None:
        threshold = 0.01 * float(np.ptp(v)) if np.ptp(v) > 0 else 1e-12
    from rig.logs.signals import oscillation_events
    return {"signal": spec, "label": label, "threshold": threshold,
            "events": oscillation_events(t, v, rate, threshold)}


def step_report(log, spec, t_step=None, start_ns=None, end_ns=None):
    from rig.logs.signals import step_response
    t, v, label = signal(log, spec, start_ns, end_ns)
    try:
        r = step_response(t, v, t_step)
    except ValueError as exc:
        raise RigInputError(log.path, f"{spec}: {exc}") from None
    return dict(r, signal=spec, label=label)


def compare_table(a, b):
    """Two runs side by side, as data: each run's file and case, and rows (measure, a, b):
    loop timing, faults, and the oscillation and range of the main signals."""
    sa, sb = summarize(a), summarize(b)
    rows = [("duration [s]", sa["duration_s"], sb["duration_s"]),
            ("finished", sa["finished"], sb["finished"]),
            ("messages", sa["messages"], sb["messages"]),
            ("fault events", sum(sa["fault_events"].values()), sum(sb["fault_events"].values())),
            ("frames rejected", sum(sa["rx_rejected_by_fault"].values()),
             sum(sb["rx_rejected_by_fault"].values()))]
    for key in ("p50", "p99"):
        rows.append((f"compute {key} [us]", sa["loop_timing"].get("compute_us", {}).get(key),
                     sb["loop_timing"].get("compute_us", {}).get(key)))
    # every measurement both runs have (of any article), and the oscillation of each
    # pressure among them: episodes above 1 bar of envelope, the measure of the
    # closed-centre paper's four cases (rig.logs.signals)
    fields_b = set(b.topic("sensors").fields)
    shared = [f for f in a.topic("sensors").fields if f in fields_b and f != "cycle"]
    for field in shared:
        va, vb = signal(a, f"sensors.{field}")[1], signal(b, f"sensors.{field}")[1]
        rows.append((f"{axis_label(field)} max |x|", float(np.nanmax(np.abs(va))),
                     float(np.nanmax(np.abs(vb)))))
    for field in (f for f in shared if unit_suffix(f) == "_pa"):
        spec, label = f"sensors.{field}", axis_label(field)
        try:
            oa, ob = oscillation_report(a, spec, 1.0), oscillation_report(b, spec, 1.0)
        except RigInputError:           # too short, or undefined samples: no such figure
            continue
        rows.append((f"{label} oscillation episodes", len(oa["events"]), len(ob["events"])))
        rows.append((f"{label} peak envelope",
                     max([e["envelope_rms"] for e in oa["events"]] or [0]),
                     max([e["envelope_rms"] for e in ob["events"]] or [0])))
    return {"a": {"file": str(a.path), "case": case_title(a)},
            "b": {"file": str(b.path), "case": case_title(b)},
            "rows": [{"measure": name, "a": x, "b": y} for name, x, y in rows]}


def compare(a, b, out=None):
    """compare_table as text: a column per run, wide enough for its file name and values;
    each run's case on a line of its own, whole."""
    w = (out or sys.stdout).write
    table = compare_table(a, b)

    def text(v):
        return f"{v:.3f}" if isinstance(v, float) else str(v)
    rows = [(r["measure"], text(r["a"]), text(r["b"])) for r in table["rows"]]
    names = (Path(table["a"]["file"]).name, Path(table["b"]["file"]).name)
    w0 = max(len(r[0]) for r in rows)
    wa = max([len(names[0])] + [len(r[1]) for r in rows])
    wb = max([len(names[1])] + [len(r[2]) for r in rows])
    w(f"{'':<{w0}}  {names[0]:>{wa}}  {names[1]:>{wb}}\n")
    for r in rows:
        w(f"{r[0]:<{w0}}  {r[1]:>{wa}}  {r[2]:>{wb}}\n")
    w(f"case of {names[0]}: {table['a']['case']}\n")
    w(f"case of {names[1]}: {table['b']['case']}\n")


def plot_compare(a, b, specs, out_png):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, axes = plt.subplots(len(specs), 1, sharex=True, figsize=(10, 2.4 * len(specs) + 0.8),
                             squeeze=False)
    for ax, spec in zip(axes[:, 0], specs):
        for log, style in ((a, "-"), (b, "--")):
            t, v, label = signal(log, spec)
            ax.plot(t, v, style, lw=0.8, label=f"{log.path.name}")
        ax.set_ylabel(label)
        ax.grid(True, alpha=0.3)
        ax.legend(loc="best", fontsize=8, framealpha=0.8)
    axes[-1, 0].set_xlabel("time [s]")
    # one line per run: the two cases side by side do not fit one line of a 10-inch figure
    fig.suptitle(f"{a.path.name} (solid): {case_title(a)}\n"
                 f"{b.path.name} (dashed): {case_title(b)}", fontsize=9)
    fig.tight_layout()
    save_figure(fig, out_png, "-o", dpi=110)
    plt.close(fig)
