"""The end-stop study of the asymmetric steering unit (article steering_unit_end_stop):
the band map and sensitivity study from `rig sweep config/sweeps/end_stop_band.toml`, the
same cases on the paper's own input (a ramp of 1 Nm/s up to 6 Nm and back,
`up_down_6nm.toml`: amplitude, onset and end of the band along it), the mechanism of one
oscillation cycle, and the -1 Nm/s ramp with and without A1314.

    .venv/bin/python tools/studies/steering_unit_end_stop.py [--sweep-dir DIR] [--out-dir docs]

Without --sweep-dir the sweep is run first (104 replays, a few minutes on 2 cores) into
runs/sweep-end_stop_band. Writes end_stop_band.png, end_stop_mechanism.png,
end_stop_ramp.png and end_stop_study.json into --out-dir, and prints the sensitivity table
(Markdown) beside the paper's statements.
"""
import argparse
import math
import sys
import tempfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))

SWEEP = ROOT / "config/sweeps/end_stop_band.toml"
CONFIG = ROOT / "config/steering_unit_end_stop"
TORQUE_KEY = "scenario.profile.torque_nm"
NOMINAL = "left stop (nominal)"
PAPER = {
    NOMINAL: "oscillation for about 2.5-5 Nm, none outside",
    "right stop": "no oscillation at the right end stop",
    "A1314 closed": "no oscillation, but the wheel keeps turning (no end-stop feel)",
    "Coulomb friction x100": "no oscillation",
    "A10 x2": "about half the amplitude; band ends near 4 Nm instead of 5; onset unchanged",
    "A10 x5": "no oscillation; the end-stop holding torque lost",
    "V2R x2": "no significant change",
    "V2R x5": "no significant change",
}


def band_table(rows):
    """Per case: the torques that oscillate, the amplitude ratio to the nominal at the
    nominal band's torques, the lowest held torque and the wheel speed at 6 Nm."""
    from rig_plant_models.steering_unit_end_stop.end_stop import (
        HELD_SPEED_RAD_S,
        OSCILLATION_THRESHOLD_RAD_S,
    )
    by = {}
    for r in rows:
        m = r["measures"]
        by.setdefault(r["case"], []).append((r["grid"][TORQUE_KEY], m["wheel_oscillation_rad_s"],
                                            m["wheel_mean_speed_rad_s"], m["wheel_oscillation_hz"]))
    for v in by.values():
        v.sort()
    nominal = {t: a for t, a, _, _ in by[NOMINAL]}
    nominal_band = [t for t, a in nominal.items() if a >= OSCILLATION_THRESHOLD_RAD_S]
    out = {}
    for case, v in by.items():
        osc = [(t, a, f) for t, a, _, f in v if a >= OSCILLATION_THRESHOLD_RAD_S]
        ratios = [a / nominal[t] for t, a, _, _ in v if t in nominal_band]
        both = [a / nominal[t] for t, a, _, _ in v
                if t in nominal_band and a >= OSCILLATION_THRESHOLD_RAD_S]
        held = [t for t, _, m, _ in v if abs(m) < HELD_SPEED_RAD_S]
        at6 = [m for t, _, m, _ in v if t == 6.0]
        out[case] = {
            "band_nm": [osc[0][0], osc[-1][0]] if osc else None,
            "oscillating_torques_nm": [t for t, _, _ in osc],
            "max_amplitude_rad_s": max(a for _, a, _, _ in v),
            "amplitude_ratio": float(np.mean(ratios)) if ratios else None,
            "amplitude_ratio_where_both_oscillate": float(np.mean(both)) if both else None,
            "frequency_hz": [f for _, _, f in osc],
            "lowest_held_torque_nm": held[0] if held else None,
            "wheel_speed_at_6nm_rad_s": at6[0] if at6 else None,
            "curve": v,
        }
    return out


