"""Operator safety and calibration on the bench path, in lockstep through an injected clock:
the daemon starts (and restarts) armed with safe commands; enable, disable and reset as an
operator's requests (reset refused while its cause persists); the bench's safety frame
(E-stop chain, enable switch, door, the frame lost) puts the rig safe within one period;
SIGUSR1 resets; the control socket refuses other words and a socket of the wrong mode;
calibration is applied between decode and the checks, the tare recovers an offset injected
into the simulated torque sensor, a stale calibration is refused."""
import datetime
import os
import signal
import socket
import subprocess
import sys
import threading

import can
import pytest

from rig.bench.calibration import (
    Calibration,
    CalibrationEntry,
    RestSampler,
    calibration_for,
    read_calibration,
    tare_offsets,
    write_calibration,
)
from rig.bench.control_client import check_socket, send_request
from rig.bench.control_socket import SOCKET_NAME, ControlServer
from rig.bench.daemon import BenchDaemon
from rig.bench.requests import OperatorRequests
from rig.canbus.canio import open_bus
from rig.errors import RigInputError
from rig.logs.reader import read_log
from rig.loop.stop import StopRequest
from rig.sim.plant_runner import LockstepClock, PlantRunner
from tests.conftest import CONFIG, ROOT, make_setup

AT_REST = CONFIG / "scenarios" / "at_rest.toml"

SAFE = make_setup().safe_commands
PERIOD = 0.001
RIG = [sys.executable, "-m", "rig.cli"]
_channels = iter(range(10 ** 6))


def bench(tmp_path, duration=1.0, at=(), scenario=None, calibration=None, sampler=None,
          reset=None, auto_enable=False, plant_out=None, hooks=(), requests=None,
          **overrides):
    """The daemon against the plant node on the virtual bus in lockstep. at: [(t, request)]
    operator requests made at plant time t (served between the daemon's cycles). Returns
    (summary, log, replies {t: reply})."""
    channel = f"operator-{next(_channels)}"
    args = {"can.channel": channel, "scenario.duration_s": 2.0, **overrides}
    setup = make_setup(**args) if scenario is None else make_setup(scenario, **args)
    plant_bus = can.Bus(interface="virtual", channel=channel, preserve_timestamps=True)
    runner = PlantRunner(setup, plant_bus)
    clock = LockstepClock(runner, setup.period_s)
    runner.node.publish(0.0)
    requests = requests or OperatorRequests()
    path = tmp_path / f"{channel}.mcap"
    daemon = BenchDaemon(setup, path, clock=clock, duration_s=duration, install_signals=False,
                         realtime=False, requests=requests, calibration=calibration,
                         sampler=sampler, reset=reset, auto_enable=auto_enable,
                         bus_factory=lambda: open_bus(setup.bench.can,
                                                      {f.frame_id for f in setup.rig_rx_frames}))
    if plant_out is not None:
        plant_out.append(runner.node.outputs)
        clock.hooks.append(lambda t: plant_out.__setitem__(0, runner.node.outputs))
    clock.hooks.extend(hooks)
    pending = {round(t / PERIOD): word for t, word in at}
    made = {}

    def hook(t):
        k = round(t / PERIOD)
        if k in pending:
            made[round(k * PERIOD, 6)] = requests.submit(pending.pop(k))
    clock.hooks.append(hook)
    try:
        summary = daemon.run()
    finally:
        plant_bus.shutdown()
    return summary, read_log(path), {t: r.reply for t, r in made.items()}


def states(log):
    ev = log.topic("/rig/events")
    off = log.loop_offset_ns          # the loop's own time: what the requests were made at
    return [(round((t - off) * 1e-9, 6), e["detail"]) for t, e in zip(ev.times_ns, ev.payloads)
            if e["kind"] == "state"]


def commands(log):
    c = log.topic("/rig/commands")
    off = log.loop_offset_ns
    return [((t - off) * 1e-9, tuple(p[k] for k in ("right_meter_in_valve_frac",
                                            "right_meter_out_valve_frac",
                                            "left_meter_in_valve_frac",
                                            "left_meter_out_valve_frac", "load_valve_frac")),
             p["rig_state"]) for t, p in zip(c.times_ns, c.payloads)]


