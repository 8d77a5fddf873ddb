"""Bench tests (`rig test`): every shipped plan against the simulated plant gives its
verdict, record, JUnit and a report a real browser renders; the verdict is the limits'
(evaluated here again); a wrong limit fails its step and exits 1; a bad plan is one line,
exit 2, nothing run; a stop signal ends the plan "aborted" with what was measured kept;
the boost-curve measures against analytic branches; the same plan on the two-process bench
(daemon and plant over udp_multicast in a network namespace of the test's own) gives the
same verdicts as --sim; a robot article's `rig run --scenario` moves the robot as the
profile says."""
import datetime
import hashlib
import json
import math
import os
import shlex
import shutil
import signal
import subprocess
import sys
import tomllib
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest

from rig.logs.reader import read_log
from tests.conftest import ROOT

RIG = str(Path(sys.executable).with_name("rig"))
PLANS = sorted(ROOT.glob("config/*/plans/*.toml"))


def rig(*argv, **kw):
    return subprocess.run([RIG, *argv], cwd=ROOT, capture_output=True, text=True,
                          timeout=kw.pop("timeout", 300), **kw)


def evaluate(limit, value):
    """A limit, evaluated here from the plan file's own numbers (not the rig's code)."""
    if value is None:
        return False
    if "equals" in limit:
        return value == limit["equals"]
    if "ref" in limit:
        return abs(value - limit["ref"]) <= limit["tol"]
    return (limit.get("min", -math.inf) <= value <= limit.get("max", math.inf))


@pytest.fixture(scope="module")
def shipped(tmp_path_factory):
    """Every shipped plan run with --sim, one after the other (the suite's workers keep the
    other CPUs busy: more at once would starve the real-clock tests beside them)."""
    base = tmp_path_factory.mktemp("plans")
    runs = {}
    for plan in PLANS:
        out = base / f"{plan.parent.parent.name}-{plan.stem}"
        r = rig("test", str(plan), "--dut", "SN-4711", "--operator", "ci", "--station",
                "hil-3", "--sim", "--out", str(out), timeout=600)
        runs[plan] = (out, r.returncode, r.stdout, r.stderr)
    return runs


def test_there_is_a_plan_per_article():
    assert {p.parent.parent.name for p in PLANS} == {
        "closed_centre_ehps", "wheel_loader_osp", "steering_unit_end_stop", "hps_variable_ratio"}


