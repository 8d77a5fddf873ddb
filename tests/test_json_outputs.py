"""Every `--json` of every command prints one strict JSON document (RFC 8259: no NaN, no
Infinity), parsed here by the standard library with non-finite constants refused, and
numbers are numbers (the run's metadata included)."""
import json

import pytest

from rig.cli import main
from tests.conftest import CONFIG, STEP


def strict(text):
    def refuse(constant):
        raise ValueError(f"non-finite {constant} in machine output")
    return json.loads(text, parse_constant=refuse)


@pytest.fixture(scope="module")
def logs(tmp_path_factory):
    d = tmp_path_factory.mktemp("json")
    a, b = d / "a.mcap", d / "b.mcap"
    assert main(["replay", str(STEP), "--out", str(a), "--no-progress", "--set",
                 "scenario.duration_s=1.0"]) == 0
    assert main(["replay", str(STEP), "--out", str(b), "--no-progress", "--set",
                 "scenario.duration_s=1.0", "--set", "controller.prefilter=lowpass"]) == 0
    trace = d / "a.blf"
    assert main(["export", str(a), str(trace)]) == 0
    return d, a, b, trace


def run_json(capsys, *argv):
    capsys.readouterr()
    code = main([str(x) for x in argv])
    out, err = capsys.readouterr()
    assert code == 0, err
    return strict(out)


def test_inspect_json_gives_numbers_as_numbers(logs, capsys):
    d, a, _, _ = logs
    s = run_json(capsys, "inspect", a, "--json")
    run = s["run"]
    assert isinstance(run["rate_hz"], float) and run["rate_hz"] == 1000.0
    assert isinstance(run["bus_load_percent"], float)
    assert isinstance(run["transport_delay_s"], float)
    assert isinstance(run["log_time_at_start_s"], float)
    assert run["start_utc"].endswith("+00:00")


def test_every_json_option_prints_strict_json(logs, capsys, tmp_path):
    d, a, b, trace = logs
    outputs = {
        "articles": run_json(capsys, "articles", "--json"),
        "inspect": run_json(capsys, "inspect", a, "--json"),
        "inspect folder": run_json(capsys, "inspect", d, "--json", "--workers", "1"),
        "compare": run_json(capsys, "inspect", a, "--compare", b, "--json"),
        "oscillation": run_json(capsys, "inspect", a, "--oscillation",
                                "sensors.load_pressure_bar", "--json"),
        "step": run_json(capsys, "inspect", a, "--step", "sensors.steering_wheel_angle_deg",
                         "--json"),
        "export": run_json(capsys, "export", a, tmp_path / "x.asc", "--json"),
        "open loop": run_json(capsys, "replay", "--can-log", trace, "--out",
                              tmp_path / "ol.mcap", "--json", "--no-progress"),
        "analyze": run_json(capsys, "analyze", "--json"),
        "modal": run_json(capsys, "analyze", "--bench",
                          CONFIG.parent / "hps_variable_ratio" / "bench.toml", "--json"),
    }
    assert [r["article"] for r in outputs["articles"]][0] == "closed_centre_ehps"
    assert {r["measure"] for r in outputs["compare"]["rows"]} >= {"messages", "fault events"}
    assert outputs["compare"]["a"]["file"] == str(a)
    assert isinstance(outputs["step"]["rise_time_s"], float)
    assert outputs["export"]["frames"] > 0
    assert len(outputs["inspect folder"]) == 2
    for name, doc in outputs.items():
        assert doc, name