def markdown(table):
    lines = ["| case | oscillating torques (Nm) | amplitude / nominal: over the nominal band "
             "(where both oscillate) | lowest torque holding the wheel | wheel speed at 6 Nm "
             "| paper |", "|---|---|---|---|---|---|"]
    for case, r in table.items():
        band = "none" if r["band_nm"] is None else \
            ", ".join(f"{t:g}" for t in r["oscillating_torques_nm"])
        ratio = "-" if r["amplitude_ratio"] is None else f"{r['amplitude_ratio']:.2f}"
        if r["amplitude_ratio_where_both_oscillate"] is not None:
            ratio += f" ({r['amplitude_ratio_where_both_oscillate']:.2f})"
        held = "none up to 6.5 Nm" if r["lowest_held_torque_nm"] is None else \
            f"{r['lowest_held_torque_nm']:g} Nm"
        lines.append(f"| {case} | {band} | {ratio} | {held} | "
                     f"{abs(r['wheel_speed_at_6nm_rad_s']):.2f} rad/s | {PAPER.get(case, '')} |")
    return "\n".join(lines)


def plot_band(table, path):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from rig.outputs import save_figure
    from rig_plant_models.steering_unit_end_stop.end_stop import OSCILLATION_THRESHOLD_RAD_S
    fig, (a1, a2) = plt.subplots(2, 1, figsize=(8, 7), sharex=True)
    for case, r in table.items():
        t = [c[0] for c in r["curve"]]
        style = "o-" if case in (NOMINAL, "right stop") else ".--"
        a1.plot(t, [c[1] for c in r["curve"]], style, label=case)
        a2.plot(t, [max(abs(c[2]), 1e-3) for c in r["curve"]], style, label=case)
    a1.axhline(OSCILLATION_THRESHOLD_RAD_S, color="k", lw=0.8, ls=":")
    a1.axvspan(2.5, 5.0, color="0.9", zorder=0, label="paper's band (2.5-5 Nm)")
    a1.set_ylabel("wheel-speed oscillation\n(p-p, 2 Hz high-pass) [rad/s]")
    a1.legend(fontsize=7, ncol=2)
    a1.grid(alpha=0.3)
    a2.set_ylabel("|mean wheel speed| [rad/s]\n(below 0.1: the stop holds the wheel)")
    a2.set_xlabel("constant torque against the end stop [Nm]")
    a2.set_yscale("log")
    a2.axhline(0.1, color="k", lw=0.8, ls=":")
    a2.grid(alpha=0.3)
    fig.suptitle("Steering unit at its end stop: oscillation band and sensitivity "
                 "(rig sweep end_stop_band)", fontsize=10)
    fig.tight_layout()
    save_figure(fig, path, "--out-dir", dpi=100)
    plt.close(fig)


def _ramp_case(case_sets, out):
    """One case of the sweep on the up-down ramp: ramp_band of its log (the right stop's
    case ramps the other way)."""
    from rig.logs.reader import series
    from rig_plant_models.steering_unit_end_stop.end_stop import ramp_band
    sets = list(case_sets)
    if 'plant.cylinder.end_stop="right"' in sets:
        sets += ["scenario.profile.rate_nm_s=1.0", "scenario.profile.peak_nm=6.0"]
    log = _replay("up_down_6nm.toml", out, sets)
    t, x = series(log, "/rig/sensors", ("steering_wheel_speed_rad_s",
                                        "steering_wheel_torque_nm"))
    r = ramp_band(t, x["steering_wheel_speed_rad_s"], x["steering_wheel_torque_nm"])
    r.pop("windows")
    return r


def ramp_table(work, workers=2):
    """The sweep file's cases on the up-down ramp, `workers` replays at a time."""
    import tomllib
    from concurrent.futures import ProcessPoolExecutor
    cases = tomllib.loads(SWEEP.read_text())["cases"]
    with ProcessPoolExecutor(workers) as pool:
        futures = {c["name"]: pool.submit(_ramp_case, c.get("set", []),
                                          Path(work) / f"ramp-{i}.mcap")
                   for i, c in enumerate(cases)}
        return {name: f.result() for name, f in futures.items()}


