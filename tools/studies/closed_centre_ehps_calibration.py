"""The closed-centre rig's boost curve with a torque sensor that reads high, without and
with the bench calibration that the tare makes (article closed_centre_ehps).

    .venv/bin/python tools/studies/closed_centre_ehps_calibration.py [--offset-nm 0.5]
                                                                    [--out-dir docs]

1. The simulated torque sensor gets an offset (plant.sensor_offsets.torsion_bar_torque_nm).
2. `rig calibrate tare torsion_bar_torque_nm --sim-plant` measures it at rest, hands off
   the wheel (scenarios/at_rest.toml), and writes a calibration file.
3. The paper's manoeuvre (sine_25deg) is replayed twice, without and with that file
   (`rig replay --calibration`).
4. The plot: the load pressure against the torque the driver really puts on the torsion bar
   (the plant's truth), over the configured curve. Uncalibrated, the controller boosts an
   offset that is not there: the curve slides sideways by the offset, and the wheel pulls
   to one side with hands off. Calibrated, it lies on the configured curve again.

Writes boost_calibration.png and prints the curve's shift along the torque axis (the
median, above 20 bar, of the true torque minus the configured curve's) for both runs. About 20 s
(the tare runs on a real clock).
"""
import argparse
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))

from rig.logs.reader import read_log, series  # noqa: E402
from rig.outputs import save_figure  # noqa: E402
from rig_controllers.closed_centre_ehps.boost_log import valve_from_log  # noqa: E402

ARTICLE = ROOT / "config" / "closed_centre_ehps"
RIG = [sys.executable, "-m", "rig.cli"]


def _rig(*args):
    r = subprocess.run(RIG + list(args), cwd=ROOT, capture_output=True, text=True)
    if r.returncode != 0:
        sys.exit(r.stderr.strip() or f"rig {args[0]} failed")
    return r.stdout


def curve_shift(torque, pressure, valve, above_pa=20.0e5):
    """How far the logged points lie beside the configured curve along the torque axis:
    the median over the points above `above_pa` of load pressure (either sign, where the
    curve is steep; its flat centre says little) of the true torque minus the torque the
    curve puts at that pressure. Both branches of the manoeuvre's hysteresis loop count,
    so the loop's width cancels."""
    grid = np.linspace(-10.0, 10.0, 4001)
    p_grid = np.array([valve.load_pressure(x) for x in grid])      # increasing in torque
    steep = np.abs(pressure) > above_pa
    return float(np.median(torque[steep] - np.interp(pressure[steep], p_grid, grid)))


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--offset-nm", type=float, default=0.5)
    ap.add_argument("--out-dir", type=Path, default=ROOT / "docs")
    args = ap.parse_args(argv)
    offset = f"plant.sensor_offsets.torsion_bar_torque_nm={args.offset_nm!r}"
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        cal = tmp / "calibration.toml"
        print(_rig("calibrate", "tare", "torsion_bar_torque_nm", "--sim-plant", "--seconds",
                   "2", "--calibration", str(cal), "--log-dir", str(tmp), "--by", "study",
                   "--set", offset, "--set", "limits.watchdog_s=1.0", "--set",
                   "limits.sensor_timeout_s=0.5", "--set", "bench_io.timeout_s=0.5").strip())
        logs = {}
        for name, extra in (("uncalibrated", []), ("calibrated", ["--calibration", str(cal)])):
            out = tmp / f"{name}.mcap"
            _rig("replay", str(ARTICLE / "scenarios" / "sine_25deg.toml"), "--out", str(out),
                 "--no-progress", "--set", offset, *extra)
            logs[name] = read_log(out)
        import matplotlib
        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
        fig, axes = plt.subplots(1, 2, figsize=(11, 4.5), sharey=True)
        shifts = {}
        for ax, (name, log) in zip(axes, logs.items()):
            _, s = series(log, "/plant/truth", ("torsion_bar_torque_nm",
                                                "right_chamber_pressure_pa",
                                                "left_chamber_pressure_pa"))
            tq = s["torsion_bar_torque_nm"]
            p_load = s["right_chamber_pressure_pa"] - s["left_chamber_pressure_pa"]
            curve_name, valve = valve_from_log(log)
            tt = np.linspace(tq.min(), tq.max(), 400)
            ax.plot(tq, p_load / 1e5, ".", ms=1.5, alpha=0.4,
                    label="replay: p_R - p_L against the true torsion-bar torque")
            ax.plot(tt, [valve.load_pressure(x) / 1e5 for x in tt], "k-", lw=1.2,
                    label=f"configured boost curve '{curve_name}'")
            shifts[name] = curve_shift(tq, p_load, valve)
            ax.set_title(f"{name}: the sensor reads {args.offset_nm:g} Nm high\n"
                         f"the curve lies {shifts[name]:+.3f} Nm beside the configured one "
                         f"(above 20 bar)", fontsize=9)
            ax.set_xlabel("true torsion-bar torque [Nm]")
            ax.grid(True, alpha=0.3)
            ax.legend(fontsize=7, loc="upper left")
        axes[0].set_ylabel("load pressure [bar]")
        fig.tight_layout()
        args.out_dir.mkdir(parents=True, exist_ok=True)
        path = args.out_dir / "boost_calibration.png"
        save_figure(fig, path, "--out-dir", dpi=100)
        plt.close(fig)
    print("| run | the logged curve beside the configured one (true torque, above 20 bar) |")
    print("|---|---|")
    for name, s in shifts.items():
        print(f"| {name} | {s:+.3f} Nm |")
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