@pytest.mark.parametrize("plan", PLANS, ids=lambda p: f"{p.parent.parent.name}/{p.stem}")
def test_a_shipped_plan_gives_its_verdict_record_junit_and_report(plan, shipped):
    out, code, stdout, stderr = shipped[plan]
    assert code in (0, 1), stderr
    rec = json.loads((out / "record.json").read_text())
    doc = tomllib.loads(plan.read_text())
    # the record's traceability
    assert (rec["dut"], rec["operator"], rec["station"], rec["mode"]) == \
        ("SN-4711", "ci", "hil-3", "sim")
    t0 = datetime.datetime.fromisoformat(rec["start_utc"])
    t1 = datetime.datetime.fromisoformat(rec["end_utc"])
    assert t0.utcoffset() == datetime.timedelta(0) and t0 <= t1
    assert rec["plan"]["sha256"] == hashlib.sha256(plan.read_bytes()).hexdigest()
    head = subprocess.run(["git", "rev-parse", "HEAD"], cwd=ROOT, capture_output=True,
                          text=True)
    if head.returncode == 0:
        assert rec["software"]["commit"] == head.stdout.strip()
        assert isinstance(rec["software"]["dirty"], bool)
    bench = (plan.parent / doc["bench"]).resolve()
    digests = {str((ROOT / k).resolve()) if not Path(k).is_absolute() else k: v
               for k, v in rec["config_sha256"].items()}
    assert digests[str(bench)] == hashlib.sha256(bench.read_bytes()).hexdigest()
    for step in doc["steps"]:
        if "scenario" in step:
            sc = (plan.parent / step["scenario"]).resolve()
            assert digests[str(sc)] == hashlib.sha256(sc.read_bytes()).hexdigest()
    assert rec["openhtf"]["dut_id"] == "SN-4711"
    # every step ran, logged, and its verdict is its limits' (evaluated here)
    assert [s["name"] for s in rec["steps"]] == [s["name"] for s in doc["steps"]]
    any_fail = False
    for spec, step in zip(doc["steps"], rec["steps"]):
        assert step["outcome"] in ("pass", "fail"), step
        log = read_log(out / step["log"])
        assert log.finished
        prov = log.metadata["rig.provenance"]
        assert (prov["dut"], prov["operator"], prov["station"]) == ("SN-4711", "ci", "hil-3")
        ok = True
        for m_spec, m in zip(spec.get("measures", []), step["measures"]):
            limit = {k: m_spec[k] for k in ("min", "max", "equals", "ref", "tol") if k in m_spec}
            assert m["limit"] == limit
            passed = evaluate(limit, m["value"])
            assert m["outcome"] == ("pass" if passed else "fail"), m
            ok &= passed
        assert step["outcome"] == ("pass" if ok else "fail")
        any_fail |= not ok
    assert rec["verdict"] == ("fail" if any_fail else "pass")
    assert code == (1 if any_fail else 0)
    assert f"rig test: {rec['verdict'].upper()}" in stdout
    # JUnit: a test case per measure, the failures the record's
    suite = ET.parse(out / "junit.xml").getroot()
    n_measures = sum(max(1, len(s["measures"])) for s in rec["steps"])
    assert int(suite.get("tests")) == n_measures == len(suite.findall("testcase"))
    failed = sum(m["outcome"] == "fail" for s in rec["steps"] for m in s["measures"])
    assert int(suite.get("failures")) == failed
    html = (out / "report.html").read_text()
    assert "http://" not in html and "https://" not in html      # self-contained
    assert html.count("data:image/png;base64,") == len(rec["steps"])


def test_the_closed_centre_plan_tares_and_finds_the_configured_boost_curve(shipped):
    out, code, _, _ = shipped[ROOT / "config/closed_centre_ehps/plans/conformity.toml"]
    rec = json.loads((out / "record.json").read_text())
    tare = rec["steps"][0]
    assert tare["kind"] == "tare" and tare["outcome"] == "pass"
    # the simulated torque sensor has no offset (plant.toml sensor_offsets): the tare finds
    # the hands-off wheel's residual twist, some 15 mNm of column friction, no more; the
    # calibration it wrote is in force for the later steps
    assert 0.0 < tare["tare_offsets"]["torsion_bar_torque_nm"] < 0.02
    cal = rec["calibration"]["at_end"]["signals"]["torsion_bar_torque_nm"]
    assert cal["offset"] == tare["tare_offsets"]["torsion_bar_torque_nm"]
    log = read_log(out / rec["steps"][2]["log"])
    assert json.loads(log.metadata["rig.run"]["calibration"])["signals"]


def _report_in_browser(path, tmp_path):
    browser = shutil.which("chromium") or shutil.which("chromium-browser")
    if browser is None:
        pytest.skip("no chromium (.ci/run installs Debian's chromium)")
    args = [browser, "--headless", "--no-sandbox", "--disable-gpu", "--no-first-run",
            f"--user-data-dir={tmp_path / 'profile'}"]
    dom = subprocess.run(args + ["--dump-dom", path.as_uri()], capture_output=True, text=True,
                         timeout=120)
    shot = tmp_path / "shot.png"
    subprocess.run(args + [f"--screenshot={shot}", "--window-size=1200,900", path.as_uri()],
                   capture_output=True, text=True, timeout=120)
    return dom.stdout, shot


