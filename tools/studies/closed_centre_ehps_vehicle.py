"""The closed-centre rig against the vehicle-tyre load model: the four vehicle scenarios
replayed (parking, the 20 km/h slalom, the 80 km/h step steer and sine sweep), the load
cylinder's tracking of the model's rack force, and the model's own shapes: rack force
against road-wheel angle at standstill (the bore torque's loop) and against lateral
acceleration at speed (a slowly rising steer, the steady-state cornering of ISO 4138).

    .venv/bin/python tools/studies/closed_centre_ehps_vehicle.py [--out-dir docs]

Writes vehicle_tyre.png and vehicle_tyre.json (the logs under runs/vehicle) and prints the
tracking table in Markdown. About 15 s on 2 cores.
"""
import argparse
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))

from rig.config import RigSetup, parse_overrides  # noqa: E402
from rig.logs.reader import read_log  # noqa: E402
from rig.outputs import save_figure, write_text_output  # noqa: E402
from rig.sim.replay import replay  # noqa: E402
from rig.strict_json import dumps  # noqa: E402
from rig.units import DEG  # noqa: E402
from rig_controllers.closed_centre_ehps import vehicle_model  # noqa: E402
from rig_controllers.vehicle_tyre import VehicleState  # noqa: E402

CONFIG = ROOT / "config/closed_centre_ehps"
SCENARIOS = ("parking", "slalom_20kmh", "step_steer_80kmh", "sine_sweep_80kmh")


def replay_scenario(name, logs):
    setup = RigSetup(CONFIG / "bench.toml", CONFIG / f"scenarios/{name}.toml",
                     parse_overrides([]))
    path = logs / f"{name}.mcap"
    result = replay(setup, path)
    log = read_log(path)
    ctrl = log.channels["/rig/controller"].payloads
    sens = log.channels["/rig/sensors"].payloads
    series = {
        "t_s": np.arange(len(ctrl)) * setup.period_s,
        "reference_n": np.array([p["load_force_reference_n"] for p in ctrl]),
        "force_n": np.array([p["load_cylinder_force_n"] for p in sens]),
        "rack_m": np.array([p["rack_position_m"] for p in sens]),
        "ay": np.array([p["vehicle_lateral_acceleration_m_s2"] for p in ctrl]),
        "yaw_rate": np.array([p["vehicle_yaw_rate_rad_s"] for p in ctrl]),
        "pressure_pa": np.array([p["load_pressure_pa"] for p in sens]),
        "torque_nm": np.array([p["torsion_bar_torque_nm"] for p in sens])}
    err = series["force_n"] - series["reference_n"]
    peak = float(np.max(np.abs(series["reference_n"])))
    summary = {"final_state": result.final_state, "faults": result.fault_count,
               "peak_reference_n": peak,
               "tracking_rms_n": float(np.sqrt(np.mean(err ** 2))),
               "tracking_max_n": float(np.max(np.abs(err))),
               "tracking_rms_percent_of_peak": float(100 * np.sqrt(np.mean(err ** 2)) / peak),
               "peak_lateral_acceleration_m_s2": float(np.max(np.abs(series["ay"]))),
               "peak_yaw_rate_rad_s": float(np.max(np.abs(series["yaw_rate"]))),
               "peak_torsion_bar_torque_nm": float(np.max(np.abs(series["torque_nm"]))),
               "peak_load_pressure_bar": float(np.max(np.abs(series["pressure_pa"])) / 1e5)}
    return setup, series, summary


