"""Adversarial suite: every family of bad input, misuse and damage, by construction.

Each case asserts the promise of the README: exit 2, one stderr line `rig: SOURCE: problem`
naming where the problem is, no traceback, no pre-existing file changed. Generated cases
(hypothesis, derandomized: the same cases every run) cover every numeric config key and
the bytes of DBC, CSV and MCAP inputs. The signals family runs processes in
test_daemon_process.py.
"""
import json
import math
import os
import shutil
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from pydantic import BaseModel

from rig.config import Article
from rig.outputs import OutputFile
from rig_plant_models.closed_centre_ehps import BoostCurveConfig, PlantConfig
from tests.adversarial import existing_file, refused, refused_or_accepted, run
from tests.conftest import BENCH, CONFIG, ROOT, SINE

GENERATED = settings(max_examples=40, derandomize=True, deadline=None, database=None,
                     suppress_health_check=[HealthCheck.function_scoped_fixture,
                                            HealthCheck.too_slow])


def numeric_keys(model, prefix=()):
    """Every int/float key of a config model, as the --set key that addresses it."""
    import types
    for name, f in model.model_fields.items():
        ann = f.annotation
        if isinstance(ann, types.UnionType) and len(ann.__args__) == 2 \
                and type(None) in ann.__args__:     # an optional table: its model's keys
            ann = next(a for a in ann.__args__ if a is not type(None))
        if isinstance(ann, type) and issubclass(ann, BaseModel):
            yield from numeric_keys(ann, prefix + (name,))
        elif ann in (int, float) or ann == float | None:
            yield ".".join(prefix + (name,))


ARTICLE = Article("closed_centre_ehps", "test")
LIMIT_KEYS = [f"limits.signal.{name}.{bound}" for name, bound in (
    ("right_chamber_pressure_pa", "max"), ("left_chamber_pressure_pa", "max"),
    ("rack_position_m", "min"), ("rack_position_m", "max"))]
TARE_KEYS = [f"calibration.tare_max_std.{name}" for name in (
    "torsion_bar_torque_nm", "steering_wheel_angle_rad", "rack_position_m",
    "load_cylinder_force_n")]
BENCH_KEYS = list(numeric_keys(ARTICLE.bench_model)) + LIMIT_KEYS + TARE_KEYS
PLANT_KEYS = ["plant." + k for k in numeric_keys(PlantConfig)]
BOOST_KEYS = ["boost_curves.original." + k for k in numeric_keys(BoostCurveConfig)]
SCENARIO_KEYS = ["scenario." + k for k in numeric_keys(ARTICLE.scenario_model)]
ALL_NUMERIC_KEYS = BENCH_KEYS + PLANT_KEYS + BOOST_KEYS + SCENARIO_KEYS


@pytest.fixture
def precious(tmp_path):
    """An existing output file that a failed run must leave exactly as it was."""
    return existing_file(tmp_path / "precious.mcap")


def replay_argv(out, *sets, scenario=SINE, bench=BENCH):
    argv = ["replay", scenario, "--out", out, "--bench", bench, "--no-progress"]
    for s in sets:
        argv += ["--set", s]
    return argv


# --- 2. non-finite and absurd numbers -------------------------------------------------------
def toml_numbers(doc, prefix=""):
    for k, v in doc.items():
        if isinstance(v, dict):
            yield from toml_numbers(v, f"{prefix}{k}.")
        elif isinstance(v, (int, float)) and not isinstance(v, bool):
            yield prefix + k


def test_the_key_list_covers_every_number_in_the_shipped_configs():
    files = {"": CONFIG / "bench.toml", "plant.": CONFIG / "plant.toml",
             "scenario.": SINE}
    for prefix, path in files.items():
        keys = {prefix + k for k in toml_numbers(tomllib.loads(path.read_text()))}
        assert keys and keys <= set(ALL_NUMERIC_KEYS), keys - set(ALL_NUMERIC_KEYS)
    boost = tomllib.loads((CONFIG / "boost_curves.toml").read_text())["original"]
    # every number of every curve is a key the adversarial suite mutates (the original
    # curve's; pump_flow_m3_s is optional, set by the flat curve)
    curves = tomllib.loads((CONFIG / "boost_curves.toml").read_text())
    assert {"boost_curves.original." + k for c in curves.values() for k in c} == set(BOOST_KEYS)
    assert set(boost) < set(curves["flat"])


@pytest.mark.parametrize("key", ALL_NUMERIC_KEYS)
@pytest.mark.parametrize("bad", ["nan", "inf", "-inf", "1e300", "-1e300", '"12"', "true"])
def test_every_numeric_key_refuses_non_finite_absurd_and_mistyped_values(key, bad, capsys,
                                                                          precious):
    refused(capsys, replay_argv(precious, f"{key}={bad}"), key, keep=[precious],
            source=f"--set {key}")


@GENERATED
@given(key=st.sampled_from(ALL_NUMERIC_KEYS),
       value=st.one_of(st.floats(allow_nan=True, allow_infinity=True),
                       st.integers(min_value=-10**30, max_value=10**30)))
def test_generated_values_are_run_or_refused_cleanly(key, value, capsys, tmp_path_factory):
    out = tmp_path_factory.mktemp("gen") / "precious.mcap"
    existing_file(out)
    text = repr(float(value)) if isinstance(value, float) else str(value)
    text = {"nan": "nan", "inf": "inf", "-inf": "-inf"}.get(text, text)
    code, _ = refused_or_accepted(capsys, replay_argv(out, f"{key}={text}",
                                                   "scenario.duration_s=0.02")
                               if key != "scenario.duration_s" else
                               replay_argv(out, f"{key}={text}"), keep=[out])
    if code == 0:
        assert out.read_bytes()[:8] == b"\x89MCAP0\r\n"      # replaced only when complete


def article_keys(name):
    """(bench, a scenario, every numeric --set key) of an article: its bench, plant and
    scenario tables."""
    art = Article(name, "test")
    folder = ROOT / "config" / name
    keys = (list(numeric_keys(art.bench_model)) + ["plant." + k for k in
                                                    numeric_keys(art.plant_model)]
            + ["scenario." + k for k in numeric_keys(art.scenario_model)])
    bench = folder / "bench.toml"
    scenario = ROOT / "config" / name / tomllib.loads(bench.read_text())["article"][
        "default_scenario"]
    return [(bench, scenario, k) for k in keys]


