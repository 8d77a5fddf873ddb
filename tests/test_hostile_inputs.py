"""The newest surfaces against hostile input (plans, calibration files and `rig calibrate`,
the control socket's replies, rotated log folders, `rig articles --new`, the environment):
one test per root cause the held-out set found, each of which failed before its fix.

The promise, as everywhere: one line `rig: SOURCE: problem` and exit 2, with nothing
written; or a run whose record.json is strict JSON, whose junit.xml parses and whose
report.html exists."""
import datetime
import json
import os
import shutil
import socket
import subprocess
import sys
import threading
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from rig.errors import RigInputError
from tests.adversarial import refused, run
from tests.conftest import ROOT

RIG = str(Path(sys.executable).with_name("rig"))
CC = ROOT / "config" / "closed_centre_ehps"
REST = CC / "scenarios" / "at_rest.toml"


def toml_string(text):
    """text as a TOML string, as the project writes TOML (tomli-w escapes what TOML would
    not take as it is, control characters included)."""
    import tomli_w
    return tomli_w.dumps({"k": text})[len("k = "):].rstrip("\n")


def write_plan(folder, name="hostile", step="at rest", measures=(), instruction=None):
    """A one-step plan at rest (0.3 s) on the closed-centre bench, in folder."""
    lines = [f"name = {toml_string(name)}", f'bench = "{CC / "bench.toml"}"', "",
             "[[steps]]", f"name = {toml_string(step)}", f'scenario = "{REST}"',
             'set = ["scenario.duration_s=0.3"]']
    if instruction is not None:
        lines.append(f"instruction = {toml_string(instruction)}")
    for m in measures:
        lines.append("[[steps.measures]]")
        lines += [f"{k} = {json.dumps(v)}" for k, v in m.items()]
    path = Path(folder) / "plan.toml"
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return path


def run_plan(plan, out, *extra):
    return subprocess.run([RIG, "test", str(plan), "--dut", "SN-1", "--sim", "--no-progress",
                           "--out", str(out), *extra], capture_output=True, text=True,
                          cwd=ROOT, timeout=300)


def check_outputs(out):
    """What a run leaves, as the promise says: strict JSON, well-formed JUnit, a report."""
    record = json.loads((out / "record.json").read_text(),
                        parse_constant=lambda c: pytest.fail(f"record.json holds {c}"))
    ET.parse(out / "junit.xml")
    assert (out / "report.html").stat().st_size > 0
    return record


# --- 1, 2, 3: a measure the step cannot compute, names XML forbids, glyphs no font has ---
HOSTILE_STEP = "転舵 at rest \x01\x1b[31m \ufffe\uffff end"


@pytest.fixture(scope="module")
def hostile_run(tmp_path_factory):
    d = tmp_path_factory.mktemp("hostile")
    plan = write_plan(d, name="plan \x02 \ufffe", step=HOSTILE_STEP, measures=[
        {"measure": "load_pressure_at_torque_bar", "torque_nm": 50.0, "branch": "rising",
         "min": 0.0, "max": 10.0},
        {"measure": "fault_events", "max": 0}])
    r = run_plan(plan, d / "out")
    return d / "out", r


def test_a_measure_that_cannot_be_computed_is_an_error_with_its_reason(hostile_run):
    out, r = hostile_run
    assert r.returncode == 3, r.stderr                  # error: 3 (a traceback was 1)
    record = check_outputs(out)
    step = record["steps"][0]
    unreached = step["measures"][0]
    assert unreached["outcome"] == "error" and unreached["value"] is None
    assert "never passes 50 on its rising branch" in unreached["reason"]
    assert step["measures"][1]["outcome"] == "pass"
    assert step["outcome"] == "error" and record["verdict"] == "error"
    assert step["reason"].startswith("load_pressure_at_torque_bar_50nm_rising: the driver's "
                                     "torque never passes 50")
    html = (out / "report.html").read_text()
    assert "ERROR" in html and "never passes 50 on its rising branch" in html
    # the console's lines: the verdict, and the names without their control characters
    assert "rig test: ERROR: unit SN-1, plan plan \\x02 \\ufffe;" in r.stdout
    assert "\x1b" not in r.stdout and "\x01" not in r.stdout