def test_the_report_renders_in_a_real_browser_with_its_verdict(shipped, tmp_path):
    out, _, _, _ = shipped[ROOT / "config/wheel_loader_osp/plans/damping.toml"]
    rec = json.loads((out / "record.json").read_text())
    dom, shot = _report_in_browser(out / "report.html", tmp_path)
    import re
    verdict = re.search(r'<div id="verdict"[^>]*>([^<]*)</div>', dom)
    assert verdict and verdict[1] == rec["verdict"].upper()
    for step in rec["steps"]:
        assert step["name"] in dom
    import matplotlib.image as mpimg
    img = mpimg.imread(shot)
    assert img.shape[0] >= 800 and img.shape[1] >= 1100
    # not blank: the verdict's colour, text and plots make many distinct colours
    assert len(np.unique((img[..., :3] * 255).astype(np.uint8).reshape(-1, 3), axis=0)) > 50


def _plan_copy(tmp_path, source, edit):
    doc = source.read_text().replace('bench = "../bench.toml"',
                                     f'bench = "{(source.parent.parent / "bench.toml")}"')
    doc = doc.replace('"../scenarios/', f'"{source.parent.parent / "scenarios"}/')
    path = tmp_path / "plan.toml"
    path.write_text(edit(doc))
    return path


WHEEL_LOADER = ROOT / "config/wheel_loader_osp/plans/damping.toml"


def test_a_wrong_limit_fails_its_step_and_exits_1_and_stop_skips_the_rest(tmp_path):
    # the first step's peak pressure limit at 1 bar (the quarter turn makes tens of bar);
    # with on_fail = stop the second step does not run
    plan = _plan_copy(tmp_path, WHEEL_LOADER, lambda d: d.replace(
        "max = 210.0               # the LS pump's cut-off (plant.toml max_pressure_pa)",
        "max = 1.0\n[[steps.measures]]\nmeasure = \"final_state\"\nequals = \"running\"", 1)
        .replace('name = "quarter turn, damping off"',
                 'name = "quarter turn, damping off"\non_fail = "stop"', 1))
    r = rig("test", str(plan), "--dut", "SN-1", "--sim", "--out", str(tmp_path / "o"))
    assert r.returncode == 1, r.stderr
    rec = json.loads((tmp_path / "o" / "record.json").read_text())
    first, second = rec["steps"]
    assert first["outcome"] == "fail" and second["outcome"] == "not run"
    bad = first["measures"][0]
    assert bad["outcome"] == "fail" and bad["value"] > 1.0
    assert "peak_load_pressure_bar" in first["reason"]
    assert first["measures"][1]["outcome"] == "pass"       # the other measure still counted
    assert second["log"] is None
    assert rec["verdict"] == "fail"
    suite = ET.parse(tmp_path / "o" / "junit.xml").getroot()
    assert suite.get("failures") == "1" and int(suite.get("skipped")) == 3


BAD = [
    (lambda d: d.replace('measure = "peak_load_pressure_bar"', 'measure = "peak_pressure"', 1),
     "'peak_pressure' is not one of"),
    (lambda d: d.replace("max = 210.0               # the LS pump's cut-off (plant.toml "
                         "max_pressure_pa)", "", 1), "needs one limit"),
    (lambda d: d.replace('equals = "running"', 'equals = "running"\nmax = 3.0', 1),
     "needs one limit"),
    (lambda d: d.replace('measure = "peak_load_pressure_bar"',
                         'measure = "weighted_lateral_rms_m_s2"', 1), "no bench log has"),
    (lambda d: d.replace('measure = "peak_load_pressure_bar"',
                         'measure = "load_pressure_at_torque_bar"', 1), "needs branch"),
    (lambda d: d.replace('measure = "fault_events"\nmax = 0',
                         'measure = "fault_events"\nequals = "0"', 1), "is a number"),
    (lambda d: d.replace('name = "quarter turn, damping on (test 20)"',
                         'name = "quarter turn, damping off"', 1), "two steps have this name"),
    (lambda d: d.replace('"damping.enabled=true"', '"damping.enabled=7"', 1), "damping.enabled"),
    (lambda d: d.replace("quarter_turn_stop.toml", "nope.toml", 1), "not found"),
    (lambda d: d.replace("max = 210.0", "max = inf", 1), "max"),
    (lambda d: d + "\n[[steps]]\nname = \"x\"\nkind = \"manual\"\n", "needs its instruction"),
    (lambda d: d + "\nsurprise = 1\n", "surprise"),
    (lambda d: d.replace('"sensors.load_pressure_pa"]', '"sensors.nope_bar"]', 1),
     "has no field 'nope_bar'"),
    (lambda d: d.replace('"sensors.load_pressure_pa"]', '"truth.seat_lateral_acceleration_m_s2"]',
                         1), "no numeric topic 'truth'"),
]