EVERY_ARTICLE_KEY = [c for name in ("closed_centre_ehps", "wheel_loader_osp",
                                    "steering_unit_end_stop", "hps_variable_ratio")
                     for c in article_keys(name)]


@GENERATED
@given(case=st.sampled_from(EVERY_ARTICLE_KEY),
       value=st.sampled_from(["1e-300", "5e-324", "1e-30", "1e-12", "-1e-300", "0.0", "0"]))
def test_tiny_and_zero_values_of_every_article_s_keys_are_run_or_refused(case, value, capsys,
                                                                        tmp_path_factory):
    """A tiny positive value passes a range open at zero and then divides: every article's
    every number, set to a tiny, zero or negative-tiny value, runs (a complete log) or is
    refused in one line; never a ZeroDivisionError or an infinite command."""
    bench, scenario, key = case
    out = tmp_path_factory.mktemp("tiny") / "precious.mcap"
    existing_file(out)
    sets = [f"{key}={value}"] + ([] if key == "scenario.duration_s" else
                                 ["scenario.duration_s=0.05"])
    code, _ = refused_or_accepted(capsys, replay_argv(out, *sets, scenario=scenario,
                                                      bench=bench), keep=[out])
    if code == 0:
        assert out.read_bytes()[:8] == b"\x89MCAP0\r\n"


@pytest.mark.parametrize("article, key", [
    ("closed_centre_ehps", "plant.hydraulics.flow_coefficient"),
    ("closed_centre_ehps", "plant.open_centre.pump_flow_m3_s"),
    ("closed_centre_ehps", "boost_curves.flat.pump_flow_m3_s"),
    ("wheel_loader_osp", "plant.hydraulics.flow_coefficient"),
    ("wheel_loader_osp", "plant.mechanics.spool_inertia_kgm2"),
    ("steering_unit_end_stop", "plant.hydraulics.flow_coefficient"),
    ("steering_unit_end_stop", "plant.mechanics.sleeve_inertia_kgm2"),
    ("hps_variable_ratio", "plant.supply_line.hose.diameter_m"),
])
def test_a_divisor_is_bounded_away_from_zero(article, key, capsys, precious):
    """The divisors that a tiny positive value once took to a ZeroDivisionError: each has
    a physical floor (its reason where it is declared) and 1e-300 is refused naming it."""
    bench = ROOT / "config" / article / "bench.toml"
    scenario = next((ROOT / "config" / article / "scenarios").glob("*.toml"))
    refused(capsys, replay_argv(precious, f"{key}=1e-300", scenario=scenario, bench=bench),
            key.split(".", 1)[1], keep=[precious], source=f"--set {key}")


@pytest.mark.parametrize("literal", ["nan", "inf", "-inf", "+inf", "1e999"])
def test_non_finite_numbers_in_the_toml_file_are_refused_naming_the_file(literal, config_copy,
                                                                       capsys, precious):
    plant = config_copy / "plant.toml"
    text = plant.read_text().replace("bulk_modulus_pa = 8.7e8", f"bulk_modulus_pa = {literal}")
    plant.write_text(text)
    refused(capsys, replay_argv(precious, bench=config_copy / "bench.toml"),
            "hydraulics.bulk_modulus_pa", keep=[precious, plant], source=str(plant))


def test_a_duration_shorter_than_one_period_is_refused(capsys, precious):
    refused(capsys, replay_argv(precious, "scenario.duration_s=1e-6"), "one loop period",
            keep=[precious], source="--set scenario.duration_s")


@pytest.mark.parametrize("duration", ["nan", "inf", "-1", "0", "1e300", "x"])
def test_run_duration_must_be_a_finite_positive_number(duration, capsys, tmp_path):
    refused(capsys, ["run", "--sim-plant", "--log-dir", tmp_path, "--duration", duration],
            source="--duration")
    assert list(tmp_path.iterdir()) == []          # refused before a log was started


def test_infinite_watchdog_is_refused_not_a_disabled_check(capsys, precious):
    refused(capsys, replay_argv(precious, "limits.watchdog_s=inf"), "finite",
            keep=[precious], source="--set limits.watchdog_s")


def test_a_plant_that_diverges_ends_with_one_line_and_keeps_the_old_log(capsys, precious,
                                                                       tmp_path):
    # within every bound, but a 10 g rack on a 1e9 N/m tyre: a 50 kHz mode that no 0.1 ms
    # fixed step integrates
    line = refused(capsys, replay_argv(precious, "plant.tyre.stiffness_n_per_m=1e9",
                                       "plant.mechanics.rack_mass_kg=1e-2",
                                       "scenario.duration_s=0.5"),
                   "the simulated plant diverged", "plant.tyre.stiffness_n_per_m",
                   keep=[precious], source=str(CONFIG / "plant.toml"))
    from rig.logs.reader import read_log
    from rig.outputs import partial_name
    assert f"what was logged is in {partial_name(precious)}" in line
    events = read_log(partial_name(precious)).topic("/rig/events").payloads
    assert events[-1]["kind"] == "plant" and "diverged" in events[-1]["detail"]


