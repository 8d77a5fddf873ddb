"""A record that shows every change: each `--set` and each step's `set` in record.json,
junit.xml and on the report's first screen, the hash of the effective configuration beside
the files' hashes; tightening a safety setting is allowed, loosening one is a deviation,
refused unless the run gives its reason (`--deviation`), and then recorded and shown, the
verdict reading "PASS with deviation"."""
import json
import xml.etree.ElementTree as ET

import pytest

from rig.config import RigSetup, parse_overrides
from rig.config.deviation import LOOSER, TIGHTER, safety_changes
from tests.adversarial import refused, run
from tests.conftest import ROOT

CC = ROOT / "config" / "closed_centre_ehps"
BENCH = CC / "bench.toml"


def plan(folder, step_set=()):
    lines = ['name = "changes"', f'bench = "{BENCH}"', "", "[[steps]]", 'name = "at rest"',
             f'scenario = "{CC / "scenarios/at_rest.toml"}"',
             "set = " + json.dumps(["scenario.duration_s=0.2", *step_set]),
             "[[steps.measures]]", 'measure = "fault_events"', "max = 0"]
    path = folder / "plan.toml"
    path.write_text("\n".join(lines) + "\n")
    return path


def rig_test(capsys, folder, *extra, step_set=()):
    out = folder / "out"
    code, stdout, err = run(capsys, "test", plan(folder, step_set), "--dut", "SN-1", "--sim",
                            "--no-progress", "--out", out, *extra)
    return code, stdout, err, out


def outputs(out):
    record = json.loads((out / "record.json").read_text())
    props = [(p.get("name"), p.get("value"))
             for p in ET.parse(out / "junit.xml").getroot().iter("property")]
    return record, props, (out / "report.html").read_text()


def first_screen(html):
    """What the report shows before its steps' table."""
    return html[:html.index("<h2>Steps</h2>")]


def test_a_set_that_tightens_a_limit_runs_and_shows_everywhere(tmp_path, capsys):
    code, stdout, err, out = rig_test(capsys, tmp_path, "--set", "limits.sensor_timeout_s=0.004")
    assert code == 0, err
    record, props, html = outputs(out)
    assert record["overrides"] == ["limits.sensor_timeout_s=0.004"]
    step = record["steps"][0]
    assert step["safety_changes"] == [{"key": "limits.sensor_timeout_s", "shipped": 0.005,
                                       "effective": 0.004, "how": TIGHTER}]
    assert record["deviation"] is None and record["verdict"] == "pass"
    assert ("set", "limits.sensor_timeout_s=0.004") in props
    assert ("set (at rest)", "scenario.duration_s=0.2") in props
    assert ("tightened (at rest)", "limits.sensor_timeout_s: 0.005 -> 0.004") in props
    assert ("config_effective_sha256 (at rest)", step["config_effective_sha256"]) in props
    assert "limits.sensor_timeout_s</code> tightened" in first_screen(html)
    assert "limits.sensor_timeout_s=0.004" in first_screen(html)
    assert step["config_effective_sha256"] in first_screen(html)
    assert "rig test: PASS: unit SN-1" in stdout


def test_the_effective_configuration_s_hash_is_the_configuration_s_not_its_spelling(tmp_path,
                                                                                     capsys):
    """The shipped value given by --set hashes as no --set at all; another value does not;
    the files' hashes are the same in all three."""
    hashes, files = [], []
    for i, extra in enumerate([(), ("--set", "limits.sensor_timeout_s=0.005"),
                               ("--set", "limits.sensor_timeout_s=0.004")]):
        d = tmp_path / str(i)
        d.mkdir()
        code, _, err, out = rig_test(capsys, d, *extra)
        assert code == 0, err
        record = outputs(out)[0]
        hashes.append(record["steps"][0]["config_effective_sha256"])
        files.append({k.rsplit("/", 1)[-1]: v for k, v in record["config_sha256"].items()
                      if not k.endswith("plan.toml")})
    assert hashes[0] == hashes[1] != hashes[2]
    assert files[0] == files[1] == files[2]


