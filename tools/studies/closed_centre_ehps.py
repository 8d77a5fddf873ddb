"""Replay the paper's four cases (Fig. 12) and plot them like the paper does.

    .venv/bin/python tools/studies/closed_centre_ehps.py --out-dir docs [--set key=value ...]

Cases: closed-centre with the open-centre pre-filter; closed-centre with the 50 Hz
low-pass pre-filter; the same with the flatter boost curve; the open-centre system. Each
is the default scenario (25 deg steering-wheel sine, at most 150 deg/s). Prints the
oscillation measure of rig/logs/signals.py per case as a Markdown table and writes
paper_cases.png (load pressure and torsion-bar torque, one row per case) and the logs.
"""
import argparse
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))

from rig.config import RigSetup, parse_overrides  # noqa: E402
from rig.logs.inspect import signal  # noqa: E402
from rig.logs.reader import read_log  # noqa: E402
from rig.logs.signals import (  # noqa: E402
    OSCILLATION_THRESHOLD_BAR,
    dominant_frequency,
    load_pressure_oscillation,
)
from rig.outputs import save_figure  # noqa: E402
from rig.sim.replay import replay  # noqa: E402

CASES = [
    ("open_centre_prefilter", "Closed-centre, open-centre dynamics as pre-filter",
     ["controller.prefilter=open_centre"]),
    ("lowpass_50hz", "Closed-centre, 50 Hz pre-filter",
     ["controller.prefilter=lowpass", "controller.prefilter_break_hz=50"]),
    ("lowpass_50hz_flat", "Closed-centre, 50 Hz pre-filter, flat boost curve",
     ["controller.prefilter=lowpass", "controller.prefilter_break_hz=50",
      "controller.boost_curve=flat"]),
    ("open_centre_system", "Open-centre system", ["controller.mode=open_centre"]),
]


def run_cases(out_dir, extra=(), bench=ROOT / "config/closed_centre_ehps/bench.toml",
              scenario=ROOT / "config/closed_centre_ehps/scenarios/sine_25deg.toml"):
    rows = []
    for i, (key, title, over) in enumerate(CASES, 1):
        print(f"[{i}/{len(CASES)}] {title} ...", file=sys.stderr, flush=True)
        setup = RigSetup(bench, scenario, parse_overrides(list(over) + list(extra)))
        path = Path(out_dir) / f"{key}.mcap"
        replay(setup, path)
        log = read_log(path, decode={"/rig/sensors"})
        t, env, level = load_pressure_oscillation(log)
        high = (level > 70.0) & (t > 0.3)
        low = (level < 30.0) & (t > 0.3)
        _, p, _ = signal(log, "sensors.load_pressure_bar")
        tail = p[int(0.3 * len(p)):]
        rows.append({"key": key, "title": title, "path": path, "log": log, "setup": setup,
                     "max_env_bar": float(env[t > 0.3].max()),
                     "high_env_bar": float(np.median(env[high])) if high.any() else float("nan"),
                     "low_env_bar": float(np.median(env[low])) if low.any() else float("nan"),
                     "peak_bar": float(np.abs(tail).max()),
                     "osc_hz": dominant_frequency(tail, 1.0 / setup.period_s),
                     "oscillates": bool(env[t > 0.3].max() > OSCILLATION_THRESHOLD_BAR)})
    return rows


def plot_cases(rows, out_png):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, axes = plt.subplots(len(rows), 2, figsize=(12, 2.6 * len(rows)), sharex=True,
                             squeeze=False)
    for r, (ax_p, ax_t) in zip(rows, axes):
        t, p, lab_p = signal(r["log"], "sensors.load_pressure_bar")
        t2, tq, lab_t = signal(r["log"], "sensors.torsion_bar_torque_nm")
        ax_p.plot(t, p, lw=0.7, color="tab:blue", label="load pressure p_R - p_L")
        ax_t.plot(t2, tq, lw=0.7, color="tab:red", label="torsion-bar torque")
        verdict = "oscillates" if r["oscillates"] else "stable"
        ax_p.set_title(f"{r['title']}: {verdict}", fontsize=9, loc="left")
        ax_p.set_ylabel("load pressure [bar]")
        ax_t.set_ylabel("torque [Nm]")
        for ax in (ax_p, ax_t):
            ax.grid(True, alpha=0.3)
            # above the axes, right of the title: never over the run's last peak
            ax.legend(loc="lower right", bbox_to_anchor=(1.0, 1.0), fontsize=7,
                      frameon=False, borderaxespad=0.1)
    for ax in axes[-1]:
        ax.set_xlabel("time [s]")
    fig.suptitle("Paper's four cases (cf. Fig. 12), 25 deg steering-wheel sine <= 150 deg/s, "
                 "spring load", fontsize=10)
    fig.tight_layout()
    save_figure(fig, out_png, "--out-dir", dpi=100)
    plt.close(fig)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out-dir", default="runs/paper_cases")
    ap.add_argument("--set", dest="overrides", action="append", default=[])
    args = ap.parse_args(argv)
    out = Path(args.out_dir)
    out.mkdir(parents=True, exist_ok=True)
    rows = run_cases(out, args.overrides)
    plot_cases(rows, out / "paper_cases.png")
    print("| case | peak load pressure | oscillation envelope: max / median at p_L > 70 bar / "
          "median at p_L < 30 bar | dominant frequency | verdict |")
    print("|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['title']} | {r['peak_bar']:.0f} bar | {r['max_env_bar']:.2f} / "
              f"{r['high_env_bar']:.2f} / {r['low_env_bar']:.2f} bar | {r['osc_hz']:.0f} Hz | "
              f"{'oscillates' if r['oscillates'] else 'stable'} |")
    print(f"plot: {out / 'paper_cases.png'}", file=sys.stderr)


if __name__ == "__main__":
    main()