def test_every_outcome_the_engine_can_give_has_its_word_everywhere():
    """OpenHTF's measurement outcomes map into the record's words, and every word has its
    place in the report's table (an outcome missing there was the KeyError)."""
    from openhtf.core.measurements import Outcome

    from rig.bench.record import MEASURE_OUTCOMES, OUTCOMES
    from rig.bench.report import OUTCOME_CLASS
    assert set(MEASURE_OUTCOMES) == set(Outcome.__members__)
    assert set(MEASURE_OUTCOMES.values()) <= set(OUTCOMES)
    assert set(OUTCOME_CLASS) == set(OUTCOMES)


def test_junit_is_well_formed_whatever_a_name_holds(hostile_run):
    out, _ = hostile_run
    suite = ET.parse(out / "junit.xml").getroot()
    assert suite.get("name") == "plan \ufffd \ufffd"
    cases = suite.findall("testcase")
    assert [c.get("classname") for c in cases] == [
        "転舵 at rest \ufffd\ufffd[31m \ufffd\ufffd end"] * 2
    # the step is an error: each of its cases, the unreached measure with its own reason
    assert "never passes 50" in cases[0].find("error").get("message")
    assert cases[1].find("error").get("message").startswith("load_pressure_at_torque_bar")
    # the record keeps the name as it was given
    assert check_outputs(out)["steps"][0]["name"] == HOSTILE_STEP


def test_no_third_party_warning_reaches_stderr(hostile_run):
    """matplotlib's 'Glyph ... missing from font(s)' for the step's CJK and control
    characters stays out of the rig's stderr; the figure is still drawn."""
    out, r = hostile_run
    assert "Glyph" not in r.stderr and "Warning" not in r.stderr, r.stderr
    assert r.stderr.strip() == "", r.stderr
    assert "data:image/png;base64," in (out / "report.html").read_text()


# --- 4: identities matched whole ------------------------------------------------------
@pytest.mark.parametrize("dut", ["SN-1\n", "SN-1\r", "\nSN-1", "SN-1\x00"])
def test_a_serial_with_a_trailing_newline_is_refused(dut, tmp_path, capsys):
    plan = write_plan(tmp_path)
    refused(capsys, ["test", plan, "--dut", dut, "--sim", "--out", tmp_path / "o"], "--dut",
            source="--dut")
    assert not (tmp_path / "o").exists()


def test_an_article_name_with_a_trailing_newline_is_refused(tmp_path, capsys):
    refused(capsys, ["replay", REST, "--out", tmp_path / "x.mcap", "--set",
                     'article.name="closed_centre_ehps\\n"'], "the bench file must name its",
            source="--set article.name")


@pytest.mark.parametrize("key, value, needle", [
    ("article.derived", '[{name="cycle", plus="right_chamber_pressure_pa", '
                        'minus="left_chamber_pressure_pa"}]', "cycle is a name the log"),
    ("article.internals", '["rig_state"]', "rig_state is a name the log"),
    ("article.internals", '["boost_pressure_pa", "boost_pressure_pa"]',
     "boost_pressure_pa is declared twice")])
def test_a_name_the_log_would_hold_twice_is_refused(key, value, needle, tmp_path, capsys):
    """A log record is the JSON object of its channel's fields: a declared name that is
    already one of them (the cycle, the rig's state) or declared twice would be a field
    written twice, which the log's encoder refuses mid-run."""
    refused(capsys, ["replay", REST, "--out", tmp_path / "x.mcap", "--set",
                     f"{key}={value}"], needle, source=f"--set {key}")
    assert not (tmp_path / "x.mcap").exists()


# --- 5: rig calibrate tare --by --------------------------------------------------------
@pytest.mark.parametrize("by", ["A\nOperator", "A\rB", "A\x7fB", "\x1b[2J", "", "   ", "a\tb",
                                "x" * 201])
def test_tare_by_is_validated_before_anything_is_measured(by, tmp_path, capsys):
    cal = tmp_path / "calibration.toml"
    cal.write_text("[signal.torsion_bar_torque_nm]\noffset = 0.01\ngain = 1.0\n"
                   "made_utc = 2026-12-17T09:00:00Z\nmade_by = \"x\"\nvalid_days = 90\n")
    refused(capsys, ["calibrate", "tare", "torsion_bar_torque_nm", "--sim-plant",
                     "--calibration", cal, "--log-dir", tmp_path / "logs", "--by", by],
            "who made the calibration", keep=[cal], source="--by")
    assert not (tmp_path / "logs").exists()               # nothing ran


