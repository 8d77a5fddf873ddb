"""Log analysis: oscillation episodes, step-response figures, boost curve from a log,
comparison of two runs."""
import math

import numpy as np
import pytest

from rig.cli import main
from rig.logs.signals import oscillation_events, step_response
from rig_controllers.closed_centre_ehps import valve as cc_valve
from tests.conftest import make_setup

FS = 1000.0


def test_oscillation_episode_found_with_its_onset_end_frequency_and_amplitude():
    t = np.arange(0, 3.0, 1 / FS)
    x = 50 * np.sin(2 * math.pi * 1.0 * t)
    burst = (t >= 1.0) & (t < 1.5)
    x = x + np.where(burst, 3.0 * np.sin(2 * math.pi * 70.0 * t), 0.0)
    ev = oscillation_events(t, x, FS, threshold=1.0)
    assert len(ev) == 1
    e = ev[0]
    assert e["onset_s"] == pytest.approx(1.0, abs=0.1)
    assert e["end_s"] == pytest.approx(1.5, abs=0.1)
    assert e["frequency_hz"] == pytest.approx(70.0, abs=2.0)
    assert e["amplitude"] == pytest.approx(3.0, rel=0.1)
    assert e["envelope_rms"] == pytest.approx(3.0 / math.sqrt(2), rel=0.1)


def test_no_episode_in_a_clean_manoeuvre():
    t = np.arange(0, 3.0, 1 / FS)
    assert oscillation_events(t, 50 * np.sin(2 * math.pi * t), FS, threshold=0.5) == []


def test_step_figures_of_a_first_order_response():
    tau = 0.05
    t = np.arange(0, 1.0, 1e-4)
    y = np.where(t >= 0.1, 1 - np.exp(-(t - 0.1) / tau), 0.0)
    r = step_response(t, y, t_step=0.1)
    assert r["rise_time_s"] == pytest.approx(tau * math.log(9), rel=0.01)
    assert r["overshoot_percent"] == pytest.approx(0.0, abs=1e-3)
    assert r["settling_time_s"] == pytest.approx(tau * math.log(50), rel=0.01)


def test_step_overshoot_of_a_second_order_response():
    from scipy import signal
    zeta, wn = 0.3, 2 * math.pi * 5
    t = np.linspace(0, 3, 30001)
    _, y = signal.step(([wn ** 2], [1, 2 * zeta * wn, wn ** 2]), T=t)
    r = step_response(t, y, t_step=0.0)
    assert r["overshoot_percent"] == pytest.approx(
        100 * math.exp(-math.pi * zeta / math.sqrt(1 - zeta ** 2)), rel=0.01)


@pytest.fixture(scope="module")
def lowpass_log(tmp_path_factory):
    from rig.sim.replay import replay
    p = tmp_path_factory.mktemp("lp") / "lp.mcap"
    replay(make_setup(**{"controller.prefilter": "lowpass"}), p)
    return p


def test_inspect_finds_the_50hz_oscillation(lowpass_log, capsys):
    import json
    assert main(["inspect", str(lowpass_log), "--oscillation", "sensors.load_pressure_bar",
                 "--threshold", "1", "--json"]) == 0
    rep = json.loads(capsys.readouterr().out)
    assert len(rep["events"]) >= 10                       # one per high-pressure phase
    assert all(60 <= e["frequency_hz"] <= 80 for e in rep["events"][:-1])


def test_boost_curve_from_the_log_is_the_configured_one(default_replay):
    from rig_controllers.closed_centre_ehps.boost_log import valve_from_log
    name, valve = valve_from_log(default_replay[1])
    ref = cc_valve(make_setup(), "original")
    assert name == "original"
    for torque in (-4.0, 0.5, 2.0, 4.4):
        assert valve.load_pressure(torque, 0.1) == pytest.approx(ref.load_pressure(torque, 0.1))


def test_boost_curve_plot_and_compare(default_replay, lowpass_log, tmp_path, capsys):
    png = tmp_path / "bc.png"
    assert main(["inspect", default_replay[0].path, "--boost-curve", str(png)]) == 0
    assert png.read_bytes()[:4] == b"\x89PNG"
    assert main(["inspect", default_replay[0].path, "--compare", str(lowpass_log)]) == 0
    out = capsys.readouterr().out
    line = [ln for ln in out.splitlines()
            if ln.startswith("load_pressure [bar] oscillation episodes")][0]
    assert line.split()[-2:] == ["0", "12"]
    png2 = tmp_path / "cmp.png"
    assert main(["inspect", default_replay[0].path, "--compare", str(lowpass_log), "--plot",
                 "sensors.load_pressure_bar", "-o", str(png2)]) == 0
    assert png2.stat().st_size > 1000


def test_compare_takes_any_articles_signals(tmp_path, capsys):
    """Two runs of an article other than the closed-centre rig side by side: a row for every
    measurement both logs have, the oscillation rows for each pressure among them, and
    the figures the logs' own values give."""
    from rig.config import default_bench, default_scenario
    from rig.logs.inspect import compare_table
    from rig.logs.reader import read_log
    bench = default_bench("steering_unit_end_stop")
    logs = []
    for i, duration in enumerate((0.5, 0.8)):
        out = tmp_path / f"es{i}.mcap"
        assert main(["replay", str(default_scenario(bench)), "--out", str(out),
                     "--set", f"scenario.duration_s={duration}", "--no-progress"]) == 0
        logs.append(read_log(out))
    capsys.readouterr()
    assert main(["inspect", str(logs[0].path), "--compare", str(logs[1].path)]) == 0
    rows = {r["measure"]: (r["a"], r["b"]) for r in compare_table(*logs)["rows"]}
    from rig.logs.fields import quantity
    fields = [f for f in logs[0].channels["/rig/sensors"].fields if f != "cycle"]
    assert fields and all(any(m.startswith(quantity(f) + " [") and m.endswith("max |x|")
                              for m in rows) for f in fields)
    wheel = logs[1].channels["/rig/sensors"]
    speeds = [p["steering_wheel_speed_rad_s"] for p in wheel.payloads]
    assert rows["steering_wheel_speed [deg/s] max |x|"][1] == pytest.approx(
        max(abs(v) for v in speeds) * 180.0 / math.pi)
    pressures = [f for f in fields if f.endswith("_pa")]
    assert pressures and all(f"{f[:-3]} [bar] oscillation episodes" in rows for f in pressures)