@pytest.mark.parametrize("edit,needle", BAD, ids=[n for _, n in BAD])
def test_a_bad_plan_is_one_line_exit_2_and_nothing_runs(edit, needle, tmp_path, capsys):
    from tests.adversarial import refused
    plan = _plan_copy(tmp_path, WHEEL_LOADER, edit)
    refused(capsys, ["test", plan, "--dut", "SN-1", "--sim", "--out", tmp_path / "o"],
            needle, keep=[plan], source=plan)
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize("argv,needle", [
    (["--dut", "SN 1"], "--dut"), (["--dut", "../x"], "--dut"),
    (["--dut", "SN1", "--operator", "a\nb"], "--operator"),
    (["--dut", "SN1", "--interface", "virtual"], "--sim"),
])
def test_bad_identity_or_options_are_refused(argv, needle, tmp_path, capsys):
    from tests.adversarial import refused
    refused(capsys, ["test", WHEEL_LOADER, "--sim", "--out", tmp_path / "o", *argv],
            source=needle)
    assert not (tmp_path / "o").exists()


def test_an_existing_results_folder_is_never_written_into(tmp_path, capsys):
    from tests.adversarial import refused
    (tmp_path / "o").mkdir()
    (tmp_path / "o" / "record.json").write_text("keep")
    refused(capsys, ["test", WHEEL_LOADER, "--dut", "SN1", "--sim", "--out", tmp_path / "o"],
            "not empty", keep=[tmp_path / "o" / "record.json"], source="--out")