# --- 3. values that contradict each other -------------------------------------------------
@pytest.mark.parametrize("sets,needle,source", [
    (["controller.prefilter=lowpass", "controller.prefilter_break_hz=600"], "Nyquist",
     "--set controller.prefilter_break_hz"),
    (["pressure_loop.crossover_hz=500"], "Nyquist", "--set pressure_loop.crossover_hz"),
    (["loop.rate_hz=250"], "GenMsgCycleTime is 1 ms", "--set loop.rate_hz"),
    (["limits.sensor_timeout_s=0.0005"], "shorter than one loop period",
     "--set limits.sensor_timeout_s"),
    (["limits.watchdog_s=0.0001"], "shorter than one loop period", "--set limits.watchdog_s"),
    (["limits.signal.right_chamber_pressure_pa.max=4e7", "plant.hydraulics.supply_pressure_pa=4.5e7"],
     "outside the DBC range", "--set limits.signal.right_chamber_pressure_pa.max"),
    (["limits.signal.rack_position_m.max=0.09"], "outside the DBC range",
     "--set limits.signal.rack_position_m.max"),
    (["limits.signal.right_chamber_pressure_pa.max=2.5e7"], "above the supply pressure",
     "--set limits.signal.right_chamber_pressure_pa.max"),
    (["limits.signal.rack_position_m.min=0.07"], "needs min < max",
     "--set limits.signal.rack_position_m.min"),
    (['limits.signal.nonsense_m={max=1.0, fault="x"}'], "not one of the article's measurements",
     "--set limits.signal.nonsense_m"),
    (['article.name="wheelbarrow"'], "no test article", "--set article.name"),
    (["plant.hydraulics.supply_pressure_pa=4e7"], "outside the DBC range",
     "--set plant.hydraulics.supply_pressure_pa"),
    (["boost_curves.original.area_min_m2=7e-6"], "area_min_m2 < area_centre_m2",
     "--set boost_curves.original.area_min_m2"),
    (["plant.servo_valve.natural_frequency_hz=1000"], "too fast",
     "--set plant.servo_valve.natural_frequency_hz"),
])
def test_contradicting_values_are_refused_naming_the_option(sets, needle, source, capsys,
                                                           precious):
    refused(capsys, replay_argv(precious, *sets), needle, keep=[precious], source=source)


def dbc_with(config_copy, old, new):
    dbc = config_copy / "closed_centre_ehps.dbc"
    text = dbc.read_text()
    assert old in text
    dbc.write_text(text.replace(old, new))
    return dbc


def test_a_dbc_scale_too_fine_for_its_range_is_refused(config_copy, capsys, precious):
    # 16 bits at 0.0001 Nm hold +-3.28 Nm: the plant's 11.7 Nm would saturate in the frame
    dbc = dbc_with(config_copy, "torsion_bar_torque : 0|16@1- (0.001,0) [-30|30]",
                   "torsion_bar_torque : 0|16@1- (0.0001,0) [-30|30]")
    refused(capsys, replay_argv(precious, bench=config_copy / "bench.toml"),
            "cannot be held by 16 bits", keep=[precious], source=str(dbc))


# --- 4. types coerced instead of refused; --set for every key --------------------------------
@pytest.mark.parametrize("setting,needle", [
    ('can.fd="yes"', "valid boolean"), ("loop.rate_hz=true", "valid number"),
    ("limits.arm_cycles=2.5", "valid integer"), ("can.bitrate=1e6", "valid integer"),
    ('controller.prefilter="fast"', "prefilter"), ("controller=1", "controller"),
    ("plant.mechanics=3", "mechanics"), ("nonsense.key=1", "unknown key"),
])
def test_types_are_strict_and_errors_name_the_set_option(setting, needle, capsys, precious):
    key = setting.split("=")[0]
    refused(capsys, replay_argv(precious, setting), needle, keep=[precious],
            source=f"--set {key}")


def test_set_plant_and_dbc_name_other_files(config_copy, tmp_path, capsys):
    plant = config_copy / "plant.toml"
    plant.write_text(plant.read_text().replace("column_friction_nm = 0.3", "column_friction_nm = 0.7"))
    dbc = config_copy / "closed_centre_ehps.dbc"
    out = tmp_path / "r.mcap"
    code, _, err = run(capsys, *replay_argv(out, f"plant={plant}", f"dbc={dbc}",
                                            "scenario.duration_s=0.05"))
    assert code == 0, err
    from rig.logs.reader import read_log
    cfg = read_log(out).metadata["rig.config"]
    assert json.loads(cfg["plant.toml"])["mechanics"]["column_friction_nm"] == 0.7
    # a missing file named by --set is blamed on the option
    refused(capsys, replay_argv(out, f"plant={tmp_path / 'nope.toml'}"), "file not found",
            source="--set plant", keep=[out])
    refused(capsys, replay_argv(out, f"dbc={tmp_path / 'nope.dbc'}"), "not found",
            source="--set dbc", keep=[out])


# --- 5. DBC semantics ----------------------------------------------------------------------
@pytest.mark.parametrize("old,new,needle", [
    (' SG_ load_valve : 0|16@1- (0.005,0) [-100|100] "%" PLANT',
     ' SG_ load_valve : 0|16@1- (0.005,0) [-100|100] "%" PLANT\n'
     ' SG_ spare : 20|4@1+ (1,0) [0|15] "" PLANT', "signal spare is not one"),
    (' SG_ load_cylinder_force : 0|16@1- (1,0) [-30000|30000] "N" RIG',
     ' SG_ load_cylinder_force : 0|16@1- (1,0) [-30000|30000] "N" RIG\n'
     ' SG_ spare_temp : 20|4@1+ (1,0) [0|15] "" RIG', "signal spare_temp is not one"),
    ('(0.005,0) [-100|100] "%" PLANT', '(0,0) [-100|100] "%" PLANT', "scale"),
    ("BO_ 513 COMMAND_LOAD: 4 RIG", "BO_ 512 COMMAND_LOAD: 4 RIG", "0x200"),
    ('BA_ "GenMsgCycleTime" BO_ 1280 100;',
     'BA_ "GenMsgCycleTime" BO_ 1280 100;\nSIG_VALTYPE_ 274 load_cylinder_force : 1;',
     "float signals"),
    (' SG_ rig_state : 0|4@1+ (1,0) [0|15] "" PLANT',
     ' SG_ rig_state : 0|4@1+ (1,0) [0|15] "" PLANT\n SG_ spare : 40|8@1+ (1,0) [0|255] "" PLANT',
     "RIG_STATUS"),
    ("(0.025,0) [0|100]", "(0.025,0) [100|0]", "range"),
])
def test_dbc_semantics_are_checked_at_load(old, new, needle, config_copy, capsys, precious):
    dbc = dbc_with(config_copy, old, new)
    refused(capsys, replay_argv(precious, bench=config_copy / "bench.toml"), needle,
            keep=[precious, dbc])


def dbc_mutations():
    """Byte-level damage of the DBC: a flipped, dropped or inserted byte somewhere."""
    text = (CONFIG / "closed_centre_ehps.dbc").read_bytes()
    return st.tuples(st.integers(0, len(text) - 1), st.sampled_from(["flip", "drop", "insert"]),
                     st.integers(0, 255))


