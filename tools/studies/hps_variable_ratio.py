"""The power steering's transients, variable ratio (VR) against constant ratio (CR), and
its modal analysis (article hps_variable_ratio; paper Sec. 5-6, Fig. 8-20).

    .venv/bin/python tools/studies/hps_variable_ratio.py [--out-dir docs] [--plant PLANT.toml]

Replays the paper's four driver inputs (steering-wheel rate 1 and 0.5 rad/s from neutral,
torque ramps 0 -> 5 Nm in 1 s and in 0.2 s) with each ratio. The oscillation measure: the
boost force A_p * P_L high-passed at 5 Hz (4th-order Butterworth, zero phase: above the
manoeuvre, below the 29-37 Hz oscillation), its RMS from 0.2 s to the end; its onset, the
first time after 0.05 s that the high-passed force exceeds a tenth of its largest value;
the tyres' breakaway, the first time a contact patch has turned 1 mrad. Writes
hps_transients.png, hps_modes.png, hps_mode_shapes.png and hps_study.json into --out-dir
and prints the table in Markdown.
"""
import argparse
import sys
import tempfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))

CONFIG = ROOT / "config/hps_variable_ratio"
SCENARIOS = ("rate_1rad_s", "rate_0p5rad_s", "torque_ramp_1s", "torque_ramp_0p2s")
HIGHPASS_HZ = 5.0
RMS_FROM_S = 0.2
ONSET_FRACTION = 0.1
BREAKAWAY_RAD = 1e-3


def measures(log):
    from rig.logs.reader import series
    from rig.logs.signals import dominant_frequency, highpass
    t, x = series(log, "/plant/truth", ("boost_force_n", "q_theta_cp_l_rad", "rack_position_m",
                                        "road_wheel_angle_rad"))
    rate = (len(t) - 1) / (t[-1] - t[0])
    hp = highpass(x["boost_force_n"], rate, HIGHPASS_HZ)
    late = t >= RMS_FROM_S
    after = t > 0.05
    big = np.flatnonzero(after & (np.abs(hp) > ONSET_FRACTION * np.abs(hp[after]).max()))
    moved = np.flatnonzero(np.abs(x["q_theta_cp_l_rad"]) > BREAKAWAY_RAD)
    return {"rms_n": float(np.sqrt(np.mean(hp[late] ** 2))),
            "onset_s": float(t[big[0]]) if len(big) else None,
            "breakaway_s": float(t[moved[0]]) if len(moved) else None,
            "frequency_hz": dominant_frequency(x["boost_force_n"][late], rate, HIGHPASS_HZ),
            "peak_boost_n": float(x["boost_force_n"].max()),
            "road_wheel_deg": float(np.degrees(x["road_wheel_angle_rad"][-1])),
            "t": t, "boost": x["boost_force_n"]}


def run(out_dir, plant=None):
    from rig.config import RigSetup
    from rig.logs.reader import read_log
    from rig.sim.replay import replay
    rows = {}
    with tempfile.TemporaryDirectory() as tmp:
        for sc in SCENARIOS:
            for label, vr in (("VR", True), ("CR", False)):
                print(f"{sc} {label} ...", file=sys.stderr, flush=True)
                setup = RigSetup(CONFIG / "bench.toml", CONFIG / "scenarios" / f"{sc}.toml",
                                 {("plant", "rack", "variable_ratio"): vr, **plant_override(plant)})
                path = Path(tmp) / f"{sc}_{label}.mcap"
                replay(setup, path)
                rows[(sc, label)] = measures(read_log(path))
    return rows


def plant_override(plant):
    """The override that selects another parameter set (None: the bench's plant.toml)."""
    return {} if plant is None else {("plant",): str(plant)}


def plot(rows, path):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from rig.outputs import save_figure
    fig, axes = plt.subplots(len(SCENARIOS), 1, figsize=(10, 2.4 * len(SCENARIOS)), sharex=True)
    for ax, sc in zip(axes, SCENARIOS):
        for label in ("CR", "VR"):
            r = rows[(sc, label)]
            ax.plot(r["t"], r["boost"] * 1e-3, lw=0.6, label=f"{label}: HP RMS {r['rms_n']:.0f} N")
        ax.set_title(sc, fontsize=9, loc="left")
        ax.set_ylabel("boost force [kN]")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7, loc="upper left")
    axes[-1].set_xlabel("time [s]")
    fig.suptitle("Boost force at parking, constant (CR) and variable (VR) ratio "
                 "(cf. the paper's Fig. 11-20)", fontsize=10)
    fig.tight_layout()
    save_figure(fig, path, "--out-dir", dpi=100)
    plt.close(fig)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out-dir", default=str(ROOT / "docs"))
    ap.add_argument("--plant", help="another parameter set, e.g. "
                    "config/hps_variable_ratio/plant_paper_modes.toml (default: the bench's)")
    args = ap.parse_args(argv)
    from rig.config import RigSetup
    from rig.outputs import write_text_output
    from rig.strict_json import dumps
    from rig_plant_models.hps_variable_ratio.modal import analysis, text
    from rig_plant_models.hps_variable_ratio.modal import plot as plot_modes
    out = Path(args.out_dir)
    out.mkdir(parents=True, exist_ok=True)
    rows = run(out, args.plant)
    suffix = "" if args.plant is None else "_" + Path(args.plant).stem
    plot(rows, out / f"hps_transients{suffix}.png")
    setup = RigSetup(CONFIG / "bench.toml", None, plant_override(args.plant))
    modal = {"free": analysis(setup, held=False), "held": analysis(setup, held=True)}
    if args.plant is None:
        plot_modes(modal["free"], out)
    summary = {"transients": {f"{sc} {lab}": {k: v for k, v in r.items() if k not in ("t", "boost")}
                              for (sc, lab), r in rows.items()},
               "modal": {k: {lab: v[lab]["named"] for lab in ("variable", "constant")}
                         for k, v in modal.items()}}
    write_text_output(out / f"hps_study{suffix}.json", "--out-dir",
                      lambda fh: fh.write(dumps(summary, indent=1)))
    print("| input | ratio | boost-force oscillation (RMS, 5 Hz high-pass, from 0.2 s) | onset | "
          "tyre breakaway | frequency | peak boost force | road wheel at the end |")
    print("|---|---|---|---|---|---|---|---|")
    for (sc, lab), r in rows.items():
        onset = "-" if r["onset_s"] is None else f"{r['onset_s']:.3f} s"
        brk = "-" if r["breakaway_s"] is None else f"{r['breakaway_s']:.3f} s"
        print(f"| {sc} | {lab} | {r['rms_n']:.0f} N | {onset} | {brk} | "
              f"{r['frequency_hz']:.0f} Hz | {r['peak_boost_n']:.0f} N | {r['road_wheel_deg']:.1f} deg |")
    for _k, v in modal.items():
        print()
        print(text(v))


if __name__ == "__main__":
    main()