def test_start_ends_armed_with_safe_commands_and_never_runs_by_itself(tmp_path):
    summary, log, _ = bench(tmp_path, duration=0.5)
    assert [d for _, d in states(log)] == ["armed: all sensor frames received",
                                           "safe: shutdown"]
    assert all(cmd == SAFE for _, cmd, _ in commands(log))
    assert summary.exit_status == 0 and summary.armed
    # the status frame says armed (1) until the shutdown
    tx = [it for p in log.topic("/can/tx").payloads for it in p["items"] if it["id"] == 0x500]
    assert tx and all(int(it["data"][:2], 16) & 0xF == 1 for it in tx[1:-1])


def test_enable_disable_enable(tmp_path):
    summary, log, replies = bench(tmp_path, duration=0.6, at=[
        (0.005, "enable"), (0.1, "enable"), (0.3, "disable"), (0.4, "enable"),
        (0.45, "status")])
    # 5 ms after start the rig has not been armed for arm_cycles (10) clean cycles
    assert replies[0.005]["ok"] is False and "clean cycles" in replies[0.005]["refused"]
    assert replies[0.1]["ok"] and replies[0.1]["state"] == "running"
    assert replies[0.3]["ok"] and replies[0.3]["state"] == "armed"
    # a status says what the loop measured last (a station's live view): the sensors logged
    # by the cycle it was served after, every declared measurement; and the run's log
    status = replies[0.45]
    values = status.pop("values")
    sensors = log.topic("/rig/sensors")
    k = max(i for i, t in enumerate(sensors.times_ns)
            if t - log.loop_offset_ns <= round(status["t_s"] * 1e9))
    logged = sensors.payloads[k]
    assert set(values) == set(logged) - {"cycle"}
    assert values == {name: pytest.approx(logged[name], rel=1e-9) for name in values}
    assert status.pop("log") == str(tmp_path / "operator-1.mcap").replace(
        "operator-1", sorted(p.stem for p in tmp_path.glob("operator-*.mcap"))[0])
    assert status.pop("calibration") == {"file": None, "valid_until_utc": None,
                                         "stale": None}
    assert replies[0.45] == {"ok": True, "request": "status", "state": "running",
                             "t_s": pytest.approx(0.45, abs=PERIOD), "faults": 0,
                             "overruns": 0, "id": None, "by": "operator",
                             "cycles": round(0.45 / PERIOD), "faults_by_kind": {},
                             "bench_io": {"estop": "closed", "enable": "closed",
                                          "door_closed": "closed"}}
    s = states(log)
    assert [d for _, d in s] == ["armed: all sensor frames received",
                                 "running: enabled by operator",
                                 "armed: disabled by operator",
                                 "running: enabled by operator", "safe: shutdown"]
    t_on, t_off, t_on2 = s[1][0], s[2][0], s[3][0]
    # a request is served between two cycles (the event carries the time of the cycle
    # before it) and acts from the next: within one period of being made
    assert t_on == pytest.approx(0.1, abs=PERIOD + 1e-9)
    cmds = commands(log)
    eps = 1e-6
    assert all(c == SAFE for t, c, _ in cmds if t < t_on + eps or t_off + eps < t < t_on2 + eps)
    assert sum(c != SAFE for t, c, _ in cmds if t_on + eps < t < t_off + eps) > \
        0.9 * (t_off - t_on) / PERIOD
    assert any(c != SAFE for t, c, _ in cmds if t_on < t < t_off)


def test_estop_puts_the_rig_safe_in_the_cycle_its_frame_arrives(tmp_path):
    summary, log, _ = bench(tmp_path, duration=0.8, at=[(0.1, "enable")],
                            **{"scenario.bench.estop_at_s": 0.4})
    s = dict((d, t) for t, d in states(log))
    assert s["safe: estop"] == pytest.approx(0.4, abs=1e-9)
    assert all(c == SAFE for t, c, _ in commands(log) if t >= 0.4 - 1e-9)
    assert any(c != SAFE for t, c, _ in commands(log) if 0.2 < t < 0.4)
    assert summary.ended_on == "estop" and summary.exit_status == 3
    assert summary.verdict() == "rig run: ended safe on a fault: estop"


@pytest.mark.parametrize("event, fault", [("enable_open_at_s", "enable_switch_open"),
                                          ("door_open_at_s", "interlock_open door_closed")])
