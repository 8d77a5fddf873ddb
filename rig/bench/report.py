"""A bench test's outputs from its record (rig.bench.record): JUnit XML, and a self-contained
HTML report (inline CSS, each step's plot an inline PNG: no network, one file to mail or
archive) with the verdict, the unit's traceability and a table of every measure.

Pure: record (and PNG bytes) in, text out; rig.bench.record writes the files.
"""
import base64
import html
import io
import xml.etree.ElementTree as ET

OUTCOME_CLASS = {"pass": "pass", "fail": "fail", "error": "fail", "aborted": "warn",
                 "not run": "skip"}


def junit(record):
    """JUnit XML: one test case per measure (classname: the step), one per step without
    measures; a failed measure is a failure, a step that could not run its measures (or a
    measure that could not be computed) an error, a step not run skipped. Well-formed
    whatever the names hold: a character XML 1.0 cannot carry is replaced (U+FFFD)."""
    from rig.outputs import xml_text
    cases = []
    for s in record["steps"]:
        items = s["measures"] or [None]
        for m in items:
            name = m["name"] if m else s["name"]
            case = ET.Element("testcase", classname=s["name"], name=name)
            outcome = m["outcome"] if m else s["outcome"]
            if s["outcome"] == "error":        # the step vouches for none of its measures
                own = m["reason"] if m and m["outcome"] == "error" else None
                ET.SubElement(case, "error", message=own or s["reason"] or "error")
            elif s["outcome"] in ("not run", "aborted") and outcome in ("not run", "aborted"):
                ET.SubElement(case, "skipped", message=s["outcome"])
            elif outcome != "pass":
                if m:
                    msg = (f"{m['name']} = {_value(m)} outside {m['limit_text']}")
                else:
                    msg = s["reason"] or outcome
                ET.SubElement(case, "failure", message=msg)
            cases.append(case)
    suite = ET.Element("testsuite", name=record["plan"]["name"], tests=str(len(cases)),
                       failures=str(sum(c.find("failure") is not None for c in cases)),
                       errors=str(sum(c.find("error") is not None for c in cases)),
                       skipped=str(sum(c.find("skipped") is not None for c in cases)),
                       timestamp=record["start_utc"] or "",
                       hostname=record["station"] or "")
    props = ET.SubElement(suite, "properties")
    for k in ("dut", "operator", "station", "mode", "verdict"):
        ET.SubElement(props, "property", name=k, value=str(record[k]))
    for k in ("run_id", "rework"):
        if record.get(k):
            ET.SubElement(props, "property", name=k, value=record[k])
    for o in record.get("overrides", []):
        ET.SubElement(props, "property", name="set", value=o)
    for s in record["steps"]:
        for o in s.get("set", []):
            ET.SubElement(props, "property", name=f"set ({s['name']})", value=o)
        for c in s.get("safety_changes", []):
            ET.SubElement(props, "property", name=f"{c['how']} ({s['name']})",
                          value=f"{c['key']}: {c['shipped']!r} -> {c['effective']!r}")
        if s.get("config_effective_sha256"):
            ET.SubElement(props, "property", name=f"config_effective_sha256 ({s['name']})",
                          value=s["config_effective_sha256"])
    dev = record.get("deviation")
    if dev:
        ET.SubElement(props, "property", name="deviation", value=dev["reason"])
        for c in dev["loosened"]:
            ET.SubElement(props, "property", name=f"loosened ({c['step']})",
                          value=f"{c['key']}: {c['shipped']!r} -> {c['effective']!r}")
    ET.SubElement(props, "property", name="commit", value=str(record["software"]["commit"]))
    suite.extend(cases)
    for element in suite.iter():      # ElementTree escapes &, <, >, but writes these raw
        element.attrib = {k: xml_text(v) for k, v in element.attrib.items()}
    return ET.tostring(suite, encoding="unicode", xml_declaration=True) + "\n"


def loop_text(loop):
    """A step's loop figures in a line: cycles, skipped deadlines, lateness and compute
    p99, faults by kind."""
    def us(x):
        return "-" if x is None else f"{1e6 * x:.0f} us"
    faults = ", ".join(f"{k} {n}" for k, n in loop["faults_by_kind"].items()) or "none"
    return (f"{loop['cycles']} cycles, {loop['skipped']} deadlines skipped "
            f"({loop['skipped_percent']:.3g} %), lateness p99 {us(loop['lateness_p99_s'])}, "
            f"compute p99 {us(loop['compute_p99_s'])}, frames lost {loop['lost_frames']}, "
            f"faults: {faults}")


