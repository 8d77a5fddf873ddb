"""The figures of a lab's results: yield per plan, station and day, and a measure's trend
against its limits (mean, sigma, Cpk, Ppk). Pure: rows in, figures out.

Yield, as a production line counts it, over units (serials), not runs:
- a unit's runs of a plan are its attempts; only judged runs (pass or fail) count: an
  error or abort tested nothing of the unit (the rig was not fit, or the run was stopped);
- a unit belongs to the plan, station and UTC day of its first judged run;
- first-pass yield: the share of those units whose first judged run passed;
- final yield: the share whose last judged run passed (a retest after rework).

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


def unit_histories(rows):
    """{(dut, plan): [runs in order]} of rows ordered by start (rig.results.store
    ResultsStore.yield_rows)."""
    out = {}
    for r in rows:
        out.setdefault((r["dut"], r["plan_name"]), []).append(r)
    return out


def yields(rows, station=None, since=None, until=None):
    """[{plan, station, day, units, first_pass, final_pass, first_pass_yield, final_yield,
    retested, with_deviation, not_judged}] per plan, station and day of the units' first
    judged runs, those filtered by station and time (since <= t < until)."""
    groups = {}
    for (_dut, plan), history in unit_histories(rows).items():
        judged = [r for r in history if r["verdict"] in JUDGED]
        first = judged[0] if judged else history[0]
        if station is not None and first["station"] != station or \
                since is not None and first["start_utc"] < since or \
                until is not None and first["start_utc"] >= until:
            continue
        key = (plan, first["station"], first["start_utc"].date().isoformat())
        g = groups.setdefault(key, {"plan": key[0], "station": key[1], "day": key[2],
                                    "units": 0, "first_pass": 0, "final_pass": 0,
                                    "retested": 0, "with_deviation": 0, "not_judged": 0})
        if not judged:
            g["not_judged"] += 1
            continue
        g["units"] += 1
        g["first_pass"] += first["verdict"] == "pass"
        g["final_pass"] += judged[-1]["verdict"] == "pass"
        g["retested"] += len(judged) > 1
        g["with_deviation"] += any(r["deviation"] for r in judged)
    out = []
    for key in sorted(groups):
        g = groups[key]
        n = g["units"]
        g["first_pass_yield"] = g["first_pass"] / n if n else None
        g["final_yield"] = g["final_pass"] / n if n else None
        out.append(g)
    return out


def capability(x, lo, hi):
    """{n, mean, sigma, sigma_within, cpk, ppk} of values x against limits lo, hi (either
    None: one-sided); a figure that cannot be had (too few values, no spread, no limit) is
    None."""
    x = np.asarray(x, dtype=float)
    n = len(x)
    out = {"n": n, "lo": lo, "hi": hi, "mean": float(x.mean()) if n else None,
           "sigma": None, "sigma_within": None, "cpk": None, "ppk": None}
    if n < 2:
        return out
    s = float(x.std(ddof=1))
    within = float(np.abs(np.diff(x)).mean() / D2)
    out["sigma"], out["sigma_within"] = s, within
    mean = out["mean"]

    def index(sigma):
        if sigma <= 0.0 or (lo is None and hi is None):
            return None
        sides = [(hi - mean) if hi is not None else math.inf,
                 (mean - lo) if lo is not None else math.inf]
        return min(sides) / (3.0 * sigma)
    out["cpk"], out["ppk"] = index(within), index(s)
    return out


def trend(rows):
    """A measure's trend from its rows in order (rig.results.store trend_rows): the values
    with their limits, the figures overall and per segment of equal limits, and how many
    runs had no value."""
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