@GENERATED
@given(m=dbc_mutations())
def test_damaged_dbc_bytes_are_run_or_refused_cleanly(m, capsys, tmp_path_factory):
    cfg = tmp_path_factory.mktemp("dbc") / "config"
    shutil.copytree(CONFIG, cfg)
    data = bytearray((cfg / "closed_centre_ehps.dbc").read_bytes())
    pos, kind, byte = m
    if kind == "flip":
        data[pos] ^= byte or 0x20
    elif kind == "drop":
        del data[pos]
    else:
        data.insert(pos, byte)
    (cfg / "closed_centre_ehps.dbc").write_bytes(bytes(data))
    out = existing_file(cfg / "precious.mcap")
    refused_or_accepted(capsys, replay_argv(out, "scenario.duration_s=0.01",
                                            bench=cfg / "bench.toml"), keep=[out])


# --- CSV tables ----------------------------------------------------------------------------
def table_scenario(tmp_path, csv_bytes):
    (tmp_path / "t.csv").write_bytes(csv_bytes)
    sc = tmp_path / "t.toml"
    sc.write_text('name = "t"\nduration_s = 0.02\n[profile]\nkind = "table"\nfile = "t.csv"\n'
                  '[driver]\nkp_nm_per_rad = 300.0\nki_nm_per_rad_s = 1500.0\n'
                  'kd_nms_per_rad = 4.0\n')
    return sc


@pytest.mark.parametrize("row,needle", [("0.5,nan", "finite"), ("inf,3", "finite"),
                                        ("0.5,1e9", "angle_deg"), ("0.5,", "not a number"),
                                        ("-1,3", "time_s"), ("0.0,3", "increasing")])
def test_bad_csv_rows_are_refused_naming_the_line(row, needle, tmp_path, capsys, precious):
    sc = table_scenario(tmp_path, f"time_s,angle_deg\n0.0,0.0\n{row}\n2.0,1.0\n".encode())
    refused(capsys, replay_argv(precious, scenario=sc), needle, keep=[precious],
            source=str(tmp_path / "t.csv"))


@GENERATED
@given(data=st.binary(max_size=200) | st.text(alphabet="0123456789.,-+einfa\n\r \"",
                                               max_size=120).map(str.encode))
def test_generated_csv_bytes_are_run_or_refused_cleanly(data, capsys, tmp_path_factory):
    d = tmp_path_factory.mktemp("csv")
    sc = table_scenario(d, b"time_s,angle_deg\n" + data)
    out = existing_file(d / "precious.mcap")
    refused_or_accepted(capsys, replay_argv(out, scenario=sc), keep=[out])


# --- 6. output paths and disks ---------------------------------------------------------------
def bad_outputs(tmp_path):
    (tmp_path / "adir").mkdir(exist_ok=True)
    return [(tmp_path / "adir", "is a directory"),
            (tmp_path / "missing" / "x.mcap", "does not exist"),
            ("/dev/full", "not a regular file"), ("/proc/version", ""),
            ("/proc/rig.mcap", "")]


def test_bad_output_paths_are_refused_before_any_work(tmp_path, capsys, default_replay):
    log = default_replay[0].path
    for path, needle in bad_outputs(tmp_path):
        refused(capsys, replay_argv(path), needle, source="--out")
        refused(capsys, ["inspect", log, "--csv", "sensors", "-o", path], needle, source="-o")
        refused(capsys, ["inspect", log, "--plot", "sensors.load_pressure_bar", "-o", path],
                needle, source="-o")
        refused(capsys, ["inspect", log, "--boost-curve", path], needle, source="--boost-curve")
    # a missing plot folder is made (as `rig sweep --out` is); one that cannot be is refused
    (tmp_path / "a_file").write_text("")
    refused(capsys, ["analyze", "--plot-dir", tmp_path / "a_file" / "plots"], "cannot create",
            source="--plot-dir")
    refused(capsys, ["inspect", log, "--plot", "sensors.load_pressure_bar", "-o",
                     tmp_path / "p.xyz"], "plot format", source="-o")


def test_stdout_on_a_full_disk_is_one_line_exit_2(default_replay):
    with open("/dev/full", "w") as full:
        p = subprocess.run([sys.executable, "-m", "rig.cli", "inspect", default_replay[0].path,
                            "--json"], stdout=full, stderr=subprocess.PIPE, text=True, cwd=ROOT)
    lines = p.stderr.strip().splitlines()
    assert p.returncode == 2 and len(lines) == 1, p.stderr
    assert lines[0].startswith("rig: stdout:") and "No space left" in lines[0]


def _limit_file_size():
    import resource
    resource.setrlimit(resource.RLIMIT_FSIZE, (400_000, 400_000))


def test_a_disk_that_fills_mid_replay_keeps_what_was_written(tmp_path, precious):
    """RLIMIT_FSIZE stands in for a full disk (EFBIG instead of ENOSPC, the same write
    failure) without a filesystem of our own."""
    p = subprocess.run([sys.executable, "-m", "rig.cli", *map(str, replay_argv(precious)),
                        "--set", "scenario.duration_s=3"], capture_output=True, text=True,
                       cwd=ROOT, preexec_fn=_limit_file_size)
    lines = p.stderr.strip().splitlines()
    assert p.returncode == 2 and len(lines) == 1, p.stderr
    assert "cannot write the log" in lines[0] and "left as it was" in lines[0], lines[0]
    assert precious.read_bytes() == b"precious results of an earlier run\n"
    from rig.logs.reader import read_log
    from rig.outputs import partial_name
    partial = read_log(partial_name(precious))
    assert not partial.finished and partial.channels["/rig/sensors"].count > 100


@pytest.mark.real_clock
def test_a_disk_that_fills_mid_run_puts_the_rig_safe_and_exits_2(tmp_path):
    p = subprocess.run([sys.executable, "-m", "rig.cli", "run", "--sim-plant", "--log-dir",
                        str(tmp_path), "--duration", "20", "--set", "limits.watchdog_s=1.0"],
                       capture_output=True, text=True, cwd=ROOT, preexec_fn=_limit_file_size)
    lines = p.stderr.strip().splitlines()
    assert p.returncode == 2, p.stderr
    assert len(lines) == 1 and "could not be written" in lines[0], p.stderr
    assert "final state safe" in p.stdout
    from rig.logs.reader import read_log
    log = read_log(next(tmp_path.glob("rig-*.mcap")))
    assert log.channels["/rig/sensors"].count > 100