def _value(m):
    v = m["value"]
    if v is None:
        return "none" + (f" ({m['reason']})" if m.get("reason") else "")
    return f"{v:.4g}" if isinstance(v, float) else str(v)


CSS = """
body{font:14px/1.4 system-ui,sans-serif;margin:24px;color:#222;max-width:1100px}
h1{font-size:22px;margin:0 0 4px} h2{font-size:17px;margin:24px 0 6px}
.verdict{display:inline-block;padding:6px 18px;font-size:20px;font-weight:bold;
  border-radius:4px;color:#fff;margin:8px 0}
.pass .verdict,.verdict.pass{background:#1b7f3b} .verdict.fail{background:#b3261e}
.verdict.warn{background:#a86b00} .verdict.skip{background:#777}
table{border-collapse:collapse;margin:6px 0 12px;width:100%}
th,td{border:1px solid #ccc;padding:3px 8px;text-align:left;vertical-align:top}
th{background:#f2f2f2} td.pass{color:#1b7f3b;font-weight:bold}
td.fail{color:#b3261e;font-weight:bold} td.warn{color:#a86b00} td.skip{color:#777}
.meta td:first-child{width:200px;color:#555} img{max-width:100%;border:1px solid #ddd}
.deviation{border:2px solid #a86b00;background:#fff4e0;padding:6px 12px;margin:6px 0}
code{font-size:12px}
"""


def _e(x):
    return html.escape("" if x is None else str(x))