def test_an_open_enable_switch_or_door_while_running_puts_it_safe(tmp_path, event, fault):
    _, log, _ = bench(tmp_path, duration=0.6, at=[(0.1, "enable")],
                      **{f"scenario.bench.{event}": 0.3})
    s = dict((d, t) for t, d in states(log))
    assert s[f"safe: {fault}"] == pytest.approx(0.3, abs=1e-9)


def test_the_enable_switch_open_keeps_an_armed_rig_armed(tmp_path):
    _, log, replies = bench(tmp_path, duration=0.4, at=[(0.2, "enable")],
                            **{"scenario.bench.enable_open_at_s": 0.0})
    assert replies[0.2]["refused"] == "the enable switch is open"
    assert [d for _, d in states(log)] == ["armed: all sensor frames received",
                                           "safe: shutdown"]


def test_a_lost_safety_frame_puts_it_safe_at_the_second_missing_frame(tmp_path):
    _, log, _ = bench(tmp_path, duration=0.6, at=[(0.1, "enable")],
                      **{"scenario.bench.frame_lost_at_s": 0.3})
    (t, d), = [(t, d) for t, d in states(log) if d.startswith("safe: bench_io_lost")]
    assert d == "safe: bench_io_lost id=0x050"
    # last frame at 0.299; timeout 1.5 periods: due at 0.300, tripped at 0.301
    assert t == pytest.approx(0.301, abs=1e-9)


def test_reset_is_refused_while_the_estop_is_pressed_and_rearms_once_released(tmp_path):
    summary, log, replies = bench(tmp_path, duration=1.0, at=[
        (0.1, "enable"), (0.4, "reset"), (0.6, "reset"), (0.7, "status"), (0.8, "enable")],
        **{"scenario.bench.estop_at_s": 0.3, "scenario.bench.estop_released_at_s": 0.5})
    assert replies[0.4]["ok"] is False
    assert replies[0.4]["refused"] == "the cause persists: the E-stop chain is open"
    assert replies[0.4]["safe_reason"] == "estop"
    assert replies[0.6]["ok"] and replies[0.6]["state"] == "init"
    assert replies[0.7]["state"] == "armed"          # re-armed, not running by itself
    assert replies[0.8]["ok"] and replies[0.8]["state"] == "running"
    assert [d for _, d in states(log)] == [
        "armed: all sensor frames received", "running: enabled by operator", "safe: estop",
        "init: reset by operator", "armed: all sensor frames received",
        "running: enabled by operator", "safe: shutdown"]
    enabled = [t for t, d in states(log) if d == "running: enabled by operator"]
    assert enabled == [pytest.approx(0.1, abs=PERIOD + 1e-9), pytest.approx(0.8, abs=PERIOD + 1e-9)]
    assert summary.exit_status == 0        # ended clean: the fault was cleared


def test_sigusr1_is_a_reset_request(tmp_path):
    flag = StopRequest()
    old = signal.signal(signal.SIGUSR1, flag.set)
    sent = []

    def tamper_time(t):
        if round(t / PERIOD) == 600 and not sent:
            sent.append(t)
            os.kill(os.getpid(), signal.SIGUSR1)
    try:
        summary, log, _ = bench(tmp_path, duration=0.8, reset=flag, hooks=[tamper_time],
                                **{"scenario.bench.estop_at_s": 0.3,
                                   "scenario.bench.estop_released_at_s": 0.5})
    finally:
        signal.signal(signal.SIGUSR1, old)
    assert sent
    d = [d for _, d in states(log)]
    assert d[:4] == ["armed: all sensor frames received", "safe: estop",
                     "init: reset by operator", "armed: all sensor frames received"]


def test_a_run_with_no_plant_never_arms_and_says_so(tmp_path):
    setup = make_setup(**{"can.channel": f"operator-{next(_channels)}"})
    from rig.loop.clock import VirtualClock
    daemon = BenchDaemon(setup, tmp_path / "empty.mcap", clock=VirtualClock(0.0),
                         duration_s=0.05, install_signals=False, realtime=False)
    summary = daemon.run()
    assert not summary.armed and summary.exit_status == 3
    assert summary.verdict() == ("rig run: never armed: no frame 0x050, 0x110, 0x111, 0x112 "
                                 "received")


# --- the control socket ----------------------------------------------------------------------
class _Loop:
    """Stands in for ControlLoop at the socket's end: answers as operator_request does."""
    def operator_request(self, word, now_s, by="operator"):
        return {"ok": word == "status", "request": word, "state": "armed"}

    def event(self, t_ns, kind, detail):
        self.events = getattr(self, "events", []) + [(kind, detail)]