def model_alone(setup, speed_kmh, rack_positions):
    """The model stepped through rack_positions at a speed: (rack force, states)."""
    over = {("scenario", "vehicle", "speed_kmh"): speed_kmh}
    s_setup = RigSetup(CONFIG / "bench.toml", CONFIG / "scenarios/step_steer_80kmh.toml", over)
    return vehicle_model(s_setup).response(rack_positions)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out-dir", default=str(ROOT / "docs"))
    args = ap.parse_args(argv)
    out = Path(args.out_dir)
    logs = ROOT / "runs/vehicle"
    logs.mkdir(parents=True, exist_ok=True)
    runs = {name: replay_scenario(name, logs) for name in SCENARIOS}
    setup = runs["parking"][0]
    arm = setup.plant.vehicle.steering_arm_m
    # steady-state cornering: the wheel angle rising slowly (2 deg/s at the road wheels)
    speeds = (40.0, 80.0)
    ramp = {}
    for kmh in speeds:
        n = 8000
        delta = np.linspace(0.0, 16 * DEG, n)
        force, states = model_alone(setup, kmh, delta * arm)
        ramp[kmh] = (states[:, VehicleState.LATERAL_ACCELERATION], force)

    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(2, 2, figsize=(11, 8))
    _, park, _ = runs["parking"]
    a = ax[0, 0]
    a.plot(park["rack_m"] / arm / DEG, park["reference_n"] / 1e3, label="model (reference)")
    a.plot(park["rack_m"] / arm / DEG, park["force_n"] / 1e3, lw=0.8, alpha=0.8,
           label="load cylinder (measured)")
    a.set(xlabel="road-wheel angle (deg)", ylabel="rack force (kN)",
          title="parking at standstill: bore torque, elastic then sliding")
    a.legend(loc="upper right")
    a = ax[0, 1]
    for kmh in speeds:
        ay, force = ramp[kmh]
        a.plot(ay, -force / 1e3, label=f"model, {kmh:g} km/h, slow ramp")
    for name in ("slalom_20kmh", "sine_sweep_80kmh"):
        _, s, _ = runs[name]
        a.plot(s["ay"], -s["force_n"] / 1e3, lw=0.5, alpha=0.6, label=f"rig, {name}")
    a.set(xlabel="lateral acceleration (m/s²)", ylabel="rack force against the turn (kN)",
          title="rolling: aligning moment over the steering arm")
    a.legend(fontsize=8)
    _, step, _ = runs["step_steer_80kmh"]
    a = ax[1, 0]
    a.plot(step["t_s"], step["reference_n"] / 1e3, label="rack force reference (kN)")
    a.plot(step["t_s"], step["force_n"] / 1e3, lw=0.8, label="load cylinder (kN)")
    a.plot(step["t_s"], step["ay"], label="lateral acceleration (m/s²)")
    a.plot(step["t_s"], 10 * step["yaw_rate"], label="yaw rate (10 rad/s)")
    a.set(xlabel="time (s)", title="step steer, 80 km/h, 50 deg at the wheel")
    a.legend(fontsize=8)
    _, sweep, _ = runs["sine_sweep_80kmh"]
    a = ax[1, 1]
    a.plot(sweep["t_s"], sweep["reference_n"] / 1e3, lw=0.6, label="reference (kN)")
    a.plot(sweep["t_s"], (sweep["force_n"] - sweep["reference_n"]) / 1e3, lw=0.6,
           label="tracking error (kN)")
    a.set(xlabel="time (s) (0.2 Hz at 0.5 s to 2 Hz at 20.5 s)",
          title="sine sweep, 80 km/h, 20 deg at the wheel")
    a.legend(fontsize=8)
    fig.tight_layout()
    save_figure(fig, out / "vehicle_tyre.png", "--out-dir", dpi=110)
    summary = {name: s for name, (_, _, s) in runs.items()}
    write_text_output(out / "vehicle_tyre.json", "--out-dir",
                      lambda fh: fh.write(dumps(summary, indent=1)))
    print("| scenario | peak reference | tracking rms | tracking max | peak a_y | "
          "peak torsion-bar torque | peak load pressure | final state |")
    print("|---|---|---|---|---|---|---|---|")
    for name, s in summary.items():
        print(f"| {name} | {s['peak_reference_n']:.0f} N | {s['tracking_rms_n']:.0f} N "
              f"({s['tracking_rms_percent_of_peak']:.1f} %) | {s['tracking_max_n']:.0f} N | "
              f"{s['peak_lateral_acceleration_m_s2']:.2f} m/s² | "
              f"{s['peak_torsion_bar_torque_nm']:.1f} Nm | "
              f"{s['peak_load_pressure_bar']:.1f} bar | {s['final_state']} |")


if __name__ == "__main__":
    main()