def report_html(record, plots):
    """The report: plots is {step name: PNG bytes} (a step without one has no figure)."""
    v = record["verdict"]
    sw = record["software"]
    dirty = {True: " (tree dirty)", False: "", None: " (tree state unknown)"}[sw["dirty"]]
    rows = [("unit (DUT)", record["dut"]), ("operator", record["operator"]),
            ("station", record["station"]), ("mode", record["mode"]),
            ("article", record["article"]), ("start (UTC)", record["start_utc"]),
            ("end (UTC)", record["end_utc"]),
            ("software", f"{sw['commit']}{dirty}, ehps-rig {sw['ehps_rig']}, "
                         f"OpenHTF {sw['openhtf']}"),
            ("plan", f"{record['plan']['file']} (sha256 {record['plan']['sha256']})")]
    if record.get("run_id"):
        rows.insert(0, ("run", record["run_id"]))
    if record.get("rework"):
        rows.insert(1, ("rework (why the unit came back)", record["rework"]))
    hashes = [f"{i}. {s['config_effective_sha256']}" for i, s in
              enumerate(record["steps"], 1) if s.get("config_effective_sha256")]
    if hashes:
        rows.append(("effective configuration of each step (sha256)", "; ".join(hashes)))
    cal = record["calibration"]["at_end"]
    rows.append(("calibration", "none" if cal is None else
                 ", ".join(f"{n}: offset {e['offset']:.6g}, gain {e['gain']:.6g}"
                           for n, e in cal["signals"].items())))
    out = io.StringIO()
    w = out.write
    w("<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\">"
      f"<title>{_e(record['plan']['name'])}: {_e(record['dut'])} "
      f"{_e(v.upper() + (' with deviation' if record.get('deviation') else ''))}</title>"
      f"<style>{CSS}</style></head><body>\n")
    w(f"<h1>{_e(record['plan']['name'])}</h1>\n<div>{_e(record['plan']['description'])}</div>\n")
    dev = record.get("deviation")
    shown = v.upper() + (" with deviation" if dev else "")
    w(f"<div id=\"verdict\" class=\"verdict {OUTCOME_CLASS[v]}\">{_e(shown)}</div>\n")
    if dev:
        w("<div id=\"deviation\" class=\"deviation\"><b>Deviation:</b> "
          f"{_e(dev['reason'])}<ul>" + "".join(
              f"<li>{_e(c['step'])}: <code>{_e(c['key'])}</code> loosened from "
              f"{_e(repr(c['shipped']))} to {_e(repr(c['effective']))}</li>"
              for c in dev["loosened"]) + "</ul></div>\n")
    changes = [("(every step)", o) for o in record.get("overrides", [])] + \
        [(s["name"], o) for s in record["steps"] for o in s.get("set", [])]
    safety = [(s["name"], c) for s in record["steps"] for c in s.get("safety_changes", [])]
    if changes:
        w("<div id=\"changes\"><b>Changed from the shipped configuration:</b><ul>"
          + "".join(f"<li>{_e(where)}: <code>{_e(o)}</code></li>" for where, o in changes)
          + "".join(f"<li>{_e(where)}: safety setting <code>{_e(c['key'])}</code> "
                    f"{_e(c['how'])} ({_e(repr(c['shipped']))} to "
                    f"{_e(repr(c['effective']))})</li>" for where, c in safety)
          + "</ul></div>\n")
    w("<table class=\"meta\">" + "".join(f"<tr><td>{_e(k)}</td><td>{_e(x)}</td></tr>"
                                        for k, x in rows) + "</table>\n")
    w("<h2>Steps</h2>\n<table id=\"steps\"><tr><th>#</th><th>step</th><th>kind</th>"
      "<th>outcome</th><th>final state</th><th>log</th><th>reason</th></tr>\n")
    for i, s in enumerate(record["steps"], 1):
        w(f"<tr><td>{i}</td><td>{_e(s['name'])}</td><td>{_e(s['kind'])}</td>"
          f"<td class=\"{OUTCOME_CLASS[s['outcome']]}\">{_e(s['outcome'].upper())}</td>"
          f"<td>{_e(s['final_state'])}</td><td><code>{_e(s['log'])}</code></td>"
          f"<td>{_e(s['reason'])}</td></tr>\n")
    w("</table>\n")
    for i, s in enumerate(record["steps"], 1):
        w(f"<h2>{i}. {_e(s['name'])} — <span class=\"{OUTCOME_CLASS[s['outcome']]}\">"
          f"{_e(s['outcome'].upper())}</span></h2>\n")
        if s.get("instruction"):
            w(f"<div>operator: {_e(s['instruction'])}</div>\n")
        if s.get("tare_offsets"):
            w("<div>tared: " + ", ".join(f"{_e(n)} offset {o:.6g}"
                                         for n, o in s["tare_offsets"].items()) + "</div>\n")
        if s.get("loop"):
            w(f"<div class=\"loop\">loop: {_e(loop_text(s['loop']))}</div>\n")
        if s["measures"]:
            w("<table><tr><th>measure</th><th>value</th><th>limit</th><th>outcome</th></tr>\n")
            for m in s["measures"]:
                w(f"<tr><td>{_e(m['name'])}</td><td>{_e(_value(m))}</td>"
                  f"<td>{_e(m['limit_text'])}</td><td class=\"{OUTCOME_CLASS[m['outcome']]}\">"
                  f"{_e(m['outcome'].upper())}</td></tr>\n")
            w("</table>\n")
        png = plots.get(s["name"])
        if png:
            w(f"<img alt=\"{_e(s['name'])}\" src=\"data:image/png;base64,"
              f"{base64.b64encode(png).decode()}\">\n")
    w("</body></html>\n")
    return out.getvalue()


def step_plot(log, specs, title):
    """PNG bytes of a step's signals against time (rig.logs.inspect.signal specs)."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from rig.errors import RigInputError
    from rig.logs.inspect import decimated
    from rig.outputs import quiet_glyphs
    series = []
    for spec in specs:
        try:       # decimated to the figure's pixels: a soak's step plots like a minute's
            series.append((spec,) + decimated(log, spec)[:3])
        except RigInputError:
            continue          # a signal this log lacks: the others are plotted
    if not series:
        return None
    fig, axes = plt.subplots(len(series), 1, sharex=True, figsize=(9, 1.9 * len(series) + 0.7),
                             squeeze=False)
    for ax, (_spec, t, v, label) in zip(axes[:, 0], series):
        ax.plot(t, v, lw=0.8)
        ax.set_ylabel(label, fontsize=8)
        ax.grid(True, alpha=0.3)
    axes[-1, 0].set_xlabel("time [s]")
    fig.suptitle(title, fontsize=10)
    buf = io.BytesIO()
    with quiet_glyphs():             # a step's name in a script the fonts lack: boxes
        fig.tight_layout()
        fig.savefig(buf, format="png", dpi=80)
    plt.close(fig)
    return buf.getvalue()