# --- 7. clobbering -------------------------------------------------------------------------
def test_a_failed_replay_leaves_an_existing_log_as_it_was(default_replay, config_copy, tmp_path,
                                                           capsys):
    out = tmp_path / "big.mcap"
    shutil.copy(default_replay[0].path, out)
    dbc_with(config_copy, "BO_ 513 COMMAND_LOAD: 4 RIG", "BO_ 512 COMMAND_LOAD: 4 RIG")
    refused(capsys, replay_argv(out, bench=config_copy / "bench.toml"), keep=[out])
    code, text, _ = run(capsys, "inspect", out, "--json")
    assert code == 0 and json.loads(text)["finished"] is True


def test_a_wrong_csv_topic_leaves_the_output_as_it_was(default_replay, tmp_path, capsys):
    out = existing_file(tmp_path / "s.csv", b"t,x\n1,2\n")
    refused(capsys, ["inspect", default_replay[0].path, "--csv", "nope", "-o", out], "no topic",
            keep=[out])


def test_a_second_writer_of_the_same_output_is_refused(tmp_path, capsys):
    out = existing_file(tmp_path / "r.mcap")
    with OutputFile(out, "--out"):           # another process writing it now
        refused(capsys, replay_argv(out, "scenario.duration_s=0.05"),
                "being written by another process", keep=[out], source="--out")
    code, _, err = run(capsys, *replay_argv(out, "scenario.duration_s=0.05"))
    assert code == 0, err                   # once released, the replay writes it
    assert out.read_bytes()[:8] == b"\x89MCAP0\r\n"
    assert not any(p.name.startswith(".r.mcap") for p in tmp_path.iterdir())


def test_two_replays_at_once_one_wins_one_is_refused(tmp_path):
    out = tmp_path / "r.mcap"
    argv = [sys.executable, "-m", "rig.cli", *map(str, replay_argv(out)),
            "--set", "scenario.duration_s=1"]
    procs = [subprocess.Popen(argv, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                              text=True) for _ in range(2)]
    results = [(p.wait(timeout=120), p.stderr.read()) for p in procs]
    for p in procs:
        p.stdout.close()
        p.stderr.close()
    codes = sorted(c for c, _ in results)
    # both may succeed one after the other (each complete); never a corrupt file, and a
    # refusal is the one-line lock message
    assert codes in ([0, 0], [0, 2]), results
    for c, err in results:
        if c == 2:
            assert "being written by another process" in err and len(err.splitlines()) == 1
    from rig.logs.reader import read_log
    log = read_log(out)
    assert log.finished and log.channels["/rig/sensors"].count == 1000


# --- 8. logs not ours -----------------------------------------------------------------------
def foreign_mcap(path, channels):
    """Write an MCAP with the mcap library: channels = [(topic, encoding, schema, payloads)]."""
    from mcap.writer import Writer
    with open(path, "wb") as fh:
        w = Writer(fh)
        w.start()
        for topic, encoding, schema, payloads in channels:
            sid = 0
            if schema is not None:
                sid = w.register_schema(name=topic, encoding=schema[0], data=schema[1])
            cid = w.register_channel(topic=topic, message_encoding=encoding, schema_id=sid)
            for i, p in enumerate(payloads):
                w.add_message(channel_id=cid, log_time=i * 1_000_000, publish_time=i,
                              data=p)
        w.finish()
    return path


def test_logs_of_other_tools_are_read_not_crashed_on(tmp_path, capsys):
    rows = [json.dumps({"t": i, "pressure_pa": 1e5 * i}).encode() for i in range(100)]
    log = foreign_mcap(tmp_path / "other.mcap", [
        ("/schemaless", "json", None, rows),
        ("/proto", "protobuf", ("protobuf", b"\x0a\x03abc"), [b"\x08\x01"] * 5),
        ("/rig/events", "json", None, [b"[1, 2]", b'{"kind": 3}', b'"text"']),
        ("/can/rx", "json", None, [b'{"items": [{"id": "x"}, 5]}', b'{"items": 7}']),
        ("/rig/loop_timing", "json", None, [b'{"compute_s": "slow"}']),
    ])
    code, text, err = run(capsys, "inspect", log, "--json")
    assert code == 0, err
    s = json.loads(text)
    topics = {t["topic"]: t for t in s["topics"]}
    assert topics["/proto"]["count"] == 5 and "not_decoded" in topics["/proto"]
    assert topics["/rig/events"]["malformed"] == 2
    assert s["rx_malformed_items"] == 2 and s["loop_timing"] == {}
    code, text, err = run(capsys, "inspect", log, "--csv", "/schemaless")
    assert code == 0 and text.splitlines()[0] == "log_time_s,t,pressure_pa"
    code, text, err = run(capsys, "inspect", log, "--step", "schemaless.pressure_bar", "--json")
    assert code == 0 and json.loads(text)["final"] > 80
    refused(capsys, ["inspect", log, "--csv", "/proto"], "protobuf", source=str(log))
    refused(capsys, ["inspect", log, "--step", "rig.events.kind"], source=str(log))


def test_inputs_that_are_not_files(tmp_path, capsys):
    os.mkfifo(tmp_path / "fifo")
    (tmp_path / "dir").mkdir()
    refused(capsys, ["inspect", tmp_path / "fifo"], "not a regular file")
    refused(capsys, ["inspect", tmp_path / "dir"], "no .mcap logs")   # a folder of logs
    refused(capsys, ["inspect", "/dev/null"], "not a regular file")
    refused(capsys, replay_argv(tmp_path / "o.mcap", bench=tmp_path / "dir"), "not a regular file")
    refused(capsys, replay_argv(tmp_path / "o.mcap", scenario=tmp_path / "fifo"),
            "not a regular file")


def test_a_damaged_header_is_not_called_truncated(default_replay, tmp_path, capsys):
    data = bytearray(open(default_replay[0].path, "rb").read())
    data[1:5] = b"XXXX"
    p = tmp_path / "h.mcap"
    p.write_bytes(bytes(data))
    refused(capsys, ["inspect", p], "not an MCAP file")