def test_a_set_that_loosens_a_limit_is_refused_naming_it(tmp_path, capsys):
    line = refused(capsys, ["test", plan(tmp_path), "--dut", "SN-1", "--sim", "--out",
                            tmp_path / "out", "--set", "limits.sensor_timeout_s=0.5"],
                   "limits.sensor_timeout_s loosened: 0.005 -> 0.5",
                   "loosening a safety setting is a deviation",
                   source="--set limits.sensor_timeout_s")
    assert "--deviation" in line and not (tmp_path / "out").exists()


def test_a_step_that_raises_a_safety_limit_needs_a_deviation(tmp_path, capsys):
    raise_limit = ["limits.signal.right_chamber_pressure_pa.max=199.0e5"]
    p = plan(tmp_path, raise_limit)
    refused(capsys, ["test", p, "--dut", "SN-1", "--sim", "--out", tmp_path / "out"],
            "limits.signal.right_chamber_pressure_pa.max loosened", source=str(p))
    reason = "NCR-118: the unit's relief is set 20 bar high; approved by QA (J. Doe)"
    code, stdout, err, out = rig_test(capsys, tmp_path, "--deviation", reason,
                                      step_set=raise_limit)
    assert code == 0, err
    record, props, html = outputs(out)
    assert record["verdict"] == "pass"
    shipped = RigSetup(BENCH, None, {}).bench.limits.signal["right_chamber_pressure_pa"].max
    assert record["deviation"] == {"reason": reason, "loosened": [
        {"step": "at rest", "key": "limits.signal.right_chamber_pressure_pa.max",
         "shipped": shipped, "effective": 199.0e5}]}
    assert "rig test: PASS with deviation: unit SN-1" in stdout
    screen = first_screen(html)
    assert "PASS with deviation" in screen and "NCR-118" in screen
    assert "limits.signal.right_chamber_pressure_pa.max" in screen
    assert ("deviation", reason) in props
    # and the step's own log says it, which rig inspect shows
    from rig.logs.reader import read_log
    run_meta = read_log(out / record["steps"][0]["log"]).metadata["rig.run"]
    assert run_meta["deviation"] == reason and run_meta["step"] == "at rest"
    assert run_meta["set"] == "scenario.duration_s=0.2 " + raise_limit[0]
    code, text, err = run(capsys, "inspect", out / record["steps"][0]["log"])
    assert code == 0 and f"deviation={reason}" in text


def test_a_deviation_with_nothing_loosened_is_refused(tmp_path, capsys):
    refused(capsys, ["test", plan(tmp_path), "--dut", "SN-1", "--sim", "--out",
                     tmp_path / "out", "--deviation", "just in case"],
            "loosens no safety setting", source="--deviation")
    refused(capsys, ["test", plan(tmp_path), "--dut", "SN-1", "--sim", "--out",
                     tmp_path / "out", "--deviation", "a\nb"], "1 to 500 printable",
            source="--deviation")


SHIPPED_SETUP = RigSetup(BENCH, None, {})
SHIPPED = SHIPPED_SETUP.bench


def test_the_safety_frame_s_timeout_is_compared_as_it_is_in_force():
    """The shipped bench names no timeout: in force, 1.5 frame intervals (1.5 ms). The same
    1.5 ms written out is no change; 1.2 ms is tighter."""
    def changes(value):
        run = RigSetup(BENCH, None, parse_overrides([f"bench_io.timeout_s={value}"]))
        return safety_changes(SHIPPED, run.bench, (SHIPPED_SETUP.bench_io_timeout_s,
                                                   run.bench_io_timeout_s))
    assert SHIPPED.bench_io.timeout_s is None
    assert changes(0.0015) == []
    assert changes(0.0012) == [("bench_io.timeout_s", 0.0015, 0.0012, TIGHTER)]


def test_who_may_enable_is_a_safety_setting():
    import grp
    group = grp.getgrgid(0).gr_name
    named = RigSetup(BENCH, None, parse_overrides([f'operator.group="{group}"'])).bench
    assert safety_changes(SHIPPED, named) == [("operator.group", None, group, TIGHTER)]
    assert safety_changes(named, SHIPPED) == [("operator.group", group, None, LOOSER)]