@pytest.mark.parametrize("by", ['A. "Quote" \\ Operator', "Ådne Øster", "x" * 200,
                                "O'Brien # not a comment", "Łukasz [lab 3] = x"])
def test_a_calibration_is_written_by_a_toml_library_and_reads_back(by, tmp_path):
    from rig.bench.calibration import Calibration, read_calibration, write_calibration
    from tests.conftest import make_setup
    path = tmp_path / "calibration.toml"
    now = datetime.datetime(2026, 12, 17, 9, 0, tzinfo=datetime.UTC)
    write_calibration(path, Calibration(), {"torsion_bar_torque_nm": 0.1}, by, 30.0, now)
    e = read_calibration(path, make_setup().measurements).entries["torsion_bar_torque_nm"]
    assert (e.made_by, e.offset, e.made_utc, e.valid_days) == (by, 0.1, now, 30.0)


def test_a_refused_made_by_replaces_no_file(tmp_path):
    from rig.bench.calibration import Calibration, write_calibration
    path = tmp_path / "calibration.toml"
    path.write_text("kept")
    with pytest.raises(RigInputError, match="who made the calibration"):
        write_calibration(path, Calibration(), {"torsion_bar_torque_nm": 0.1}, "a\nb", 30.0)
    assert path.read_text() == "kept" and sorted(os.listdir(tmp_path)) == [path.name]


# --- 6: dates near the calendar's end, and in the future -----------------------------------
def test_a_calibration_at_the_calendar_s_end_is_refused_not_a_crash(tmp_path, capsys):
    cal = tmp_path / "calibration.toml"
    cal.write_text("[signal.torsion_bar_torque_nm]\noffset = 0.0\ngain = 1.0\n"
                   "made_utc = 9999-12-30T00:00:00Z\nmade_by = \"x\"\nvalid_days = 90\n")
    refused(capsys, ["replay", REST, "--out", tmp_path / "x.mcap", "--calibration", cal],
            "made_utc: 9999-12-30T00:00:00Z is in the future", source=str(cal))
    # and the arithmetic holds on its own: the expiry past the calendar is its last instant
    from rig.bench.calibration import CalibrationEntry
    e = CalibrationEntry(offset=0.0, gain=1.0, made_by="x", valid_days=90.0,
                         made_utc=datetime.datetime(9999, 12, 30, tzinfo=datetime.UTC))
    assert e.expires() == datetime.datetime.max.replace(tzinfo=datetime.UTC)


def test_an_offset_beyond_the_sensor_s_signal_is_refused(tmp_path, capsys):
    """The torsion-bar torque's DBC signal reads [-30, 30] Nm: an offset of 31 Nm is no
    zero the sensor can have."""
    cal = tmp_path / "calibration.toml"
    cal.write_text("[signal.torsion_bar_torque_nm]\noffset = 31.0\ngain = 1.0\n"
                   "made_utc = 2026-12-17T09:00:00Z\nmade_by = \"x\"\nvalid_days = 90\n")
    refused(capsys, ["replay", REST, "--out", tmp_path / "x.mcap", "--calibration", cal],
            "offset: 31 lies outside what the sensor's signal reads ([-30, 30], SI)")


# --- 7: rig ctl and what the socket answers --------------------------------------------
class FakeDaemon:
    """A Unix socket of mode 0660 that answers every connection with `answer` (bytes): what
    a client meets when something else holds the socket."""

    def __init__(self, folder, answer):
        self.path = Path(folder) / "rig.sock"
        self.sock = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        self.sock.bind(str(self.path))
        os.chmod(self.path, 0o660)
        self.sock.listen(1)
        self.answer = answer
        self.thread = threading.Thread(target=self._serve, daemon=True)
        self.thread.start()

    def _serve(self):
        conn, _ = self.sock.accept()
        with conn:
            conn.recv(64)
            conn.sendall(self.answer)

    def close(self):
        self.thread.join(timeout=10)
        self.sock.close()