def ramp_markdown(ramp):
    nominal = ramp[NOMINAL]["amplitude_rad_s"]
    fmt = lambda v: "-" if v is None else f"{v:.1f}"   # noqa: E731
    lines = ["| case | amplitude (rad/s p-p) / nominal | up: onset - end of the band (Nm) | "
             "down: onset - end (Nm) | paper |", "|---|---|---|---|---|"]
    for name, r in ramp.items():
        up = (f"{fmt(r['onset_nm'])} - {fmt(r['end_nm'])}" if r["onset_nm"] is not None
              else "none")
        down = (f"{fmt(r['down_onset_nm'])} - {fmt(r['down_end_nm'])}"
                if r["down_onset_nm"] is not None else "none")
        lines.append(f"| {name} | {r['amplitude_rad_s']:.2f} / "
                     f"{r['amplitude_rad_s'] / nominal:.2f} | {up} | {down} | {PAPER[name]} |")
    return "\n".join(lines)


def _replay(scenario, out, sets=(), **over):
    """Replay a scenario of the article with `sets` (--set strings) and `over` (dotted key:
    value) applied; its log."""
    from rig.config import RigSetup, parse_overrides
    from rig.logs.reader import read_log
    from rig.sim.replay import replay
    setup = RigSetup(CONFIG / "bench.toml", CONFIG / "scenarios" / scenario,
                     {**parse_overrides(sets), **{tuple(k.split(".")): v
                                                  for k, v in over.items()}})
    replay(setup, out)
    return read_log(out)


def plot_mechanism(log, path):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from rig.logs.reader import series
    from rig.outputs import save_figure
    from rig_plant_models.steering_unit_end_stop.end_stop import (
        PAPER_ORDER,
        TRUTH_FIELDS,
        mechanism,
    )
    ev = mechanism(log)[2]
    t, x = series(log, "/plant/truth", TRUTH_FIELDS + ("pr_pa",))
    sel = (t >= ev["a_reaches_open"] - 0.03) & (t <= ev["a_reaches_open"] + 0.08)
    tt = (t[sel] - ev["a_reaches_open"]) * 1e3
    fig, ax = plt.subplots(4, 1, figsize=(8, 8), sharex=True)
    ax[0].plot(tt, x["relative_angle_rad"][sel] * 180 / math.pi, label="a = spool - sleeve [deg]")
    ax[0].plot(tt, x["a1314_area_m2"][sel] * 1e7, label="A1314 [0.1 mm2]")
    ax[1].plot(tt, x["p2_pa"][sel] * 1e-5, label="P2 [bar]")
    ax[1].plot(tt, x["p2r_pa"][sel] * 1e-5, "--", label="P2R [bar]")
    ax[1].plot(tt, x["pr_pa"][sel] * 1e-5, label="PR [bar]")
    ax[2].plot(tt, x["gear_set_torque_nm"][sel], label="gear-set torque D(P2R-PR) [Nm]")
    ax[2].plot(tt, x["stop_torque_nm"][sel], label="cross-pin stop torque [Nm]")
    ax[3].plot(tt, x["spool_speed_rad_s"][sel], label="spool (wheel) speed [rad/s]")
    ax[3].plot(tt, x["sleeve_speed_rad_s"][sel], label="sleeve speed [rad/s]")
    for a in ax:
        for k in PAPER_ORDER:
            a.axvline((ev[k] - ev["a_reaches_open"]) * 1e3, color="0.7", lw=0.6)
        a.legend(fontsize=7, loc="upper right")
        a.grid(alpha=0.3)
    for i, k in enumerate(PAPER_ORDER):
        ax[0].annotate(k.replace("_", " "), ((ev[k] - ev["a_reaches_open"]) * 1e3, 0),
                       rotation=90, fontsize=6, xytext=(1, 2 + 0 * i),
                       textcoords="offset points")
    ax[3].set_xlabel("time from a reaching 13 deg [ms]")
    fig.suptitle("One end-stop oscillation cycle at 3 Nm (left stop): the paper's chain of events",
                 fontsize=10)
    fig.tight_layout()
    save_figure(fig, path, "--out-dir", dpi=100)
    plt.close(fig)


