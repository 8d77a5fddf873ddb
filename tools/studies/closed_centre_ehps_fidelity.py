"""The paper's four cases as the bench would run them: 1 kHz classic CAN without the
bench's transport delay (the lockstep ideal), 1 kHz classic with it, and CAN FD at the
fastest rate at <= 60 % bus load with its delay; the replay's oscillation envelope (the
measure of rig/logs/signals.py) and the linear analysis's verdict per torque level, side by
side, and the bus load of each frame layout and rate from the DBCs.

    .venv/bin/python tools/studies/closed_centre_ehps_fidelity.py [--out-dir docs]

Writes fidelity_cases.json (and the logs under runs/fidelity) and prints the tables in
Markdown. About a minute on 2 cores.
"""
import argparse
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))

from rig.config import RigSetup, parse_overrides  # noqa: E402
from rig_controllers.closed_centre_ehps.linear import PAPER_CASES, SteeringLoopModel, margin_table  # noqa: E402
from tools.studies.closed_centre_ehps import CASES, run_cases  # noqa: E402

CONFIG = ROOT / "config/closed_centre_ehps"
SCENARIO = CONFIG / "scenarios/sine_25deg.toml"
CONDITIONS = (
    ("1 kHz classic, no delay", CONFIG / "bench.toml", ['loop.transport_delay="none"']),
    ("1 kHz classic, bench delay", CONFIG / "bench.toml", []),
    ("5 kHz CAN FD, bench delay", CONFIG / "bench_fd.toml", []),
)
PAPER = {"open_centre_prefilter": "stable", "lowpass_50hz": "oscillates",
         "lowpass_50hz_flat": "stable", "open_centre_system": "stable"}
# tools.studies.closed_centre_ehps.CASES and
# rig_controllers.closed_centre_ehps.linear.PAPER_CASES name the same four cases
LINEAR_CASE = {"open_centre_prefilter": PAPER_CASES[1].name, "lowpass_50hz": PAPER_CASES[2].name,
               "lowpass_50hz_flat": PAPER_CASES[3].name, "open_centre_system": PAPER_CASES[0].name}


def linear_verdicts(setup):
    """{case name: [(torque, load pressure bar, stable)]} at the setup's rate and delay."""
    out = {}
    for r in margin_table(SteeringLoopModel(setup)):
        out.setdefault(r["case"], []).append((r["torque_nm"], r["load_pressure_bar"],
                                              bool(r["stable"])))
    return out


def reached_range(row, model):
    """What the replay reaches: the largest |reference load pressure| the controller
    commanded (Pa); the linear verdict over the torque levels up to it [(torque, load
    pressure bar, stable)]; and, where that range holds an unstable level, the seconds the
    measured |load pressure| spends at or above the boundary, in all and longest at a
    stretch."""
    import numpy as np

    from rig.logs.reader import read_log, series
    log = read_log(row["path"], decode={"/rig/controller", "/rig/sensors"})
    t, c = series(log, "/rig/controller", ("reference_load_pressure_pa",))
    ts, sen = series(log, "/rig/sensors", ("load_pressure_pa",))
    p_ref = float(np.abs(c["reference_load_pressure_pa"]).max())
    case = next(k for k in PAPER_CASES if k.name == LINEAR_CASE[row["key"]])
    levels = []
    for r in margin_table(model, cases=[case],
                          torques=model.torque_levels(case, max_pressure_pa=p_ref)):
        levels.append((r["torque_nm"], r["load_pressure_bar"], bool(r["stable"])))
    out = {"max_reference_bar": p_ref / 1e5, "linear": levels, "above_boundary_s": 0.0,
           "longest_above_boundary_s": 0.0}
    unstable = [p for _, p, ok in levels if not ok]
    if unstable:
        above = np.abs(sen["load_pressure_pa"]) >= unstable[0] * 1e5
        dt = float(np.median(np.diff(ts)))
        out["above_boundary_s"] = float(above.sum() * dt)
        runs = np.diff(np.flatnonzero(np.diff(np.r_[0, above.astype(int), 0])))[::2]
        out["longest_above_boundary_s"] = float(runs.max() * dt) if len(runs) else 0.0
    return out


def verdict_text(levels):
    unstable = [(t, p) for t, p, ok in levels if not ok]
    if not unstable:
        return f"stable at every level (to {levels[-1][1]:.0f} bar)"
    t, p = unstable[0]
    return f"unstable from {t:.1f} Nm ({p:.0f} bar)"