@pytest.mark.parametrize("answer, needle", [
    (b"[1, 2]\n", "not a reply"), (b'"ok"\n', "not a reply"), (b"42\n", "not a reply"),
    (b"null\n", "not a reply"), (b'{"ok": NaN}\n', "not JSON"),
    (b"[" * 5000 + b"\n", "not JSON"), (b"{}\n", "not a reply"),
    (b'{"ok": 1}\n', "ok is not bool"), (b'{"ok": true, "faults": true}\n', "faults is not int"),
    (b'{"ok": false, "refused": ["x"]}\n', "refused is not str"),
    (b'{"ok": true, "t_s": "soon"}\n', "t_s is not a number"),
    (b"x" * 70000 + b"\n", "longer than 65536 bytes"),
])
def test_rig_ctl_refuses_an_answer_that_is_not_the_daemon_s(answer, needle, tmp_path,
                                                            capsys):
    fake = FakeDaemon(tmp_path, answer)
    try:
        refused(capsys, ["ctl", "status", "--dir", tmp_path], needle)
    finally:
        fake.close()


def test_rig_ctl_prints_the_daemon_s_texts_without_their_control_characters(tmp_path, capsys):
    answer = json.dumps({"ok": False, "request": "enable", "state": "safe\x1b[2J",
                         "refused": "no\nway\x07", "safe_reason": "e-stop\r"}).encode() + b"\n"
    fake = FakeDaemon(tmp_path, answer)
    try:
        code, out, err = run(capsys, "ctl", "enable", "--dir", tmp_path)
    finally:
        fake.close()
    assert code == 1 and err == ""
    assert out == "enable: refused: no\\nway\\x07; state safe\\x1b[2J (e-stop\\r)\n"


# --- 8: a new article that would shadow a shared module ----------------------------------
@pytest.mark.parametrize("name", ["hydraulics", "driver_profile", "discrete",
                                  "robot"])
def test_a_new_article_may_not_shadow_a_shared_module(name, tmp_path):
    from rig.config.new_article import create_article
    for d in ("plant_models", "controllers", "config"):
        shutil.copytree(ROOT / d, tmp_path / d,
                        ignore=shutil.ignore_patterns("__pycache__", "*.so"))
    before = sorted(p.relative_to(tmp_path) for p in tmp_path.rglob("*"))
    with pytest.raises(RigInputError, match=f"'{name}': [a-z_]+/{name}.py is a shared module"):
        create_article(name, tmp_path, known=())
    assert sorted(p.relative_to(tmp_path) for p in tmp_path.rglob("*")) == before


# --- 10: the environment ---------------------------------------------------------------
def test_a_newline_in_the_kernel_folder_stays_one_stderr_line(tmp_path):
    bad = "/proc/no\nsuch"                      # a folder nobody can make, with a newline
    env = dict(os.environ, RIG_KERNEL_DIR=bad, RIG_KERNELS="compiled")
    r = subprocess.run([sys.executable, "-c", "from rig.kernels import kernel_mode;"
                        " print(kernel_mode())"], capture_output=True, text=True, cwd=ROOT,
                       env=env, timeout=120)
    assert r.returncode == 0 and r.stdout.strip() == "jit", r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "/proc/no\\nsuch" in lines[0], r.stderr


# --- 11: a plan in another encoding, a log folder too deep for a socket ---------------
@pytest.mark.parametrize("encode", [lambda t: t.encode("utf-16"),
                                    lambda t: t.encode("latin-1"),
                                    lambda t: b"\xff\xfe" + t.encode("utf-8")])
def test_a_plan_that_is_not_utf8_says_so(encode, tmp_path, capsys):
    plan = write_plan(tmp_path, name="Prüfplan")
    plan.write_bytes(encode(plan.read_text(encoding="utf-8")))
    line = refused(capsys, ["test", plan, "--dut", "SN-1", "--sim", "--out", tmp_path / "o"],
                   "not valid TOML: not UTF-8 text", keep=[plan], source=str(plan))
    assert "4300" not in line


def test_a_log_folder_too_long_for_the_control_socket_is_refused_before_the_run(tmp_path,
                                                                               capsys):
    deep = tmp_path / ("d" * 100)
    refused(capsys, ["run", "--sim-plant", "--duration", "0.1", "--log-dir", deep],
            "the control socket's path would be", source="--log-dir")
    assert not deep.exists()


# --- every free-text field, any text ----------------------------------------------------
TEXT = st.text(st.characters(codec="utf-8"), min_size=0, max_size=90)