def plot_ramp(with_bleed, without, path):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from rig.logs.reader import series
    from rig.outputs import save_figure
    fig, ax = plt.subplots(3, 1, figsize=(8, 7), sharex=True)
    for log, label in ((with_bleed, "with A1314"), (without, "A1314 closed")):
        t, s = series(log, "/rig/sensors", ("steering_wheel_torque_nm",
                                            "steering_wheel_speed_rad_s", "p2r_pressure_pa"))
        ax[0].plot(t, s["steering_wheel_torque_nm"], label=label)
        ax[1].plot(t, s["steering_wheel_speed_rad_s"], label=label, lw=0.8)
        ax[2].plot(t, s["p2r_pressure_pa"] * 1e-5, label=label, lw=0.8)
    ax[0].set_ylabel("torque [Nm]")
    ax[1].set_ylabel("wheel speed [rad/s]")
    ax[2].set_ylabel("P2R [bar]")
    ax[2].set_xlabel("time [s]")
    for a in ax:
        a.grid(alpha=0.3)
        a.legend(fontsize=7)
    fig.suptitle("Torque ramp of -1 Nm/s against the left end stop (paper Fig. 10)", fontsize=10)
    fig.tight_layout()
    save_figure(fig, path, "--out-dir", dpi=100)
    plt.close(fig)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sweep-dir", help="results of rig sweep config/sweeps/end_stop_band.toml")
    ap.add_argument("--out-dir", default=str(ROOT / "docs"))
    args = ap.parse_args(argv)
    from rig.strict_json import dumps
    from rig.studies.sweep import run_sweep
    from rig.studies.sweep_results import read_rows
    from rig_plant_models.steering_unit_end_stop.end_stop import (
        hold_measures,
        in_paper_order,
        mechanism,
    )
    out = Path(args.out_dir)
    out.mkdir(parents=True, exist_ok=True)
    if args.sweep_dir:
        rows = list(read_rows(args.sweep_dir).values())
    else:
        _, _, rows = run_sweep(SWEEP, ROOT / "runs/sweep-end_stop_band", resume=(
            ROOT / "runs/sweep-end_stop_band/results.jsonl").exists())
    table = band_table(rows)
    plot_band(table, out / "end_stop_band.png")
    with tempfile.TemporaryDirectory() as tmp:
        hold = _replay("hold_3nm.toml", Path(tmp) / "hold.mcap")
        cycles = mechanism(hold)
        plot_mechanism(hold, out / "end_stop_mechanism.png")
        ramp = _replay("ramp_down_1nm_s.toml", Path(tmp) / "ramp.mcap")
        ramp0 = _replay("ramp_down_1nm_s.toml", Path(tmp) / "ramp0.mcap",
                        **{"plant.orifices.a1314_area_m2": 0.0})
        plot_ramp(ramp, ramp0, out / "end_stop_ramp.png")
        ramp_cases = ramp_table(tmp)
        summary = {"table": {k: {kk: vv for kk, vv in v.items() if kk != "curve"}
                             for k, v in table.items()},
                   "ramp": ramp_cases,
                   "hold_3nm": hold_measures(hold),
                   "mechanism_cycles": len(cycles),
                   "mechanism_cycles_in_paper_order": sum(in_paper_order(c) for c in cycles)}
    from rig.outputs import write_text_output
    write_text_output(out / "end_stop_study.json", "--out-dir",
                      lambda fh: fh.write(dumps(summary, indent=1)))
    print(markdown(table))
    print("\non the paper's ramp, 1 Nm/s to 6 Nm and back (windows of 0.5 s; an oscillation "
          "is 1 rad/s p-p or more):\n")
    print(ramp_markdown(ramp_cases))
    print(f"\nmechanism at 3 Nm: {summary['mechanism_cycles_in_paper_order']} of "
          f"{summary['mechanism_cycles']} cycles in the paper's order")


if __name__ == "__main__":
    main()