@pytest.fixture(scope="module")
def small_log(tmp_path_factory):
    """A short replay's log rewritten byte-deterministically (wall-clock compute times set
    to 0, chunks cut by size alone), so the generated damage hits the same bytes every run."""
    import json as _json

    from mcap.reader import make_reader
    from mcap.writer import Writer

    from rig.sim.replay import replay
    from tests.conftest import make_setup
    d = tmp_path_factory.mktemp("small")
    replay(make_setup(**{"scenario.duration_s": 0.3}), d / "small.mcap")
    out = d / "fixed.mcap"
    with open(d / "small.mcap", "rb") as src, open(out, "wb") as dst:
        w = Writer(dst, chunk_size=16384)
        w.start(profile="", library="test")
        for meta in make_reader(src).iter_metadata():
            w.add_metadata(meta.name, dict(meta.metadata))
        src.seek(0)
        ids = {}
        for schema, channel, msg in make_reader(src).iter_messages(log_time_order=False):
            if channel.topic not in ids:
                sid = w.register_schema(name=schema.name, encoding=schema.encoding,
                                        data=schema.data)
                ids[channel.topic] = w.register_channel(topic=channel.topic, schema_id=sid,
                                                        message_encoding=channel.message_encoding)
            data = msg.data
            if channel.topic == "/rig/loop_timing":
                row = _json.loads(data)
                row["compute_s"] = 0.0
                data = _json.dumps(row).encode()
            w.add_message(channel_id=ids[channel.topic], log_time=msg.log_time,
                          publish_time=msg.publish_time, sequence=msg.sequence, data=data)
        w.finish()
    return out.read_bytes()


@GENERATED
@given(m=st.lists(st.tuples(st.floats(0, 1), st.integers(1, 64), st.integers(0, 255)),
                  min_size=1, max_size=3), cut=st.one_of(st.none(), st.floats(0, 1)))
def test_damaged_mcap_bytes_are_read_or_refused_cleanly(m, cut, small_log, capsys,
                                                        tmp_path_factory):
    data = bytearray(small_log)
    for where, n, byte in m:
        i = int(where * (len(data) - 1))
        data[i:i + n] = bytes([byte]) * len(data[i:i + n])
    if cut is not None:
        data = data[:max(1, int(cut * len(data)))]
    p = tmp_path_factory.mktemp("mcap") / "d.mcap"
    p.write_bytes(bytes(data))
    for argv in (["inspect", p], ["inspect", p, "--json"],
                 ["inspect", p, "--oscillation", "sensors.load_pressure_bar", "--json"]):
        code, out = refused_or_accepted(capsys, argv)
        if code == 0 and "--json" in argv:
            strict_loads(out)


# --- 9. CLI numbers --------------------------------------------------------------------------
@pytest.mark.parametrize("argv,source", [
    (["--step", "sensors.load_pressure_bar", "--step-start", "1e9"], "--step-start"),
    (["--step", "sensors.load_pressure_bar", "--step-start", "nan"], "--step-start"),
    (["--oscillation", "sensors.load_pressure_bar", "--threshold", "-1"], "--threshold"),
    (["--oscillation", "sensors.load_pressure_bar", "--threshold", "inf"], "--threshold"),
    (["--step", "events.kind"], None),
    (["--oscillation", "events.detail"], None),
    (["--step", "sensors.load_pressure_bar", "--step-start", "5.9"], None),
    (["-o", "x.png"], "-o"),
])
def test_cli_numbers_are_checked(argv, source, default_replay, capsys):
    log = default_replay[0].path
    refused(capsys, ["inspect", log, *argv], source=source or str(log))


@pytest.mark.parametrize("value", ["nan", "inf", "1e9", "x"])
def test_analyze_numbers_are_checked(value, capsys):
    refused(capsys, ["analyze", "--design-prefilter", "--min-margin-db", value],
            source="--min-margin-db")


def test_usage_errors_are_one_line(capsys):
    refused(capsys, ["replay"], source="command line")
    refused(capsys, ["frobnicate"], "invalid choice", source="command")
    refused(capsys, ["inspect", "x.mcap", "--csv", "a", "--plot", "b"], source="--plot")


# --- 10. machine output is strict JSON ----------------------------------------------------------
def strict_loads(text):
    def no(const):
        raise ValueError(f"{const} is not JSON")
    return json.loads(text, parse_constant=no)


def test_json_output_is_strict_where_values_are_undefined(tmp_path, capsys):
    # a log whose loop timing and pressure hold a non-finite value (logged as null) and a
    # signal that never settles
    ramp = [json.dumps({"cycle": i, "compute_s": 1e-5, "lateness_s": 0.0, "period_s": 0.001,
                        "overruns": 0}).encode() for i in range(200)]
    sig = [json.dumps({"x_pa": (None if i == 150 else float(i))}).encode() for i in range(200)]
    log = foreign_mcap(tmp_path / "u.mcap", [("/rig/loop_timing", "json", None, ramp),
                                             ("/s", "json", None, sig)])
    code, text, _ = run(capsys, "inspect", log, "--json")
    assert code == 0 and strict_loads(text)["loop_timing"]["cycles"] == 200
    refused(capsys, ["inspect", log, "--step", "s.x_bar"], "undefined")
    ramp_only = [json.dumps({"x_pa": float(i)}).encode() for i in range(200)]
    log2 = foreign_mcap(tmp_path / "r.mcap", [("/s", "json", None, ramp_only)])
    code, text, _ = run(capsys, "inspect", log2, "--step", "s.x_bar", "--json")
    rep = strict_loads(text)
    assert code == 0 and rep["settling_time_s"] is None and "settling_time_reason" in rep


def test_strict_json_writer_replaces_non_finite_values():
    import numpy as np

    from rig.strict_json import dumps
    text = dumps({"a": math.nan, "b": [math.inf, 1.5, np.float64("nan")], "c": np.int64(3)})
    assert strict_loads(text) == {"a": None, "b": [None, 1.5, None], "c": 3}