def bus_load_rows(compute_s=1.0e-4):
    """(layout, rate, load %, transport delay us) from each DBC (rig.canbus.codec), 1 Mbit/s
    nominal; refused above the rig's 80 % limit, which the table marks."""
    from rig.canbus.codec import RigCodec
    rows = []
    for label, dbc, fd, data, rates in (
            ("classic, 5 rig frames and the bench's safety frame (closed_centre_ehps.dbc)",
             "closed_centre_ehps.dbc", False,
             None, (1000.0, 2000.0)),
            ("CAN FD, 2 frames (closed_centre_ehps_fd.dbc), 8 Mbit/s data",
             "closed_centre_ehps_fd.dbc", True, 8_000_000, (2000.0, 4000.0, 5000.0)),
            ("CAN FD, 2 frames, 5 Mbit/s data", "closed_centre_ehps_fd.dbc", True, 5_000_000,
             (2000.0, 4000.0, 5000.0))):
        codec = RigCodec(CONFIG / dbc)
        for rate in rates:
            load, _ = codec.bus_load(rate, 1_000_000, fd, data)
            rows.append((label, rate, 100 * load,
                         1e6 * codec.transport_delay_s(1_000_000, compute_s, fd, data)))
    return rows


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out-dir", default=str(ROOT / "docs"))
    args = ap.parse_args(argv)
    from rig.outputs import write_text_output
    from rig.strict_json import dumps
    results = {}
    for label, bench, over in CONDITIONS:
        logs = ROOT / "runs/fidelity" / label.replace(" ", "_").replace(",", "")
        logs.mkdir(parents=True, exist_ok=True)
        rows = run_cases(logs, over, bench=bench, scenario=SCENARIO)
        setup = RigSetup(bench, SCENARIO, parse_overrides(over))
        lin = linear_verdicts(setup)
        model = SteeringLoopModel(setup)
        reach = {r["key"]: reached_range(r, model) for r in rows}
        results[label] = {"transport_delay_s": rows[0]["setup"].transport_delay_s,
                          "rate_hz": setup.bench.loop.rate_hz,
                          "bus_load_percent": 100 * setup.bus_load,
                          "cases": {r["key"]: {"max_envelope_bar": r["max_env_bar"],
                                               "oscillates": r["oscillates"],
                                               "linear": lin[LINEAR_CASE[r["key"]]],
                                               "reached": reach[r["key"]]}
                                    for r in rows}}
    loads = bus_load_rows()
    write_text_output(Path(args.out_dir) / "fidelity_cases.json", "--out-dir",
                      lambda fh: fh.write(dumps({"conditions": results, "bus_load": [
                          {"layout": a, "rate_hz": b, "percent": c, "delay_us": d}
                          for a, b, c, d in loads]}, indent=1)))
    head = "| case | paper | " + " | ".join(results) + " |"
    print(head)
    print("|---" * (2 + len(results)) + "|")
    for key, title, _ in CASES:
        cells = []
        for label in results:
            c = results[label]["cases"][key]
            cells.append(f"{c['max_envelope_bar']:.2f} bar ({'oscillates' if c['oscillates'] else 'stable'}); "
                         f"linear: {verdict_text(c['linear'])}")
        print(f"| {title} | {PAPER[key]} | " + " | ".join(cells) + " |")
    print("\nThe linear verdict over the range each replay reaches:\n")
    print("| case | condition | largest reference reached | linear, full range | linear, "
          "reached range | time at or above the boundary (longest stretch) |\n"
          "|---|---|---|---|---|---|")
    for key, title, _ in CASES:
        for label in results:
            c = results[label]["cases"][key]
            r = c["reached"]
            print(f"| {title} | {label} | {r['max_reference_bar']:.0f} bar | "
                  f"{verdict_text(c['linear'])} | {verdict_text(r['linear'])} | "
                  f"{r['above_boundary_s']:.2f} s ({1e3 * r['longest_above_boundary_s']:.0f} "
                  f"ms) |")
    print("\n| condition | rate | bus load | transport delay (modelled) |\n|---|---|---|---|")
    for label, r in results.items():
        print(f"| {label} | {r['rate_hz']:g} Hz | {r['bus_load_percent']:.1f} % | "
              f"{1e6 * r['transport_delay_s']:.0f} us |")
    print("\n| frame layout | loop rate | worst-case bus load | transport delay (100 us compute) |"
          "\n|---|---|---|---|")
    for a, b, c, d in loads:
        print(f"| {a} | {b:g} Hz | {c:.1f} %{' (over 60 %)' if c > 60 else ''} | {d:.0f} us |")


if __name__ == "__main__":
    main()