def _serve_until(requests, done):
    while not done.is_set():
        requests.serve(_Loop(), 0.0)
        done.wait(0.001)


def test_control_socket_answers_one_line_and_refuses_what_is_not_a_request(tmp_path):
    requests = OperatorRequests()
    server = ControlServer(tmp_path, requests)
    done = threading.Event()
    pump = threading.Thread(target=_serve_until, args=(requests, done))
    pump.start()
    try:
        path = tmp_path / SOCKET_NAME
        assert oct(os.stat(path).st_mode & 0o777) == oct(0o660)
        reply = send_request(path, "status")
        assert reply == {"ok": True, "request": "status", "state": "armed",
                         "id": reply["id"], "by": f"root (uid 0, pid {os.getpid()})",
                         "utc": reply["utc"]}
        answered = datetime.datetime.fromisoformat(reply["utc"])
        assert abs((datetime.datetime.now(datetime.UTC) - answered).total_seconds()) \
            < 60
        assert reply["id"].startswith(f"{os.getpid()}-")
        with pytest.raises(RigInputError, match="not a request"):
            send_request(path, "launch")
        # the daemon's side refuses it too, in one JSON line
        s = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        s.connect(str(path))
        s.sendall(b"launch\n")
        line = s.makefile().readline()
        s.close()
        assert line.endswith("\n") and '"ok":false' in line.replace(" ", "")
        assert "unknown request" in line
        os.chmod(path, 0o666)
        with pytest.raises(RigInputError, match="mode 0666, expected 0660"):
            send_request(path, "status")
        with pytest.raises(RigInputError, match="mode 0666"):
            check_socket(path)
    finally:
        done.set()
        pump.join()
        server.close()
    assert not (tmp_path / SOCKET_NAME).exists()


def test_rig_ctl_cli_refuses_a_word_and_a_missing_socket(tmp_path):
    for argv, needle in ((["ctl", "fire", "--dir", str(tmp_path)], "'fire': not a request"),
                         (["ctl", "status", "--dir", str(tmp_path)], "no control socket")):
        r = subprocess.run(RIG + argv, capture_output=True, text=True, cwd=ROOT)
        assert r.returncode == 2 and r.stderr.count("\n") == 1 and needle in r.stderr


def test_rig_run_enable_is_refused_where_the_bench_does_not_allow_it(tmp_path):
    r = subprocess.run(RIG + ["run", "--enable", "--log-dir", str(tmp_path), "--duration",
                              "0.1"], capture_output=True, text=True, cwd=ROOT)
    assert r.returncode == 2
    assert r.stderr.strip() == ("rig: --enable: this bench does not allow running without an "
                                "operator's request (operator.auto_enable = false in "
                                "bench.toml)")


# --- calibration -----------------------------------------------------------------------------
NOW = datetime.datetime(2026, 12, 17, 9, 0, tzinfo=datetime.UTC)


def entry(offset, gain=1.0, made=NOW, days=90.0):
    return CalibrationEntry(offset=offset, gain=gain, made_utc=made, made_by="test",
                            valid_days=days)


def test_calibration_applies_gain_and_offset_between_decode_and_the_checks(tmp_path):
    # the plant's torque sensor reads 0.3 Nm high; calibration takes it off before the
    # checks and the controller, and the log has the corrected value
    offset = {"plant.sensor_offsets.torsion_bar_torque_nm": 0.3}
    cal = Calibration({"torsion_bar_torque_nm": entry(0.3, gain=2.0)})
    _, raw, _ = bench(tmp_path, duration=0.3, scenario=AT_REST, **offset)
    _, corrected, _ = bench(tmp_path, duration=0.3, scenario=AT_REST, calibration=cal,
                            **offset)
    r = [p["torsion_bar_torque_nm"] for p in raw.topic("/rig/sensors").payloads]
    c = [p["torsion_bar_torque_nm"] for p in corrected.topic("/rig/sensors").payloads]
    # armed, safe commands, the same plant: corrected = 2 (raw - 0.3), to the float
    assert len(r) == len(c) > 200
    assert max(abs(ci - 2.0 * (ri - 0.3)) for ri, ci in zip(r[1:], c[1:])) < 1e-12
    assert corrected.metadata["rig.run"]["calibration"].startswith("{")
    assert raw.metadata["rig.run"]["calibration"] == "none"


