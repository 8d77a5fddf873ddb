"""The figures of a lab's results: yield per plan, station and day, and a measure's trend
against its limits (mean, sigma, Cpk, Ppk). Pure: rows in, figures out.

Yield, as a production line counts it, over units (serials), not runs:
- a unit's runs of a plan are its attempts; a judged run is one that passed or failed, or
  was aborted after a measure out of its limits (a failure an abort does not undo); an
  error (an invalid test, a rig fault) or an abort with nothing out of limits tested
  nothing of the unit;
- a unit belongs to the plan, mode (bench or sim), station and UTC day of its first
  judged run;
- first-pass yield: the share of those units whose first judged run passed;
- final yield: the share whose last judged run passed (a retest after rework);
- first-run yield, the strict first-time-through figure: the share of all the group's units
  (those with no judged run too) whose very first run, whatever it was, passed; a unit whose
  failing run was aborted or erred and then passed a retest counts against it.

Capability, for individual values (AIAG SPC):
- Ppk = min(USL - mean, mean - LSL) / (3 s), s the sample standard deviation (overall);
- Cpk the same with the within sigma, the average moving range over d2 = 1.128 (the
  short-term spread, which a drift between runs does not widen).
A one-sided limit gives the one side. Each span of runs with the same limits is its own
segment: a limit changed in the plan starts a new one.
"""
import math

import numpy as np

JUDGED = ("pass", "fail")
D2 = 1.128          # d2 of a moving range of 2 (the control-chart constant)
# fewer values than this give a capability index too rough to act on (the usual guidance
# asks 25-30 for a preliminary study, 100 for a capability study)
FEW = 25


def unit_histories(rows):
    """{(dut, plan): [runs in order]} of rows ordered by start (rig.results.store
    ResultsStore.yield_rows)."""
    out = {}
    for r in rows:
        out.setdefault((r["dut"], r["plan_name"]), []).append(r)
    return out


def yield_outcome(run):
    """pass, fail, or None (not judged) of one run for the yield."""
    if run["verdict"] in JUDGED:
        return run["verdict"]
    if run["verdict"] == "aborted" and run["failed_measures"]:
        return "fail"
    return None


def yields(rows, station=None, since=None, until=None):
    """[{plan, mode, station, day, units, first_pass, final_pass, first_run_pass,
    first_pass_yield, final_yield, first_run_yield, retested, with_deviation, not_judged,
    runs_not_judged}] per plan, mode, station and day of the units' first judged runs,
    those filtered by station and time (since <= t < until)."""
    groups = {}
    for (_dut, plan), history in unit_histories(rows).items():
        judged = [(r, o) for r in history if (o := yield_outcome(r)) is not None]
        first = judged[0][0] if judged else history[0]
        if station is not None and first["station"] != station or \
                since is not None and first["start_utc"] < since or \
                until is not None and first["start_utc"] >= until:
            continue
        key = (plan, first["mode"], first["station"], first["start_utc"].date().isoformat())
        g = groups.setdefault(key, {"plan": key[0], "mode": key[1], "station": key[2],
                                    "day": key[3], "units": 0, "first_pass": 0,
                                    "final_pass": 0, "first_run_pass": 0, "retested": 0,
                                    "with_deviation": 0, "not_judged": 0,
                                    "runs_not_judged": 0})
        g["runs_not_judged"] += len(history) - len(judged)
        g["first_run_pass"] += history[0]["verdict"] == "pass"
        if not judged:
            g["not_judged"] += 1
            continue
        g["units"] += 1
        g["first_pass"] += judged[0][1] == "pass"
        g["final_pass"] += judged[-1][1] == "pass"
        g["retested"] += len(judged) > 1
        g["with_deviation"] += any(r["deviation"] for r, _ in judged)
    out = []
    for key in sorted(groups):
        g = groups[key]
        n = g["units"]
        g["first_pass_yield"] = g["first_pass"] / n if n else None
        g["final_yield"] = g["final_pass"] / n if n else None
        every = n + g["not_judged"]
        g["first_run_yield"] = g["first_run_pass"] / every
        out.append(g)
    return out


def capability(x, lo, hi):
    """{n, mean, sigma, sigma_within, cpk, ppk, few} of values x against limits lo, hi
    (either None: one-sided); a figure that cannot be had (too few values, no spread, no
    limit) is None; few: under FEW values, where an index is a rough estimate."""
    x = np.asarray(x, dtype=float)
    n = len(x)
    out = {"n": n, "lo": lo, "hi": hi, "mean": float(x.mean()) if n else None,
           "sigma": None, "sigma_within": None, "cpk": None, "ppk": None, "few": n < FEW}
    if n < 2:
        return out
    s = float(x.std(ddof=1))
    within = float(np.abs(np.diff(x)).mean() / D2)
    out["sigma"], out["sigma_within"] = s, within
    mean = out["mean"]

    def index(sigma):
        # a spread at the floating point's resolution is none (every value the same)
        if sigma <= 1e-12 * max(1.0, abs(mean)) or (lo is None and hi is None):
            return None
        sides = [(hi - mean) if hi is not None else math.inf,
                 (mean - lo) if lo is not None else math.inf]
        return min(sides) / (3.0 * sigma)
    out["cpk"], out["ppk"] = index(within), index(s)
    return out


def one_per_unit(rows, which):
    """Of each unit's rows (in order), its first or last: a retested unit counts once."""
    seen = {}
    for r in rows:
        if which == "last" or r["dut"] not in seen:
            seen[r["dut"]] = r
    keep = {id(r) for r in seen.values()}
    return [r for r in rows if id(r) in keep]


def trend(rows, per_unit=None):
    """A measure's trend from its rows in order (rig.results.store trend_rows): the values
    with their limits, the figures overall and per segment of equal limits, and how many
    runs had no value. per_unit "first" or "last": one value per unit (its first test, or
    its last after any retest); None: every run's."""
    if per_unit is not None:
        rows = one_per_unit([r for r in rows if r["value"] is not None], per_unit)
    points = [r for r in rows if r["value"] is not None]
    values = [r["value"] for r in points]
    segments = []
    for i, r in enumerate(points):
        lim = (r["limit_lo"], r["limit_hi"])
        if not segments or segments[-1]["limits"] != lim:
            segments.append({"limits": lim, "first": i, "values": []})
        segments[-1]["values"].append(r["value"])
    overall = capability(values, None, None)
    return {"n": len(points), "missing": len(rows) - len(points),
            "mean": overall["mean"], "sigma": overall["sigma"],
            "segments": [dict(capability(s["values"], *s["limits"]), first=s["first"],
                              last=s["first"] + len(s["values"]) - 1)
                         for s in segments],
            "points": [{"run_id": r["run_id"], "start_utc": r["start_utc"], "dut": r["dut"],
                        "value": r["value"], "lo": r["limit_lo"], "hi": r["limit_hi"],
                        "outcome": r["outcome"]} for r in points]}