# --- messages: one line, the right source, nothing of a library's raw -----------------------
@pytest.mark.parametrize("name", ["step\nx.toml", "a\rb.toml", "tab\there.toml", "esc\x1b[2J.toml"])
def test_a_name_with_control_characters_stays_one_line(name, capsys, tmp_path):
    line = refused(capsys, ["replay", tmp_path / name, "--out", tmp_path / "o.mcap"],
                   "file not found")
    assert all(c.isprintable() for c in line), repr(line)


@pytest.mark.parametrize("argv, source", [
    (["run", "--interface", "nonsense", "--duration", "1"], "--interface"),
    (["run", "--sim-plant", "--live", "--live-host", "not a host", "--duration", "1"],
     "--live-host"),
    (["sweep", "config/sweeps/smoke.toml", "--workers", "-1"], "--workers"),
    (["sweep", "config/sweeps/smoke.toml", "--scheduler", "tcp://127.0.0.1:notaport"],
     "--scheduler"),
    (["analyze", "--design-prefilter", "--boost-curve", "nonexistent"], "--boost-curve"),
    (["replay", "config/closed_centre_ehps/scenarios/step_10deg.toml", "--set",
      "boost_curves.original=5"], "--set boost_curves.original"),
])
def test_the_option_that_was_wrong_is_named(argv, source, capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(ROOT)
    extra = {"run": ["--log-dir", tmp_path], "replay": ["--out", tmp_path / "o.mcap"]}
    refused(capsys, argv + extra.get(argv[0], []), source=source)


def test_a_plot_format_that_needs_tex_is_refused(capsys, tmp_path):
    from tests.conftest import STEP
    log = tmp_path / "l.mcap"
    assert main_ok(["replay", STEP, "--out", log])
    refused(capsys, ["inspect", log, "--plot", "sensors.load_pressure_bar", "-o",
                     tmp_path / "p.pgf"], "'pgf'", source="-o")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["l.mcap"]


def main_ok(argv):
    from rig.cli import main
    return main([str(a) for a in argv]) == 0


def test_an_upper_case_mf4_export_leaves_no_stray_file(tmp_path, capsys):
    from tests.conftest import STEP
    log = tmp_path / "l.mcap"
    assert main_ok(["replay", STEP, "--out", log])
    assert main_ok(["export", log, tmp_path / "UP.MF4"])
    assert sorted(p.name for p in tmp_path.iterdir()) == ["UP.MF4", "l.mcap"]


def test_a_library_s_warning_is_one_line_of_the_rig_s(tmp_path):
    """python-can's "TRCReader: Failed to parse message" went to stderr raw; it is now a
    rig warning line, beside the refusal."""
    trc = tmp_path / "bad.trc"
    trc.write_text("garbage line\n;$FILEVERSION=1.1\nnot a trc\n")
    r = subprocess.run([sys.executable, "-m", "rig.cli", "replay", "--can-log", str(trc),
                        "--out", str(tmp_path / "o.mcap")], capture_output=True, text=True,
                       cwd=ROOT)
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert all(ln.startswith("rig: ") for ln in lines), r.stderr
    assert [ln for ln in lines if "warning:" not in ln][0].startswith("rig: --can-log: ")


@pytest.mark.parametrize("closed, code", [("stdout", 0), ("stderr", 2)])
def test_a_closed_standard_stream_is_no_crash(tmp_path, closed, code):
    """`rig articles >&-` and a refusal with stderr closed: the exit status still says how
    it ended."""
    argv = ["articles"] if closed == "stdout" else ["replay", str(tmp_path / "nope.toml")]
    fd = 1 if closed == "stdout" else 2
    r = subprocess.run([sys.executable, "-m", "rig.cli", *argv], cwd=ROOT,
                       pass_fds=(), preexec_fn=lambda: os.close(fd), capture_output=False)
    assert r.returncode == code


# --- forged and foreign logs: what the rig reads of a log it did not write --------------------
HOSTILE_VALUES = [b"1" * 401, b"1e400", b"-1e400", b"NaN", b"[" * 5000 + b"]" * 5000,
                  b'"text"', b"null", b"[1, 2]", b"{}", b"true"]
HOSTILE_ITEMS = [b'"not a list"', b'[{"id": -1, "data": "00"}]',
                 b'[{"id": 1099511627776, "data": "00"}]', b'[{"id": 272, "data": "00"}]',
                 b'[{"id": 272, "data": "' + b"00" * 100 + b'"}]',
                 b'[{"id": 272, "data": "zz"}]', b'[{"id": true, "data": "0011"}]', b"[[1, 2]]"]
HOSTILE_CONFIG = ['[1, 2]', '{"controller": 5}', '{}', '"x"', "not json", "[" * 5000]


@pytest.fixture(scope="module")
def short_log(tmp_path_factory):
    from rig.cli import main
    from tests.conftest import STEP
    out = tmp_path_factory.mktemp("base") / "base.mcap"
    assert main(["replay", str(STEP), "--out", str(out), "--set", "scenario.duration_s=0.4",
                 "--no-progress"]) == 0
    return out


def forge(base, path, *, field=None, value=None, items=None, config=None, one_time=False):
    """A copy of the rig's log `base` with one thing forged: a numeric field of every
    message replaced by `value` (raw JSON text), every frame channel's items by `items`, a
    configuration document's text by `config`, or every message at one log time."""
    import re

    from mcap.reader import make_reader
    from mcap.writer import Writer
    with open(base, "rb") as f_in, open(path, "wb") as f_out:
        reader = make_reader(f_in)
        summary = reader.get_summary()
        w = Writer(f_out)
        w.start()
        ids = {}
        for sid, sch in summary.schemas.items():
            ids[("s", sid)] = w.register_schema(sch.name, sch.encoding, sch.data)
        for cid, ch in summary.channels.items():
            ids[("c", cid)] = w.register_channel(ch.topic, ch.message_encoding,
                                                 ids[("s", ch.schema_id)])
        for _schema, channel, msg in reader.iter_messages():
            data = msg.data
            if field is not None and channel.topic == field[0]:
                data = re.sub(rb'("%s": )[^,}]+' % field[1].encode(), lambda m: m[1] + value,
                              data, count=1)
            if items is not None and channel.topic in ("/can/rx", "/can/tx"):
                data = b'{"items": ' + items + b"}"
            t = 1000 if one_time else msg.log_time
            w.add_message(ids[("c", channel.id)], log_time=t, publish_time=t, data=data)
        for md in reader.iter_metadata():
            meta = dict(md.metadata)
            if config is not None and md.name == "rig.config":
                meta[config[0]] = config[1]
            w.add_metadata(md.name, meta)
        w.finish()
    return path


HOSTILE_VALUES = HOSTILE_VALUES[:7]          # past a double, non-finite, deep, of other types
FORGERIES = (
    [(("field", ("/rig/loop_timing", "compute_s"), v), ["inspect", "{log}", "--json"])
     for v in HOSTILE_VALUES]
    + [(("field", ("/rig/sensors", "load_pressure_pa"), v),
        ["inspect", "{log}", cmd, "sensors.load_pressure_bar"])
       for v in HOSTILE_VALUES for cmd in ("--oscillation", "--step")]
    + [(("items", i), ["export", "{log}", "{out}" + suffix])
       for i in HOSTILE_ITEMS for suffix in (".blf", ".mf4")]
    + [(("config", doc, c), ["inspect", "{log}", "--boost-curve", "{out}.png"])
       for doc in ("bench.toml", "boost_curves.toml") for c in HOSTILE_CONFIG]
    + [(("config", "plant.toml", '{"hydraulics": {}}'),
        ["inspect", "{log}", "--boost-curve", "{out}.png"])]
    + [(("one_time",), ["inspect", "{log}", cmd, "sensors.load_pressure_bar"])
       for cmd in ("--oscillation", "--step")]
    + [(("one_time",), ["inspect", "{log}", "--plot", "sensors.load_pressure_bar", "-o",
                        "{out}.png"])])


@pytest.mark.parametrize("forgery, command", FORGERIES,
                         ids=[f"{f[0]}-{i}" for i, (f, _) in enumerate(FORGERIES)])
def test_forged_logs_are_read_or_refused_cleanly(forgery, command, short_log, capsys,
                                                tmp_path):
    """Forged content of every kind the rig reads from a log (payload numbers past a
    double, non-finite, nested 5000 deep, of another type; frame items that are no CAN
    frames; configuration documents that are not the rig's; every message at one instant),
    each against the command that reads it: a result or one line, never a traceback; an
    existing output untouched on a refusal."""
    kind = forgery[0]
    kwargs = {"field": lambda: {"field": forgery[1], "value": forgery[2]},
              "items": lambda: {"items": forgery[1]},
              "config": lambda: {"config": (forgery[1], forgery[2])},
              "one_time": lambda: {"one_time": True}}[kind]()
    log = forge(short_log, tmp_path / "forged.mcap", **kwargs)
    out = tmp_path / "out"
    argv = [a.format(log=log, out=out) for a in command]
    target = next((Path(a) for a in argv[2:] if a.startswith(str(out))), None)
    keep = [existing_file(target)] if target is not None else []
    refused_or_accepted(capsys, argv, keep=keep)


# --- traces for the open-loop replay ----------------------------------------------------------
@pytest.fixture(scope="module")
def short_trace(short_log, tmp_path_factory):
    from rig.cli import main
    out = tmp_path_factory.mktemp("trace") / "base.log"
    assert main(["export", str(short_log), str(out)]) == 0
    return out.read_text().splitlines()


TRACE_EDITS = {
    "a 2-byte COMMAND_ASSIST": lambda ln: ln.replace(" 200#", " 200#00F0 ", 1).split(" T")[0]
    .rsplit(" ", 1)[0] + " T" if " 200#" in ln else ln,
    "a 1-byte sensor frame": lambda ln: ln.split("#")[0] + "#00 R" if " 110#" in ln else ln,
    "an infinite time": lambda ln: "(inf)" + ln.split(")", 1)[1] if " 111#" in ln else ln,
    "a time of 1e300": lambda ln: "(1e300)" + ln.split(")", 1)[1] if " 112#" in ln else ln,
    "an extended id": lambda ln: ln.replace(" 110#", " 1FFFFFFF#", 1),
    "an id past 29 bits": lambda ln: ln.replace(" 111#", " 3FFFFFFFF#", 1),
}


@pytest.mark.parametrize("edit", list(TRACE_EDITS))
def test_damaged_traces_are_replayed_or_refused_cleanly(edit, short_trace, capsys, tmp_path):
    """The open-loop replay reads a trace it did not write: frames of another length (a
    classic trace on the FD bench, a 2-byte command), non-finite or absurd times, odd ids.
    A log and a comparison, or one line; never a traceback, never a run without end."""
    trace = tmp_path / "t.log"
    trace.write_text("\n".join(TRACE_EDITS[edit](ln) for ln in short_trace) + "\n")
    out = existing_file(tmp_path / "o.mcap")
    refused_or_accepted(capsys, ["replay", "--can-log", trace, "--bench", BENCH, "--out", out,
                                 "--no-progress"], keep=[out])


# --- every typed option of every command -------------------------------------------------------
def typed_options():
    """(command, option) for every option of every subcommand that takes a typed value
    (a number, a port, a count, an address): argparse refuses a bad one before any work."""
    import argparse

    from rig.cli import build_parser
    parser = build_parser()
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    out = []
    for name, p in sub.choices.items():
        for a in p._actions:
            if a.option_strings and a.type not in (None, str) and a.nargs in (None, "?"):
                out.append((name, a.option_strings[-1]))
    return out


TYPED_OPTIONS = typed_options()


def test_every_command_s_typed_options_were_found():
    names = {o for _, o in TYPED_OPTIONS}
    assert {"--duration", "--workers", "--scheduler", "--live-port", "--live-host", "--pace",
            "--threshold", "--seconds"} <= names, names


@pytest.mark.parametrize("command, option", TYPED_OPTIONS)
@pytest.mark.parametrize("bad", ["nan", "inf", "-inf", "1e400", "-1e300", "", "x\ny",
                                 "9" * 5000])
def test_every_typed_option_refuses_hostile_values(command, option, bad, capsys, tmp_path):
    """Non-finite, absurd, empty, two-line and 5000-digit values: one line naming the
    option (argparse's refusal, through the rig's line), before any work."""
    line = refused(capsys, [command, option, bad])
    assert option in line, line