def test_tare_recovers_an_offset_injected_into_the_plant_torque_sensor(tmp_path):
    # hands off the wheel (at_rest): the torsion bar carries only what the column's
    # friction holds; the tare measures that plus the sensor's offset, so the plant's own
    # torque over the same cycles is taken off to compare
    sampler = RestSampler(["torsion_bar_torque_nm", "steering_wheel_angle_rad"], settle_s=1.0)
    truth = []

    def truth_sampler(loop, now_s):
        sampler(loop, now_s)
        if len(sampler.samples["torsion_bar_torque_nm"]) > len(truth):
            truth.append(plant_outputs[0][0])
    plant_outputs = []
    summary, _, _ = bench(tmp_path, duration=2.0, sampler=truth_sampler, scenario=AT_REST,
                          plant_out=plant_outputs,
                          **{"plant.sensor_offsets.torsion_bar_torque_nm": 0.3})
    assert summary.armed and not summary.ended_on
    setup = make_setup()
    offsets = tare_offsets(sampler.samples, setup.bench.calibration.tare_max_std)
    n = len(sampler.samples["torsion_bar_torque_nm"])
    assert n == len(truth) > 900
    # within one DBC step of the torque signal (0.001 Nm)
    assert offsets["torsion_bar_torque_nm"] - sum(truth) / n == pytest.approx(0.3, abs=0.001)
    assert abs(offsets["steering_wheel_angle_rad"]) < 0.01
    out = tmp_path / "calibration.toml"
    assert write_calibration(out, Calibration(), offsets, "test", 30.0, NOW) is None
    cal = read_calibration(out, setup.measurements)
    assert cal.entries["torsion_bar_torque_nm"].offset == offsets["torsion_bar_torque_nm"]
    # a second tare keeps the first file as a dated copy, and replaces it whole
    later = NOW + datetime.timedelta(hours=1)
    kept = write_calibration(out, cal, {"torsion_bar_torque_nm": 0.25}, "test", 30.0, later)
    assert kept.name == "calibration-20261217T100000Z.toml"      # when it was replaced
    assert read_calibration(kept, setup.measurements).entries[
        "torsion_bar_torque_nm"].offset == offsets["torsion_bar_torque_nm"]
    assert read_calibration(out, setup.measurements).entries[
        "torsion_bar_torque_nm"].offset == 0.25


@pytest.mark.parametrize("samples, needle", [
    ({"torsion_bar_torque_nm": [0.0, 0.1] * 20}, "noisy at rest"),
    # a jolt: the standard deviation within the bound, the swing not
    ({"torsion_bar_torque_nm": [0.0] * 999 + [0.2]}, "moved during the tare"),
    ({"rack_position_m": [0.0] * 20, "supply_pressure_pa": [1.0] * 20}, "no tare bound"),
    ({"torsion_bar_torque_nm": [0.0] * 5}, "at least 10"),
])
def test_tare_refuses_a_moving_noisy_or_unbounded_signal(samples, needle):
    bounds = make_setup().bench.calibration.tare_max_std
    with pytest.raises(RigInputError, match=needle):
        tare_offsets(samples, bounds)


def test_a_stale_calibration_is_refused_unless_allowed(tmp_path):
    setup = make_setup()
    out = tmp_path / "calibration.toml"
    write_calibration(out, Calibration(), {"torsion_bar_torque_nm": 0.1}, "test", 30.0, NOW)
    later = NOW + datetime.timedelta(days=31)
    with pytest.raises(RigInputError, match="calibration expired on 2027-01-16"):
        calibration_for(setup, out, now=later)
    cal = calibration_for(setup, out, allow_stale=True, now=later)
    assert cal.stale_allowed and cal.record()["stale_allowed"] is True
    assert not calibration_for(setup, out, now=NOW + datetime.timedelta(days=29)).stale_allowed


