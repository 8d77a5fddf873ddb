"""The daemon as a process: signals, a killed run's log, bad input; and daemon and plant
node as two processes over udp_multicast inside a network namespace of our own."""
import json
import os
import re
import shlex
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from rig.logs.reader import read_log
from tests.conftest import ROOT

RIG = str(Path(sys.executable).with_name("rig"))
pytestmark = pytest.mark.real_clock         # daemons on a real clock: run alone (Makefile)
# this machine stalls for milliseconds: on a real clock the timeouts are relaxed (the lockstep
# tests hold them to the bench values)
RELAXED = ["--set", "limits.sensor_timeout_s=0.5", "--set", "limits.watchdog_s=1.0",
           "--set", "bench_io.timeout_s=0.5",
           # and no real-time set-up: a SCHED_FIFO loop on one of this shared machine's two
           # CPUs, beside the rest of the suite, stalled for a second (the stall fault);
           # the set-up is measured by benchmarks/rt_floor.py, and its placement of the
           # helpers tested in tests/test_realtime.py
           "--set", "realtime.priority=0", "--set", "realtime.cpu=-1",
           "--set", "realtime.lock_memory=false", "--set", "realtime.spin_us=0"]


def start_daemon(tmp_path, *extra):
    return subprocess.Popen([RIG, "run", "--sim-plant", "--log-dir", str(tmp_path), *RELAXED,
                             *extra], cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, start_new_session=True)