# identities that pass their checks half the time, so that both ends of the promise run
SERIAL = st.one_of(st.from_regex(r"[A-Za-z0-9][A-Za-z0-9._-]{0,20}", fullmatch=True), TEXT)
PRINTABLE = st.one_of(st.text(st.characters(codec="utf-8", categories=("L", "N", "P", "Zs")),
                              min_size=1, max_size=64), TEXT)


@settings(max_examples=10, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.function_scoped_fixture,
                                 HealthCheck.too_slow])
@given(plan_name=TEXT, step=TEXT, dut=SERIAL, operator=PRINTABLE, station=PRINTABLE)
def test_any_text_in_a_free_text_field_is_refused_cleanly_or_runs_cleanly(
        tmp_path_factory, plan_name, step, dut, operator, station):
    d = tmp_path_factory.mktemp("text")
    plan = write_plan(d, name=plan_name, step=step,
                      measures=[{"measure": "fault_events", "max": 0}])
    r = subprocess.run([RIG, "test", str(plan), "--dut", dut, "--operator", operator,
                        "--station", station, "--sim", "--no-progress", "--out",
                        str(d / "out")], capture_output=True, text=True, cwd=ROOT, timeout=300)
    assert "Traceback" not in r.stderr, r.stderr
    if r.returncode == 2:
        lines = r.stderr.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith("rig: "), r.stderr
        assert not (d / "out").exists() or not any((d / "out").iterdir())
        return
    assert r.returncode in (0, 1), (r.returncode, r.stderr)
    assert r.stderr.strip() == "", r.stderr
    record = check_outputs(d / "out")
    assert record["dut"] == dut and record["steps"][0]["name"] == step


@settings(max_examples=40, deadline=None, derandomize=True)
@given(by=TEXT)
def test_any_text_as_who_made_a_calibration_is_refused_or_reads_back(by):
    import tempfile

    from rig.bench.calibration import Calibration, read_calibration, write_calibration
    from tests.conftest import make_setup
    with tempfile.TemporaryDirectory() as d:
        path = Path(d) / "calibration.toml"
        try:
            write_calibration(path, Calibration(), {"torsion_bar_torque_nm": 0.0}, by, 1.0)
        except RigInputError as exc:
            assert str(exc).startswith("--by: ") and "\n" not in str(exc)
            assert not path.exists()
            return
        cal = read_calibration(path, make_setup().measurements)
        assert cal.entries["torsion_bar_torque_nm"].made_by == by


# --- 11: the shipped configuration is the package's ------------------------------------
def test_a_tare_never_writes_into_the_shipped_configuration(tmp_path, capsys):
    """Without --calibration a tare writes calibration.file beside the bench file: for a
    shipped bench that is the installed package (or the repository's tracked files), so it
    is refused before anything runs, naming the way out."""
    from rig.config import SHIPPED_CONFIG
    before = sorted(p.relative_to(SHIPPED_CONFIG) for p in SHIPPED_CONFIG.rglob("*"))
    refused(capsys, ["calibrate", "tare", "torsion_bar_torque_nm", "--sim-plant",
                     "--log-dir", tmp_path / "logs"],
            "is the shipped configuration, not a bench's own", source="--calibration")
    assert not (tmp_path / "logs").exists()               # nothing ran
    assert sorted(p.relative_to(SHIPPED_CONFIG) for p in SHIPPED_CONFIG.rglob("*")) == before


def test_names_that_are_no_article_or_sweep_are_refused_naming_the_known_ones(capsys, tmp_path):
    """A bench, scenario or sweep given by a name that is neither a file nor a known one is
    one line naming what there is."""
    from rig.config import SHIPPED_CONFIG
    from rig.config.articles import resolve_sweep
    refused(capsys, ["analyze", "--bench", "nosuch"], "no article 'nosuch'",
            "known: closed_centre_ehps", source="--bench")
    refused(capsys, ["replay", "nosuch", "--out", tmp_path / "x.mcap"], "no article 'nosuch'",
            source="scenario")
    refused(capsys, ["sweep", "nosuch", "--out", tmp_path / "sw"], "no shipped sweep",
            "smoke", source="sweep")
    assert resolve_sweep("smoke") == SHIPPED_CONFIG / "sweeps" / "smoke.toml"
    assert not (tmp_path / "x.mcap").exists() and not (tmp_path / "sw").exists()