@pytest.mark.parametrize("text, needle", [
    ("[signal.no_such]\noffset = 0.0\ngain = 1.0\nmade_utc = 2026-12-17T09:00:00Z\n"
     "made_by = \"x\"\nvalid_days = 1\n", "not one of the article's measurements"),
    ("[signal.torsion_bar_torque_nm]\noffset = nan\ngain = 1.0\n"
     "made_utc = 2026-12-17T09:00:00Z\nmade_by = \"x\"\nvalid_days = 1\n", "offset"),
    ("[signal.torsion_bar_torque_nm]\noffset = 0.0\ngain = 0.0\n"
     "made_utc = 2026-12-17T09:00:00Z\nmade_by = \"x\"\nvalid_days = 1\n", "gain"),
    ("[signal.torsion_bar_torque_nm]\noffset = 0.0\ngain = 1.0\n"
     "made_utc = 2026-12-17T09:00:00\nmade_by = \"x\"\nvalid_days = 1\n", "UTC"),
    ("not toml [", "not TOML"),
])
def test_a_bad_calibration_file_is_refused_in_one_line(tmp_path, text, needle):
    path = tmp_path / "calibration.toml"
    path.write_text(text)
    with pytest.raises(RigInputError, match=needle):
        read_calibration(path, make_setup().measurements)


@pytest.mark.real_clock
def test_rig_calibrate_tare_on_the_simulated_plant_writes_the_file(tmp_path):
    out = tmp_path / "cal.toml"
    r = subprocess.run(RIG + ["calibrate", "tare", "torsion_bar_torque_nm", "--sim-plant",
                              "--seconds", "0.3", "--calibration", str(out), "--log-dir",
                              str(tmp_path), "--by", "A. Operator", "--set",
                              "plant.sensor_offsets.torsion_bar_torque_nm=-0.2"],
                       capture_output=True, text=True, cwd=ROOT, timeout=120)
    assert r.returncode == 0, r.stderr
    cal = read_calibration(out, make_setup().measurements)
    e = cal.entries["torsion_bar_torque_nm"]
    # the column's friction holds a residual twist of about 0.015 Nm (see the lockstep
    # test, which takes it off against the plant's truth)
    assert e.offset == pytest.approx(-0.2, abs=0.03) and e.made_by == "A. Operator"
    assert f"wrote {out}" in r.stdout


def test_a_bench_log_s_times_are_unix_time_with_the_loop_s_in_each_publish_time(tmp_path):
    """On the bench the log's times are Unix ns (two stations' logs line up, Foxglove
    shows the date): the loop's clock plus one offset for the run, so they never step; each
    message's publish time keeps the loop's own (what the daemon's replies speak). The
    exports keep the real date, and the archive's UTC column is the log time itself."""
    import time

    import can as pycan
    from mcap.reader import make_reader

    from rig.logs.export import date_offset_ns, export
    before = time.time_ns()
    _, log, replies = bench(tmp_path, duration=0.3, at=[(0.1, "status")])
    after = time.time_ns()
    off = log.loop_offset_ns
    assert before <= log.start_ns <= after          # logged at the run's start, in Unix time
    path = next(tmp_path.glob("operator-*.mcap"))
    with open(path, "rb") as fh:
        pairs = [(m.log_time, m.publish_time) for _, _, m in make_reader(fh).iter_messages()]
    assert pairs and all(lt - pt == off for lt, pt in pairs)
    assert min(pt for _, pt in pairs) < 1e9 * 10       # the lockstep clock's seconds
    # the status at 0.1 s names the loop's time: a sensors message was published then
    t_s = replies[0.1]["t_s"]
    sensors_pub = {pt for lt, pt in pairs}
    assert round(t_s * 1e9) in sensors_pub
    # a log time is its own date: the offset from log time to Unix time is what start_utc's
    # microseconds (below 1000 ns) and log_time_at_start_s as a double (its last bit at
    # 1.8e9 s: 238 ns, so 119 ns rounded) can say of the one instant they were taken
    assert abs(date_offset_ns(log)) <= 1000 + 119
    out = tmp_path / "dated.asc"
    export(path, out)
    first = next(iter(pycan.ASCReader(str(out), relative_timestamp=False))).timestamp
    assert abs(first - log.start_ns * 1e-9) < 0.002
    pq = pytest.importorskip("pyarrow.parquet")
    export(path, tmp_path / "run.parquet")
    table = pq.read_table(tmp_path / "run.parquet" / "sensors.parquet")
    utc = table.column("log_time_utc").cast("int64").to_pylist()
    ns = table.column("log_time_ns").to_pylist()
    assert all(u - n == date_offset_ns(log) for u, n in zip(utc, ns))