@pytest.mark.parametrize("sets, key, how", [
    (["limits.sensor_timeout_s=0.004"], "limits.sensor_timeout_s", TIGHTER),
    (["limits.sensor_timeout_s=0.006"], "limits.sensor_timeout_s", LOOSER),
    (["limits.watchdog_s=0.05"], "limits.watchdog_s", LOOSER),
    (["limits.max_consecutive_rejects=2"], "limits.max_consecutive_rejects", TIGHTER),
    (["limits.arm_cycles=5"], "limits.arm_cycles", LOOSER),
    (["limits.arm_cycles=50"], "limits.arm_cycles", TIGHTER),
    (["limits.signal.right_chamber_pressure_pa.max=1.0e7"],
     "limits.signal.right_chamber_pressure_pa.max", TIGHTER),
    (["limits.signal.rack_position_m.min=-0.065"], "limits.signal.rack_position_m.min",
     LOOSER),
    (["limits.signal.rack_position_m.min=-0.055"], "limits.signal.rack_position_m.min",
     TIGHTER),
    (["limits.signal.right_chamber_pressure_pa.fault=\"other\""],
     "limits.signal.right_chamber_pressure_pa.fault", LOOSER),
    (["operator.auto_enable=true"], "operator.auto_enable", LOOSER),
    (["bench_io.timeout_s=0.003"], "bench_io.timeout_s", LOOSER),
    (["bench_io.timeout_s=0.0012"], "bench_io.timeout_s", TIGHTER),
    (["bench_io.interlocks=[]"], "bench_io.interlocks", LOOSER),
    (["article.commands=[{name=\"right_meter_in_valve_frac\", min=0.0, max=0.5, safe=0.0},"
      "{name=\"right_meter_out_valve_frac\", min=0.0, max=1.0, safe=1.0},"
      "{name=\"left_meter_in_valve_frac\", min=0.0, max=1.0, safe=0.0},"
      "{name=\"left_meter_out_valve_frac\", min=0.0, max=1.0, safe=1.0},"
      "{name=\"load_valve_frac\", min=-1.0, max=1.0, safe=0.0}]"],
     "article.commands.right_meter_in_valve_frac.max", TIGHTER),
])
def test_each_safety_setting_has_its_direction(sets, key, how):
    run = RigSetup(BENCH, None, parse_overrides(sets))
    changes = {k: (a, b, h) for k, a, b, h in safety_changes(
        SHIPPED, run.bench, (SHIPPED_SETUP.bench_io_timeout_s, run.bench_io_timeout_s))}
    assert changes[key][2] == how, changes
    assert safety_changes(SHIPPED, SHIPPED) == []


def _with(bench, **limits):
    return bench.model_copy(update={"limits": bench.limits.model_copy(update=limits)})


def test_a_removed_signal_limit_and_plausibility_check_are_looser():
    name = next(iter(SHIPPED.limits.signal))
    doc = _with(SHIPPED, signal={k: v for k, v in SHIPPED.limits.signal.items() if k != name},
                plausibility=[])
    had_checks = bool(SHIPPED.limits.plausibility)
    changes = {k: h for k, _, _, h in safety_changes(SHIPPED, doc)}
    assert changes[f"limits.signal.{name}"] == LOOSER
    if had_checks:
        assert changes["limits.plausibility"] == LOOSER
    assert {k: h for k, _, _, h in safety_changes(doc, SHIPPED)}[f"limits.signal.{name}"] \
        == TIGHTER


def test_a_moved_safe_value_has_no_direction_and_is_a_deviation():
    """(The bench refuses one its DBC's start value disagrees with: only a DBC and bench
    changed together could move it; the comparison still calls it a deviation.)"""
    commands = [c.model_copy(update={"safe": 0.5}) if c.name == "left_meter_out_valve_frac"
                else c for c in SHIPPED.article.commands]
    doc = SHIPPED.model_copy(update={"article": SHIPPED.article.model_copy(
        update={"commands": commands})})
    assert safety_changes(SHIPPED, doc) == [
        ("article.commands.left_meter_out_valve_frac.safe", 1.0, 0.5, LOOSER)]