def await_log_progress(tmp_path, min_bytes, proc, timeout_s=60):
    """Wait (bounded, polling the file, no fixed sleep) until the daemon's log has grown."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline and proc.poll() is None:
        logs = list(tmp_path.glob("rig-*.mcap"))
        if logs and logs[0].stat().st_size >= min_bytes:
            return logs[0]
        os.sched_yield()
    raise AssertionError("the daemon's log did not grow: " + (proc.stderr.read() if proc.poll()
                                                              is not None else ""))


def test_sigterm_sends_safe_commands_finishes_the_log_and_exits_0(tmp_path):
    proc = start_daemon(tmp_path)
    path = await_log_progress(tmp_path, 200_000, proc)
    proc.send_signal(signal.SIGTERM)
    out, err = proc.communicate(timeout=30)
    assert proc.returncode == 0, err
    assert "final state safe" in out and "cycles" in out
    log = read_log(path)
    assert log.finished
    states = [e["detail"] for e in log.topic("/rig/events").payloads if e["kind"] == "state"]
    assert states[-1] == "safe: shutdown"
    last = log.topic("/rig/commands").payloads[-1]
    assert (last["right_meter_in_valve_frac"], last["right_meter_out_valve_frac"],
            last["load_valve_frac"]) == (0.0, 1.0, 0.0)


@pytest.mark.parametrize("who", ["daemon", "daemon_and_writer"])
def test_a_killed_run_leaves_a_readable_gap_free_log(tmp_path, who):
    """SIGKILL the daemon (its writer sees the pipe close and finishes the file) or the
    whole process group (a power cut: the writer too). Either way the log reads, and what
    it holds is every cycle from the first, with no hole: each cycle counter once, in order.
    How much a kill loses in time is a figure of benchmarks/kill_loss.py, not a test: it
    depends on how the machine schedules the writer."""
    proc = start_daemon(tmp_path)
    path = await_log_progress(tmp_path, 400_000, proc)
    if who == "daemon":
        proc.send_signal(signal.SIGKILL)            # the writer child finishes the file
    else:
        os.killpg(proc.pid, signal.SIGKILL)         # power-cut: writer killed too
    proc.wait(timeout=30)
    deadline = time.monotonic() + 30                # await the orphaned writer's exit
    while who == "daemon" and time.monotonic() < deadline:
        if not any(p for p in _children_writing(path)):
            break
        os.sched_yield()
    log = read_log(path)
    cycles = [p["cycle"] for p in log.topic("/rig/loop_timing").payloads]
    assert len(cycles) > 100
    assert cycles == list(range(cycles[0], cycles[0] + len(cycles)))
    assert log.finished == (who == "daemon")


def _children_writing(path):
    """PIDs of processes that still have the log open for writing."""
    pids = []
    for pid in os.listdir("/proc"):
        if not pid.isdigit():
            continue
        try:
            for fd in os.listdir(f"/proc/{pid}/fd"):
                if os.path.realpath(f"/proc/{pid}/fd/{fd}") == str(path.resolve()):
                    pids.append(int(pid))
        except OSError:
            continue
    return pids


@pytest.mark.parametrize("argv,needle", [
    (["run", "--interface", "nosuchbus", "--duration", "1"], "can.interface 'nosuchbus'"),
    (["plant", "--interface", "nosuchbus", "--duration", "1"], "can.interface 'nosuchbus'"),
    (["run", "--interface", "socketcan", "--channel", "can9", "--duration", "1"],
     "cannot open CAN socketcan channel 'can9'"),
    (["plant", "--interface", "socketcan", "--channel", "vcan7", "--duration", "1"],
     "cannot open CAN socketcan channel 'vcan7'"),
    (["run", "--config", "config/nope.toml"], "file not found"),
    (["run", "--set", "loop.rate_hz=-5"], "loop.rate_hz"),
])
def test_bad_input_to_run_and_plant(argv, needle, tmp_path):
    r = subprocess.run([RIG, *argv, "--log-dir", str(tmp_path)] if argv[0] == "run"
                       else [RIG, *argv], cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert r.returncode == 2, r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in r.stderr and needle in lines[0], r.stderr


def _netns_available():
    if shutil.which("unshare") is None or shutil.which("ip") is None:
        return "unshare or ip not installed"
    r = subprocess.run(["unshare", "-n", "sh", "-c",
                        "ip link set lo up && ip route add 224.0.0.0/4 dev lo"],
                       capture_output=True, text=True)
    return None if r.returncode == 0 else f"cannot make a network namespace: {r.stderr.strip()}"


def test_daemon_and_plant_as_two_processes_over_udp_multicast(tmp_path):
    """Both processes inside one network namespace with loopback alone, so the multicast
    frames never leave this machine. 10 s at 1 kHz (RIG_TWO_PROCESS_S), closed-centre."""
    why = _netns_available()
    if why:
        pytest.skip(why)
    # 10 s at 1 kHz by default (the suite's budget); RIG_TWO_PROCESS_S=600 for a long one
    run_s = float(os.environ.get("RIG_TWO_PROCESS_S", "10"))
    common = ["--interface", "udp_multicast", "--channel", "239.74.163.2", *RELAXED]
    script = (
        "set -e; ip link set lo up; ip route add 224.0.0.0/4 dev lo; "
        f"{RIG} plant {' '.join(common)} --duration {run_s + 5} > {tmp_path}/plant.txt 2>&1 & "
        f"{RIG} run {' '.join(common)} --set operator.auto_enable=true --enable "
        f"--duration {run_s} --log-dir {tmp_path} "
        f"> {tmp_path}/run.txt 2>&1; wait")
    r = subprocess.run(["unshare", "-n", "bash", "-c", script], cwd=ROOT, capture_output=True,
                       text=True, timeout=run_s + 120)
    run_out = (tmp_path / "run.txt").read_text()
    plant_out = (tmp_path / "plant.txt").read_text()
    assert r.returncode == 0, run_out + plant_out + r.stderr
    log_path = next(tmp_path.glob("rig-*.mcap"))
    insp = subprocess.run([RIG, "inspect", str(log_path), "--json"], capture_output=True,
                          text=True, cwd=ROOT)
    assert insp.returncode == 0, insp.stderr
    s = json.loads(insp.stdout)
    assert s["finished"]
    # every cycle the daemon ran is in the log (whatever this machine's speed)
    m = re.search(r"rig run: (\d+) cycles, (\d+) overruns", run_out)
    assert m, run_out
    cycles, overruns = int(m[1]), int(m[2])
    counts = {t["topic"]: t["count"] for t in s["topics"]}
    assert counts["/rig/loop_timing"] == cycles + 3      # and the 3 safe cycles at the end
    # every deadline counted (run or skipped) lies within the span the log covers (which
    # also holds the set-up before the loop's start and the stop after it)
    assert cycles + overruns <= s["duration_s"] * 1000 + 2
    # the sensor frames of every id came through, and the rig ran on them
    assert set(s["rx_frames_by_id"]) >= {"0x110", "0x111", "0x112"}, s["rx_frames_by_id"]
    states = [tr["detail"] for tr in s["state_transitions"]]
    assert "running" in states
    (tmp_path / "summary.json").write_text(json.dumps(s))


# a byte every 0.3 s for 3 s, never a newline (the control socket's old server read one
# connection at a time: this client held it, and a request behind it ran 10 s late)
STALLED_CLIENT = ("import socket, time\n"
                  "s = socket.socket(socket.AF_UNIX)\n"
                  "s.connect('{sock}')\n"
                  "try:\n"
                  "    for _ in range(10):\n"
                  "        s.send(b'x'); time.sleep(0.3)\n"
                  "except OSError:\n"
                  "    pass\n")


def test_operator_enables_over_the_socket_and_the_plant_estop_makes_the_run_exit_3(tmp_path):
    """Daemon and plant as two processes over udp_multicast in a network namespace of our
    own: the daemon arms and waits; `rig ctl enable` (over the Unix socket in its log
    folder) starts it driving; the plant's safety controller opens the E-stop chain 4 s
    after its start; the daemon goes safe, stays safe, and exits 3 naming the fault."""
    why = _netns_available()
    if why:
        pytest.skip(why)
    common = f"--interface udp_multicast --channel 239.74.163.3 {' '.join(RELAXED)}"
    estop = ROOT / "config" / "closed_centre_ehps" / "scenarios" / "estop_during_sine.toml"
    d = tmp_path
    script = (
        "set -e; ip link set lo up; ip route add 224.0.0.0/4 dev lo; "
        f"{RIG} plant {common} --scenario {estop} --duration 12 > {d}/plant.txt 2>&1 & "
        f"{RIG} run {common} --duration 7 --log-dir {d} > {d}/run.txt 2> {d}/run.err & "
        "RUN=$!; "
        # wait (bounded) until the daemon answers armed, then enable it
        f"for i in $(seq 200); do {RIG} ctl status --dir {d} > {d}/status.txt 2>&1 && "
        f"grep -q 'state armed' {d}/status.txt && break; sleep 0.05; done; "
        # a client that holds a connection open, a byte at a time, while the operator
        # enables: the enable is answered all the same
        f"{sys.executable} -c {shlex.quote(STALLED_CLIENT.format(sock=d / 'rig.sock'))} & "
        f"{RIG} ctl enable --dir {d} > {d}/enable.txt 2>&1; "
        "set +e; wait $RUN; echo $? > " f"{d}/run.rc; wait")
    r = subprocess.run(["unshare", "-n", "bash", "-c", script], cwd=ROOT, capture_output=True,
                       text=True, timeout=120)
    run_out = (d / "run.txt").read_text()
    diag = run_out + (d / "run.err").read_text() + (d / "plant.txt").read_text() + r.stderr
    assert (d / "enable.txt").read_text().startswith("enable: done; state running"), diag
    assert (d / "run.rc").read_text().strip() == "3", diag
    assert run_out.strip().splitlines()[-1] == "rig run: ended safe on a fault: estop", diag
    log = read_log(next(d.glob("rig-*.mcap")))
    ev = [(t * 1e-9, e["detail"]) for t, e in zip(log.topic("/rig/events").times_ns,
                                                    log.topic("/rig/events").payloads)
          if e["kind"] == "state"]
    details = [x for _, x in ev]
    # the request names who made it: the socket's peer (rig ctl, run as root here)
    assert details[0] == "armed: all sensor frames received" and details[2] == "safe: estop"
    assert re.fullmatch(r"running: enabled by root \(uid 0, pid \d+\)", details[1]), details
    t_safe = ev[2][0]
    # from the E-stop on, every command the daemon sent is the safe one
    safe = tuple(make_safe())
    c = log.topic("/rig/commands")
    after = [tuple(p[k] for k in SAFE_KEYS) for t, p in zip(c.times_ns, c.payloads)
             if t * 1e-9 >= t_safe]
    assert after and all(a == safe for a in after)


SAFE_KEYS = ("right_meter_in_valve_frac", "right_meter_out_valve_frac",
             "left_meter_in_valve_frac", "left_meter_out_valve_frac", "load_valve_frac")


def make_safe():
    from tests.conftest import make_setup
    return make_setup().safe_commands


# --- stopping the way systemd and terminals do: signals to the whole process group --------
def _catches_stop_signals(pid):
    """True once the process has installed handlers for SIGINT and SIGTERM (SigCgt)."""
    try:
        text = Path(f"/proc/{pid}/status").read_text()
    except OSError:
        return False
    caught = int(next(ln.split()[1] for ln in text.splitlines() if ln.startswith("SigCgt")), 16)
    return all(caught & (1 << (s - 1)) for s in (signal.SIGINT, signal.SIGTERM))


def await_handlers(proc, timeout_s=60):
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline and proc.poll() is None:
        if _catches_stop_signals(proc.pid):
            return
        os.sched_yield()
    raise AssertionError("the daemon never installed its signal handlers")


def assert_clean_stop(proc, tmp_path):
    out, err = proc.communicate(timeout=60)
    assert proc.returncode == 0, err
    assert "Traceback" not in err and "rig run:" in out and "final state safe" in out, (out, err)
    path, = tmp_path.glob("rig-*.mcap")
    log = read_log(path)
    assert log.finished, log.stop_reason
    events = log.topic("/rig/events").payloads
    states = [e["detail"] for e in events if e["kind"] == "state"]
    assert states[-1] == "safe: shutdown"
    assert events[-1]["kind"] == "summary" and "cycles" in events[-1]["detail"]
    return log


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
def test_group_signal_during_start_up_finishes_an_empty_run_cleanly(tmp_path, sig):
    proc = start_daemon(tmp_path)
    await_handlers(proc)              # the very first thing `rig run` does
    os.killpg(proc.pid, sig)          # configs, imports, bus and log still to come
    out = assert_clean_stop(proc, tmp_path)
    assert out.topic("/rig/events").payloads[-1]["detail"].count("nan") == 0


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
def test_group_signal_mid_run_reaches_the_writer_too_and_the_log_is_finished(tmp_path, sig):
    proc = start_daemon(tmp_path)
    await_log_progress(tmp_path, 200_000, proc)
    os.killpg(proc.pid, sig)          # as systemctl stop (control group) or Ctrl-C does
    log = assert_clean_stop(proc, tmp_path)
    assert log.topic("/rig/sensors").count > 100


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
def test_signals_again_during_shutdown_do_not_abort_it(tmp_path, sig):
    proc = start_daemon(tmp_path)
    await_log_progress(tmp_path, 200_000, proc)
    os.killpg(proc.pid, sig)
    os.killpg(proc.pid, sig)          # an impatient second Ctrl-C, at once
    sent = 2
    while proc.poll() is None and sent < 200:   # and more, for as long as it is stopping
        try:
            os.killpg(proc.pid, sig)
        except ProcessLookupError:
            break
        sent += 1
        os.sched_yield()
    assert_clean_stop(proc, tmp_path)


def test_two_plants_on_one_bus_keep_the_daemon_from_enabling(tmp_path):
    """Two `rig plant` processes sending the same ids, and `rig run` against them, over
    udp_multicast in a network namespace of our own: the daemon goes safe on
    duplicate_sender (at once, or after the cycles before the second plant's frames
    came); `rig ctl enable` is refused; the run ends safe on that fault (exit 3) and never
    ran."""
    why = _netns_available()
    if why:
        pytest.skip(why)
    common = f"--interface udp_multicast --channel 239.74.163.5 {' '.join(RELAXED)}"
    d = tmp_path
    script = (
        "set -e; ip link set lo up; ip route add 224.0.0.0/4 dev lo; "
        f"{RIG} plant {common} --duration 10 > {d}/plant1.txt 2>&1 & "
        f"{RIG} plant {common} --duration 10 > {d}/plant2.txt 2>&1 & "
        f"{RIG} run {common} --duration 4 --log-dir {d} > {d}/run.txt 2>&1 & "
        "RUN=$!; "
        # wait (bounded) until the daemon says why it is safe, then ask to enable it
        f"for i in $(seq 200); do {RIG} ctl status --dir {d} > {d}/status.txt 2>&1 && "
        f"grep -q 'duplicate_sender' {d}/status.txt && break; sleep 0.05; done; "
        f"{RIG} ctl enable --dir {d} > {d}/enable.txt 2>&1 || true; "
        "set +e; wait $RUN; echo $? > " f"{d}/run.rc; kill %1 %2 2>/dev/null; wait")
    r = subprocess.run(["unshare", "-n", "bash", "-c", script], cwd=ROOT, capture_output=True,
                       text=True, timeout=120)
    diag = "".join((d / f).read_text() for f in ("run.txt", "status.txt", "plant1.txt")
                   if (d / f).exists()) + r.stderr
    assert "duplicate_sender id=0x" in (d / "status.txt").read_text(), diag
    assert (d / "enable.txt").read_text().startswith("enable: refused: not armed (state "
                                                     "safe)"), diag
    assert (d / "run.rc").read_text().strip() == "3", diag
    log = read_log(next(d.glob("rig-*.mcap")))
    states = [e["detail"] for e in log.topic("/rig/events").payloads if e["kind"] == "state"]
    # (it may arm for the cycles before the second plant's frames come: then it goes
    # safe on them, before anyone could enable it)
    safe = [s for s in states if s.startswith("safe: ")]
    assert safe and safe[0].startswith("safe: duplicate_sender id=0x"), states
    assert not any(s.startswith("running") for s in states), states


def test_the_vehicle_s_rack_force_on_the_two_process_bench(tmp_path):
    """The 80 km/h step steer with `rig run` against `rig plant` over udp_multicast in a
    namespace of its own: the daemon's controller applies the vehicle-tyre model to the
    rack positions the plant process sends (its force reference is the model's aligning
    moment over the steering arm, cycle by cycle), the vehicle reaches the scenario's
    steady turn, and the load cylinder in the other process carries the force."""
    why = _netns_available()
    if why:
        pytest.skip(why)
    scenario = "closed_centre_ehps/step_steer_80kmh"
    common = ["--interface", "udp_multicast", "--channel", "239.74.163.5", *RELAXED,
              "--scenario", scenario]
    script = (
        "set -e; ip link set lo up; ip route add 224.0.0.0/4 dev lo; "
        f"{RIG} plant {' '.join(common)} --duration 12 > {tmp_path}/plant.txt 2>&1 & "
        # the scenario's instruction confirmed at once (Enter), as the operator would
        f"echo | {RIG} run {' '.join(common)} --set operator.auto_enable=true --enable "
        f"--log-dir {tmp_path} > {tmp_path}/run.txt 2>&1; wait")
    r = subprocess.run(["unshare", "-n", "bash", "-c", script], cwd=ROOT, capture_output=True,
                       text=True, timeout=180)
    run_out = (tmp_path / "run.txt").read_text()
    assert r.returncode == 0, run_out + (tmp_path / "plant.txt").read_text() + r.stderr
    from rig.logs.reader import read_log
    log = read_log(next(tmp_path.glob("rig-*.mcap")))
    ctrl = log.channels["/rig/controller"].payloads
    sens = log.channels["/rig/sensors"].payloads
    from tests.conftest import CONFIG, make_setup
    arm = make_setup(CONFIG / "scenarios/step_steer_80kmh.toml").plant.vehicle.steering_arm_m
    f_ref = [p["load_force_reference_n"] for p in ctrl]
    aligning = [p["aligning_moment_nm"] for p in ctrl]
    assert all(f == pytest.approx(-m / arm, rel=1e-12, abs=1e-9) for f, m in zip(f_ref, aligning))
    running = [i for i, p in enumerate(log.channels["/rig/commands"].payloads)
               if p["rig_state"] == 2]
    assert running, run_out
    ay = [ctrl[i]["vehicle_lateral_acceleration_m_s2"] for i in running]
    assert max(ay) > 3.0                             # the step's steady turn, about 3.9
    peak = min(f_ref)
    assert peak < -1000.0
    # the load cylinder, in the plant process, pushes back as the model says
    force = [sens[i]["load_cylinder_force_n"] for i in running]
    assert min(force) < 0.5 * peak
