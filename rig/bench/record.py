"""A test run's record and folder: the record (strict JSON) built from OpenHTF's test record
and what the runner saw, the folder's files (record.json, junit.xml, report.html), the
verdict and its exit status.
"""
import datetime
from dataclasses import dataclass
from pathlib import Path

from rig.bench.plan import UTC, _slug, effective_sha256, plot_specs
from rig.errors import RigInputError
from rig.results.record_in import expected_verdict, folder_artifacts, measure_unit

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
    from rig.provenance import installed_version
    return installed_version(dist) or "not installed"


def build_record(runner, tr):
    """The run's record (a strict-JSON dict) from OpenHTF's test record `tr` and what the
    runner saw of each step."""
    from rig.provenance import provenance
    from rig.strict_json import clean
    by_name = {p.name: p for p in tr.phases}
    steps = []
    configs = {}
    for st in runner.plan.steps:
        s = st.spec
        run = runner.runs.get(st.index)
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
            item = {"name": m.key, "measure": m.measure, "args": m.args,
                    "unit": measure_unit(m.measure), "limit": m.limit(),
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
            invalid = invalid_loop(run.loop, runner.plan.file.max_skipped_percent,
                                   runner.plan.file.max_lost_frames)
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
    verdict = expected_verdict([r["outcome"] for r in steps], runner.aborted,
                               tr.outcome.name)
    prov = provenance(runner.plan.steps[0].setup, **runner.unit)
    rec = {"record": "ehps-rig bench test", "run_id": runner.run_id, "plan": {"name": runner.plan.file.name,
                                                   "description": runner.plan.file.description,
                                                   "file": str(runner.plan.path),
                                                   "sha256": runner.plan.sha256},
           "mode": "sim" if runner.plan.sim else "bench",
           "article": runner.plan.steps[0].setup.article_name,
           "dut": runner.dut, "operator": runner.operator_name, "station": runner.station,
           "start_utc": runner.start_utc, "end_utc": runner.end_utc,
           "software": {"commit": prov["commit"], "dirty": prov["dirty"],
                        "ehps_rig": _version("ehps-rig"), "openhtf": _version("openhtf")},
           "config_sha256": dict(sorted(configs.items())),
           "overrides": list(runner.plan.overrides),
           "bench_io_waiver": runner.plan.steps[0].setup.bench.safety_io_waiver,
           "deviation": None if runner.plan.deviation is None else {
               "reason": runner.plan.deviation,
               "loosened": [{"step": st.spec.name, "key": k, "shipped": a,
                             "effective": b} for st in runner.plan.steps
                            for k, a, b, how in st.safety_changes if how == "loosened"]},
           "calibration": {"at_start": _cal(runner.calibration_start),
                           "at_end": _cal(runner.calibration)},
           "openhtf": {"outcome": tr.outcome.name, "dut_id": tr.dut_id,
                       "station_id": tr.station_id,
                       "start_time_millis": tr.start_time_millis,
                       "end_time_millis": tr.end_time_millis},
           "rework": runner.rework,
           "aborted": runner.aborted,
           # every file of the run's folder as the run left it (its logs, the tare's
           # calibration): what an import into the results store checks them against
           "artifacts": folder_artifacts(runner.out),
           "steps": steps, "verdict": verdict}
    return clean(rec)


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


def write_outputs(plan, record, out, runs=None):
    """record.json, junit.xml and report.html in the run's folder, each complete or not
    at all. runs: the PlanRunner's {step index: StepRun}, whose logs are read already."""
    from rig.bench.report import junit, report_html, step_plot
    from rig.logs.columns import open_log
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
                log = log or open_log(out / row["log"])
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


def exit_status(verdict):
    """0 pass, 1 fail (a unit out of its limits), 3 error or aborted (an invalid test, a
    step that could not run, a plan stopped: the rig left safe, the unit not judged); bad
    input is 2, before anything runs."""
    return EXIT_STATUS[verdict]