@pytest.mark.real_clock
def test_a_stop_signal_ends_the_plan_aborted_and_keeps_what_was_measured(tmp_path):
    # real_clock: the signal must land while the second step runs, a few tenths of a second
    # of wall time on the simulated plant; beside the rest of the suite on two cores, this
    # test's own process could be kept from reading the step's line until the step was over
    proc = subprocess.Popen([RIG, "test", str(WHEEL_LOADER), "--dut", "SN1", "--sim", "--out",
                             str(tmp_path / "o")], cwd=ROOT, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    # wait (reading its progress, no sleep) until the second step has started, then stop it
    for line in proc.stdout:
        if line.startswith("rig test: step 2/2"):
            proc.send_signal(signal.SIGINT)
            break
    out, err = proc.communicate(timeout=120)
    assert proc.returncode == 3, err                     # aborted: the unit not judged
    rec = json.loads((tmp_path / "o" / "record.json").read_text())
    assert rec["verdict"] == "aborted"
    first, second = rec["steps"]
    assert first["outcome"] in ("pass", "fail") and first["measures"][0]["value"] is not None
    assert second["outcome"] == "aborted"
    log = read_log(tmp_path / "o" / second["log"])
    assert log.finished                                  # the step's log is complete
    last = log.topic("/rig/commands").payloads[-1]
    assert last["rig_state"] != 2                        # and the rig left safe, not running
    assert "ABORTED" in out


def test_value_at_crossing_against_analytic_branches():
    """y = 3x + 1 on the rising branch of a sine, 3x - 1 on the falling: the measure must
    give each branch's value and the hysteresis of 2; and the median rides out noise."""
    from rig.logs.signals import value_at_crossing
    t = np.arange(0, 4.0, 0.001)
    x = np.sin(2 * np.pi * 0.5 * t)
    rising = np.cos(2 * np.pi * 0.5 * t) > 0
    y = 3 * x + np.where(rising, 1.0, -1.0)
    assert value_at_crossing(t, x, y, 0.5, "rising") == pytest.approx(2.5, abs=0.02)
    assert value_at_crossing(t, x, y, 0.5, "falling") == pytest.approx(0.5, abs=0.02)
    assert value_at_crossing(t, x, y, -0.25, "rising") == pytest.approx(0.25, abs=0.02)
    rng = np.random.default_rng(7)
    xn = x + rng.normal(0, 0.01, len(t))
    assert value_at_crossing(t, xn, y, 0.5, "rising") == pytest.approx(2.5, abs=0.1)
    with pytest.raises(ValueError, match="never passes 1.5"):
        value_at_crossing(t, x, y, 1.5, "rising")


# -- the two-process bench ------------------------------------------------------------------
END_STOP = ROOT / "config/steering_unit_end_stop"
# on a real clock this shared machine stalls for milliseconds: the timeouts relaxed (the
# lockstep tests hold them to the bench's values)
RELAXED = ["--set", "limits.sensor_timeout_s=0.5", "--set", "limits.watchdog_s=1.0",
           "--set", "bench_io.timeout_s=0.5"]
# the stand-in's timeouts, loosened: a deviation, which a rig test says
DEVIATION = ["--deviation", "the two-process stand-in: UDP on a shared 2-core VM"]


def _netns():
    if os.geteuid() != 0 or not shutil.which("unshare") or not shutil.which("ip"):
        return "needs root, unshare and ip for a network namespace of its own"
    r = subprocess.run(["unshare", "-n", "true"], capture_output=True)
    return None if r.returncode == 0 else "unshare -n is not permitted here"


@pytest.mark.real_clock
@pytest.mark.real_clock
def test_the_same_plan_on_the_two_process_bench_gives_the_sim_verdicts(tmp_path):
    """One plan, two runs: --sim (lockstep) and the bench path (`rig test` on a real clock
    against `rig plant` over udp_multicast, both in a network namespace of the test's own);
    then `rig run --scenario` on the same set-up moves the robot as the profile says."""
    why = _netns()
    if why:
        pytest.skip(why)
    plan = tmp_path / "plan.toml"
    # The stand-in's loop on this 2-core VM skips 0.2-0.5 % of its deadlines even when it
    # runs alone (the VM pauses the guest for milliseconds: DESIGN.md), over the default
    # 0.1 % that makes a step an invalid test, and udp_multicast loses a frame now and then
    # (8 % skipped and a lost frame with other work beside it); this plan allows 10 % and
    # 20 frames, so that what it checks is the agreement of the verdicts (the rules
    # themselves: tests/test_loop_health.py)
    plan.write_text(f'''name = "hold above the band"
bench = "{END_STOP / 'bench.toml'}"
max_skipped_percent = 10.0
max_lost_frames = 20
[[steps]]
name = "hold 6 Nm"
scenario = "{END_STOP / 'scenarios/hold_3nm.toml'}"
set = ["scenario.profile.torque_nm=6.0"]
[[steps.measures]]
measure = "wheel_oscillation_rad_s"
max = 1.0
[[steps.measures]]
measure = "wheel_mean_speed_rad_s"
ref = 0.0
tol = 0.1
[[steps.measures]]
measure = "final_state"
equals = "running"
''')
    sim = rig("test", str(plan), "--dut", "SN-9", "--sim", "--out", str(tmp_path / "sim"),
              *RELAXED, *DEVIATION)
    assert sim.returncode in (0, 1), sim.stderr
    common = ["--config", str(END_STOP / "bench.toml"), "--interface", "udp_multicast",
              "--channel", "239.74.163.4", *RELAXED]
    d = tmp_path
    script = (
        "set -e; ip link set lo up; ip route add 224.0.0.0/4 dev lo; "
        f"{RIG} plant {' '.join(common)} --duration 30 > {d}/plant.txt 2>&1 & "
        f"{RIG} test {plan} --dut SN-9 --out {d}/bench {' '.join(common[2:])} "
        f"{' '.join(shlex.quote(a) for a in DEVIATION)} "
        f"< /dev/null > {d}/bench.txt 2>&1 || echo $? > {d}/bench.rc; "
        f"{RIG} run {' '.join(common)} --scenario {END_STOP / 'scenarios/hold_3nm.toml'} "
        # the robot's run logged as a long bench run is: CDR, a file every second
        f"--set operator.auto_enable=true --enable --set 'log.encoding=\"cdr\"' "
        f"--set log.split_every_s=1.0 --log-dir {d}/run > {d}/run.txt 2>&1; "
        "kill %1; wait || true")
    (d / "run").mkdir()
    r = subprocess.run(["unshare", "-n", "bash", "-c", script], cwd=ROOT, capture_output=True,
                       text=True, timeout=180)
    diag = "".join((d / f).read_text() for f in ("bench.txt", "run.txt", "plant.txt")
                   if (d / f).exists()) + r.stderr
    a = json.loads((d / "sim" / "record.json").read_text())
    b = json.loads((d / "bench" / "record.json").read_text())
    assert b["mode"] == "bench" and b["verdict"] != "error", diag
    loop = b["steps"][0]["loop"]
    # a daemon started beside a plant that runs already: the frames queued meanwhile are
    # discarded, and its first frames fault nothing (each stream's first frame a sync)
    step_log = read_log(d / "bench" / b["steps"][0]["log"])
    ev = step_log.topic("/rig/events")
    first_ns = ev.times_ns[0]
    assert not [e for t, e in zip(ev.times_ns, ev.payloads)
                if e["kind"] == "rx_fault" and t == first_ns], ev.payloads[:6]
    print(f"two-process bench loop: {loop['cycles']} cycles, {loop['skipped']} skipped "
          f"({loop['skipped_percent']:.3g} %), lateness p99 {loop['lateness_p99_s']:.3g} s, "
          f"faults {loop['faults_by_kind']}")
    # the verdicts agree, and each measure within its stated tolerance: the wheel's speeds
    # within 0.05 rad/s (half the hold criterion; the bench's loop jitters and its clock
    # starts the profile a few cycles later), the state it ended in exactly. (Not the fault
    # count: on this shared 2-core machine, beside the rest of the suite, a starved bench
    # loses frames over UDP, counted as counter_jump faults that do not trip the rig; a
    # real bench does not share its CPUs)
    tolerance = {"wheel_oscillation_rad_s": 0.05, "wheel_mean_speed_rad_s": 0.05}
    differences = []
    for ma, mb in zip(a["steps"][0]["measures"], b["steps"][0]["measures"]):
        if ma["name"] in tolerance:
            delta = abs(ma["value"] - mb["value"])
            differences.append(f"{ma['name']}: sim {ma['value']:.4g}, bench "
                               f"{mb['value']:.4g}, differ by {delta:.3g}")
            assert delta <= tolerance[ma["name"]], differences
        else:
            differences.append(f"{ma['name']}: sim {ma['value']}, bench {mb['value']}")
            assert ma["value"] == mb["value"], differences
        assert ma["outcome"] == mb["outcome"], differences
    print("two-process bench against --sim: " + "; ".join(differences))
    assert a["verdict"] == b["verdict"]
    # rig run --scenario: the robot's logged torque is the profile's, evaluated here from the
    # scenario file (a hold: -T min(1, (t - start)/rise) against the left stop), its time
    # counted from the cycle the rig started running
    sc = tomllib.loads((END_STOP / "scenarios/hold_3nm.toml").read_text())["profile"]
    first = next((d / "run").glob("rig-*-0000.mcap"))
    assert len(list((d / "run").glob("rig-*.mcap"))) >= 3, diag       # the 3.5 s run, split
    log = read_log(first.with_name(first.name.replace("-0000.mcap", ".mcap")))
    assert log.finished and log.channels["/rig/commands"].encoding == "cdr"
    ev = log.topic("/rig/events")
    start_ns = next(t for t, e in zip(ev.times_ns, ev.payloads)
                    if e["kind"] == "state" and e["detail"] == "running")
    cmd = log.topic("/rig/commands")
    dt = 1e-3
    checked = 0
    first_cycle = None
    for t_ns, p in zip(cmd.times_ns, cmd.payloads):
        if t_ns < start_ns or p["rig_state"] != 2:
            continue
        first_cycle = p["cycle"] if first_cycle is None else first_cycle
        t = (p["cycle"] - first_cycle) * dt - sc["start_s"]
        want = 0.0 if t <= 0 else -sc["torque_nm"] * min(1.0, t / sc["rise_s"])
        assert p["robot_torque_nm"] == pytest.approx(want, abs=1e-6), (p, t)
        checked += 1
    # every running cycle checked: the rise and well into the hold, however many deadlines
    # a loaded machine skipped (the profile's time counts the cycles the robot ran)
    assert checked > 500, diag


def test_every_log_carries_its_provenance_and_inspect_prints_it(tmp_path):
    """A replay's log (not only a test run's): the software's commit and dirty flag, and the
    SHA-256 of every configuration file it was read from, hashed here again."""
    cfg = ROOT / "config/closed_centre_ehps"
    out = tmp_path / "r.mcap"
    r = rig("replay", str(cfg / "scenarios/step_10deg.toml"), "--out", str(out),
            "--no-progress", "--set", "scenario.duration_s=0.1")
    assert r.returncode == 0, r.stderr
    js = json.loads(rig("inspect", str(out), "--json").stdout)
    prov = js["provenance"]
    files = {"bench.toml", "plant.toml", "boost_curves.toml", "closed_centre_ehps.dbc",
             "step_10deg.toml"}
    got = {Path(k).name: v for k, v in prov["config_sha256"].items()}
    assert set(got) == files
    for k, v in prov["config_sha256"].items():
        p = ROOT / k if not Path(k).is_absolute() else Path(k)
        assert v == hashlib.sha256(p.read_bytes()).hexdigest(), k
    head = subprocess.run(["git", "rev-parse", "HEAD"], cwd=ROOT, capture_output=True,
                          text=True)
    if head.returncode == 0:
        assert prov["commit"] == head.stdout.strip()
    assert prov["dut"] is None and prov["operator"] is None
    text = rig("inspect", str(out)).stdout
    from importlib.metadata import version
    assert f"software ehps-rig {version('ehps-rig')} {prov['commit']}" in text
    assert f"config {next(iter(prov['config_sha256']))} sha256" in text


def test_a_step_s_mf4_export_names_its_operator_unit_article_and_software(shipped, tmp_path):
    """A test step's log exported to MF4 and opened with asammdf: the header's author,
    project and subject are the operator, article and unit the run was given; the file
    history opens with the rig's run (at its start, with its software and version and the
    operator as user) and the export; the full record is attached, as the log keeps it."""
    from asammdf import MDF
    plan = next(p for p in PLANS if p.parent.parent.name == "wheel_loader_osp")
    out = shipped[plan][0]
    step = sorted(out.glob("*.mcap"))[0]
    r = rig("export", str(step), str(tmp_path / "step.mf4"))
    assert r.returncode == 0, r.stderr
    meta = read_log(step).metadata
    mdf = MDF(str(tmp_path / "step.mf4"))
    try:
        assert (mdf.header.author, mdf.header.project, mdf.header.subject) == \
            ("ci", "wheel_loader_osp", "SN-4711")
        tx = ET.fromstring(mdf.header.comment).find("TX").text
        assert "unit SN-4711, station hil-3, operator ci" in tx
        logged, exported = [ET.fromstring(fh.comment) for fh in mdf.file_history[:2]]
        version = meta["rig.versions"]["ehps-rig"]
        assert logged.find("tool_id").text == "ehps-rig"
        assert logged.find("tool_version").text == version
        assert logged.find("user_name").text == "ci"
        assert meta["rig.provenance"]["commit"] in logged.find("TX").text
        start = datetime.datetime.fromisoformat(meta["rig.run"]["start_utc"])
        assert abs((mdf.file_history[0].time_stamp - start).total_seconds()) < 1e-6
        assert exported.find("TX").text == f"exported from {step.name} by rig export"
        names = [str(a.file_name) for a in mdf.attachments]
        record = json.loads(mdf.extract_attachment(names.index("rig_run.json"))[0])
        assert record == {k: meta[k] for k in ("rig.run", "rig.versions", "rig.provenance")}
    finally:
        mdf.close()


def test_the_operator_confirms_aborts_or_is_absent():
    """The bench's console prompt: Enter confirms, `a` aborts, the end of input (no operator)
    aborts, and a stop signal while it waits ends the wait."""
    import io

    from rig.bench.runner import ConsoleOperator
    from rig.loop.stop import StopRequest

    def answer(text, stop=None):
        r, w = os.pipe()
        os.write(w, text.encode())
        os.close(w)
        with os.fdopen(r) as stdin:
            out = io.StringIO()
            got = ConsoleOperator(stop or StopRequest(), stdin=stdin, out=out).confirm(
                "step", "turn the wheel")
        assert "turn the wheel" in out.getvalue()
        return got

    assert answer("\n") is True
    assert answer("a\n") is False
    assert answer("abort\n") is False
    assert answer("") is False
    stopped = StopRequest()
    stopped.set()
    assert answer("\n", stopped) is False


def test_a_manual_scenario_on_the_bench_waits_for_the_operator(tmp_path):
    """`rig run --scenario` where the profile is the operator's (the closed-centre rig's
    wheel, turned by hand): the instruction is shown, and without a confirmation nothing
    runs (no log, exit 1)."""
    r = subprocess.run([RIG, "run", "--scenario",
                        str(ROOT / "config/closed_centre_ehps/scenarios/sine_25deg.toml"),
                        "--log-dir", str(tmp_path)], cwd=ROOT, capture_output=True, text=True,
                       stdin=subprocess.DEVNULL, timeout=60)
    assert r.returncode == 1, r.stderr
    assert "operator: drive scenario sine_25deg by hand for 6 s" in r.stdout
    assert "not confirmed: nothing run" in r.stdout
    assert not list(tmp_path.glob("*.mcap"))


@pytest.mark.parametrize("bench", ["bench.toml", "bench_fd.toml"])
def test_the_simulated_plant_on_the_lockstep_bus_logs_what_the_virtual_bus_does(bench,
                                                                               tmp_path):
    """`rig test --sim` hands frames between the simulated plant and the daemon on the
    lockstep bus; on python-can's virtual bus the same steps log the same payloads, count
    the same cycles and measure the same values."""
    import threading

    from rig.bench.plan import load_plan
    from rig.bench.runner import PlanRunner, SimulatedOperator
    from rig.logs.compare import compare
    cc = ROOT / "config" / "closed_centre_ehps"
    plan_path = tmp_path / "plan.toml"
    plan_path.write_text(
        f'name = "bus check"\nbench = "{cc / bench}"\n\n[[steps]]\nname = "step"\n'
        f'scenario = "{cc / "scenarios/step_10deg.toml"}"\nset = ["scenario.duration_s=1.0"]\n'
        '[[steps.measures]]\nmeasure = "fault_events"\nmax = 0\n'
        '[[steps.measures]]\nmeasure = "oscillation_envelope_bar"\nmax = 1.0\n')
    runs = {}
    for bus in ("virtual", "lockstep"):
        out = tmp_path / bus
        out.mkdir()
        runner = PlanRunner(load_plan(plan_path, sim=True), out, "SN-1", "ci", "hil-3",
                            threading.Event(), SimulatedOperator(), sim_bus=bus)
        record = runner.run()
        step = record["steps"][0]
        log = next(out.glob("*.mcap"))
        assert read_log(log).metadata["rig.run"]["sim_bus"] == bus    # the log says which
        runs[bus] = (log, step["measures"], step["loop"]["cycles"], step["outcome"])
    (la, ma, ca, oa), (lb, mb, cb, ob) = runs["virtual"], runs["lockstep"]
    assert oa == ob == "pass" and ca == cb > 900
    rows = compare(la, lb)
    assert {"/can/rx", "/can/tx", "/rig/sensors"} <= rows.keys()
    # every topic the same, on the loop's clock, but the events' (and their Foxglove log's)
    # summary line, which holds the run's compute figures and its log's path
    assert all(diff == 0 for topic, (_, diff, _) in rows.items()
               if topic not in ("/rig/events", "/rig/log")), rows
    assert ma == mb
