"""The control path a lab can trust: any number of clients (a stalled one costs the others
nothing), a time to live on every request (one whose client gave up is never executed),
who asked named in every reply and event (SO_PEERCRED), `[operator] group` deciding who
may enable, and a client that refuses a socket that may not be the daemon's.

Requests go through the real socket server (rig.bench.control_socket.ControlServer) and client
(send_request, `rig ctl`); the loop's end is the real ControlLoop in lockstep (the bench
helper of test_operator) or a pump thread that serves requests as the loop does."""
import os
import re
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from rig.bench.control_client import send_request
from rig.bench.control_socket import SOCKET_NAME, ControlServer
from rig.bench.requests import OperatorRequests, Peer, may_command
from rig.errors import RigInputError
from tests.test_operator import bench, states

NOBODY = 65534
RIG = str(Path(sys.executable).with_name("rig"))


class Pump:
    """Serves the queue as the daemon's loop does between cycles, with a loop that answers
    as ControlLoop.operator_request does and keeps what it was asked and the events."""

    def __init__(self, requests, serve=True):
        self.requests = requests
        self.asked, self.events = [], []
        self.logged = threading.Event()          # set at the first event
        self.serving = threading.Event()
        if serve:
            self.serving.set()
        self.done = threading.Event()
        self.thread = threading.Thread(target=self._run)
        self.thread.start()

    def operator_request(self, word, now_s, by="operator"):
        self.asked.append((word, by))
        return {"ok": True, "request": word, "state": "running" if word == "enable"
                else "armed"}

    def event(self, t_ns, kind, detail):
        self.events.append((kind, detail))
        self.logged.set()

    def _run(self):
        while not self.done.is_set():
            if self.serving.is_set():
                self.requests.serve(self, 0.0)
            self.done.wait(0.001)

    def stop(self):
        self.done.set()
        self.thread.join()


@pytest.fixture
def server(tmp_path):
    requests = OperatorRequests()
    srv = ControlServer(tmp_path, requests)
    pump = Pump(requests)
    yield srv, pump
    pump.stop()
    srv.close()


def trickle(path, stop):
    """A client that connects and sends a byte every 50 ms, never a newline."""
    s = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    s.connect(str(path))
    try:
        while not stop.is_set():
            s.send(b"x")
            stop.wait(0.05)
    except OSError:
        pass
    finally:
        s.close()


def test_a_stalled_client_costs_another_client_nothing(server):
    srv, pump = server
    stop = threading.Event()
    stalled = [threading.Thread(target=trickle, args=(srv.path, stop)) for _ in range(3)]
    for t in stalled:
        t.start()
    silent = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    silent.connect(str(srv.path))                # connected, says nothing
    try:
        reply = send_request(srv.path, "enable", ttl_s=1.0)
        assert reply["ok"] and reply["state"] == "running"
        assert pump.asked == [("enable", f"root (uid 0, pid {os.getpid()})")]
    finally:
        stop.set()
        for t in stalled:
            t.join()
        silent.close()


def test_a_client_that_trickles_is_cut_at_the_read_deadline(server):
    """One second for the whole line, however the bytes come: then one JSON line says so."""
    srv, _ = server
    s = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    s.connect(str(srv.path))
    s.settimeout(5.0)
    try:
        s.send(b"ena")                       # a part of a line, and then nothing
        line = s.makefile().readline()
    finally:
        s.close()
    assert "no request line within 1 s" in line


def test_a_request_the_loop_does_not_serve_in_time_is_answered_and_never_executed(tmp_path):
    """The loop stalls (the pump holds its requests) past the request's time to live: the
    client hears 'not executed' before it gives up, and when the loop serves its queue
    again the request changes nothing; the event log says it was not executed."""
    requests = OperatorRequests()
    srv = ControlServer(tmp_path, requests)
    pump = Pump(requests, serve=False)
    try:
        reply = send_request(srv.path, "enable", ttl_s=0.2)
        assert reply["ok"] is False and reply["not_executed"] is True
        # the ttl the daemon keeps is what is left of the client's when it reads the request
        # (less the time in transit: 0.199 s on a loaded machine)
        left = re.search(r"time to live \(([0-9.]+) s\)", reply["error"])
        assert left and 0.1 < float(left.group(1)) <= 0.2 and reply["id"], reply["error"]
        pump.serving.set()                       # the loop comes back
        assert pump.logged.wait(5.0)
        assert pump.asked == []                  # never executed
        assert len(pump.events) == 1 and pump.events[0][0] == "operator"
        assert "enable by root" in pump.events[0][1] and "not executed" in pump.events[0][1]
    finally:
        pump.stop()
        srv.close()


def test_in_lockstep_an_expired_request_changes_no_state(tmp_path):
    """The real loop in lockstep, the requests' clock injected: an enable whose time to live
    ran out before the loop served it is logged not executed and the rig stays armed; the
    same request in time enables it."""
    now = [0.0]
    made = {}

    def late_enable(t):
        if abs(t - 0.1) < 1e-9:
            made["late"] = requests.submit("enable", "alice (uid 1000, pid 7)", "a-1", 0.5)
            now[0] += 5.0                        # the loop stalls 5 s before it serves
        if abs(t - 0.3) < 1e-9:
            made["timely"] = requests.submit("enable", "alice (uid 1000, pid 7)", "a-2", 0.5)

    requests = OperatorRequests(clock=lambda: now[0])
    _, log, _ = bench(tmp_path, duration=0.5, hooks=[late_enable], requests=requests)
    assert made["late"].reply["not_executed"] is True
    assert made["timely"].reply["ok"] and made["timely"].reply["id"] == "a-2"
    details = [d for _, d in states(log)]
    assert details[:2] == ["armed: all sensor frames received",
                           "running: enabled by alice (uid 1000, pid 7)"]
    ops = [e["detail"] for e in log.topic("/rig/events").payloads if e["kind"] == "operator"]
    assert ops[0] == ("enable by alice (uid 1000, pid 7): not executed (its time to live, "
                      "0.5 s, ran out before the loop served it)")
    assert ops[1] == "enable by alice (uid 1000, pid 7): done"
    running = [t for t, d in states(log) if d.startswith("running")]
    assert running[0] == pytest.approx(0.3, abs=0.002)     # the timely one, not the late


def _as_nobody(path, word, gid=0):
    """In a forked child that drops to uid nobody (keeping group gid, so that it may open
    the 0660 socket): send `word`; returns the reply the child saw, or its error."""
    r, w = os.pipe()
    pid = os.fork()
    if pid == 0:                                 # the child: never returns
        try:
            os.close(r)
            os.setgroups([])
            os.setgid(gid)
            os.setuid(NOBODY)
            try:
                reply = repr(send_request(path, word, ttl_s=1.0))
            except Exception as exc:             # what the child saw, whatever it was
                reply = f"error: {type(exc).__name__}: {exc}"
            os.write(w, reply.encode())
        finally:
            os._exit(0)
    os.close(w)
    with os.fdopen(r) as fh:
        out = fh.read()
    os.waitpid(pid, 0)
    return out


@pytest.mark.skipif(os.getuid() != 0, reason="dropping to another uid needs root")
def test_a_uid_outside_the_operator_group_may_ask_status_and_disable_but_not_enable():
    """[operator] group = "daemon" (a group nobody is not in): the child's enable and reset
    are refused naming it, its status and disable go through, each naming the child."""
    import shutil
    import tempfile
    folder = Path(tempfile.mkdtemp(prefix="rig-ctl-"))      # under /tmp: the child can
    os.chmod(folder, 0o750)                                 # reach it through group root
    requests = OperatorRequests()
    srv = ControlServer(folder, requests, group="daemon")
    pump = Pump(requests)
    try:
        for word in ("enable", "reset"):
            reply = _as_nobody(srv.path, word)
            assert f"nobody may not {word} the rig" in reply and "group daemon" in reply
        assert "'ok': True" in _as_nobody(srv.path, "status")
        assert "'ok': True" in _as_nobody(srv.path, "disable")
        assert [w for w, _ in pump.asked] == ["status", "disable"]
        assert all(by.startswith("nobody (uid 65534, pid ") for _, by in pump.asked)
        # the refusals are the loop's events too: who asked what, and why not
        refusals = [d for k, d in pump.events if "refused" in d]
        assert [d.split(" by ")[0] for d in refusals] == ["enable", "reset"]
        assert all("nobody may not" in d for d in refusals)
        assert send_request(srv.path, "enable", ttl_s=1.0)["ok"]         # root may
    finally:
        pump.stop()
        srv.close()
        shutil.rmtree(folder)


def test_who_may_command_by_the_group_database():
    import grp
    daemon = grp.getgrnam("daemon")
    nobody = Peer(1, NOBODY, 0)
    assert may_command(nobody, None)                       # no group named: anyone
    assert not may_command(nobody, "daemon")
    assert may_command(Peer(1, NOBODY, daemon.gr_gid), "daemon")    # its group
    assert may_command(Peer(1, 0, 0), "daemon")                     # root
    assert may_command(Peer(1, 1234, 1234), "daemon", daemon_uid=1234)   # the daemon's user


@pytest.mark.skipif(os.getuid() != 0, reason="giving a socket to another user needs root")
def test_the_client_refuses_a_socket_another_user_owns(tmp_path):
    requests = OperatorRequests()
    srv = ControlServer(tmp_path, requests)
    pump = Pump(requests)
    try:
        os.chown(srv.path, NOBODY, -1)
        with pytest.raises(RigInputError, match="owned by nobody, not root, you or the "
                                                "daemon's user"):
            send_request(srv.path, "disable")
        assert send_request(srv.path, "status", daemon_user="nobody")["ok"]
        assert pump.asked == [("status", f"root (uid 0, pid {os.getpid()})")]
    finally:
        pump.stop()
        srv.close()


def test_a_folder_everyone_may_write_is_refused_by_daemon_and_client(tmp_path, capsys):
    from tests.adversarial import refused
    open_dir = tmp_path / "open"
    open_dir.mkdir()
    os.chmod(open_dir, 0o777)
    with pytest.raises(RigInputError, match="folder is writable by everyone"):
        ControlServer(open_dir, OperatorRequests())
    # rig run refuses it before it makes its log
    refused(capsys, ["run", "--sim-plant", "--duration", "0.1", "--log-dir", open_dir],
            "writable by everyone", source=str(open_dir))
    assert list(open_dir.iterdir()) == []
    srv = ControlServer(tmp_path, OperatorRequests())
    try:
        os.chmod(tmp_path, 0o777)
        with pytest.raises(RigInputError, match="its folder is writable by everyone"):
            send_request(srv.path, "status")
    finally:
        os.chmod(tmp_path, 0o700)
        srv.close()


def test_rig_ctl_says_a_timeout_with_its_own_exit_status(tmp_path):
    """A socket that takes the request and never answers (a daemon wedged whole): rig ctl
    gives up after its ttl and 1.5 s more, exit 4, one line naming the request."""
    s = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    s.bind(str(tmp_path / SOCKET_NAME))
    os.chmod(tmp_path / SOCKET_NAME, 0o660)
    s.listen(1)
    held = []
    t = threading.Thread(target=lambda: held.append(s.accept()))
    t.start()
    try:
        r = subprocess.run([RIG, "ctl", "enable", "--dir", str(tmp_path), "--ttl", "0.1"],
                           capture_output=True, text=True, timeout=60)
    finally:
        t.join()
        for conn, _ in held:
            conn.close()
        s.close()
    assert r.returncode == 4, r
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "did not answer in 1.6 s" in lines[0], r.stderr
    assert "had 0.1 s to live: it may have been executed within them, never after" \
        in lines[0]


@pytest.mark.parametrize("line, needle", [
    (b'{"jsonrpc": "2.0", "method": "enable", "id": 1, "params": {"ttl_s": 60}}\n',
     "params.ttl_s is a number of seconds in [0.05, 10]"),
    (b'{"jsonrpc": "2.0", "method": "enable", "id": 1, "params": {"ttl_s": NaN}}\n',
     "params.ttl_s"),
    (b'{"jsonrpc": "2.0", "method": "enable", "id": [1]}\n', "id is a number or a string"),
    (b'{"jsonrpc": "1.0", "method": "enable"}\n', "a call is"),
    (b'{"jsonrpc": "2.0", "method": "launch", "id": 3}\n', "unknown request"),
    (b"en able\n", "one word or one JSON-RPC call"),
    (b"x" * 600 + b"\n", "at most 512 bytes"),
])
def test_a_malformed_call_is_answered_in_one_line_and_queues_nothing(server, line, needle):
    srv, pump = server
    s = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    s.connect(str(srv.path))
    s.settimeout(5.0)
    try:
        s.sendall(line)
        answer = s.makefile().readline()
    finally:
        s.close()
    assert needle in answer and '"ok": false' in answer.replace('":false', '": false')
    assert pump.asked == []


def test_status_shows_the_safety_inputs_faults_by_kind_and_an_estop_while_safe(tmp_path):
    """In lockstep: running, the door opens at 0.2 s (safe on the interlock), the E-stop
    opens at 0.3 s while the rig is safe already. Status at 0.35 s: the inputs as they are,
    the latched fault, the faults by kind, the cycle; the log has the E-stop's event,
    although it changed no state."""
    _, log, replies = bench(tmp_path, duration=0.4, auto_enable=True, at=[(0.1, "status"),
                                                                          (0.35, "status")],
                            **{"operator.auto_enable": True,
                               "scenario.bench.door_open_at_s": 0.2,
                               "scenario.bench.estop_at_s": 0.3})
    before, after = replies[0.1], replies[0.35]
    assert before["bench_io"] == {"estop": "closed", "enable": "closed",
                                  "door_closed": "closed"}
    assert before["state"] == "running" and before["faults_by_kind"] == {}
    assert after["bench_io"] == {"estop": "open", "enable": "closed", "door_closed": "open"}
    assert after["state"] == "safe" and after["safe_reason"] == "interlock_open door_closed"
    assert after["faults_by_kind"] == {"interlock_open": 1}
    assert after["cycles"] == pytest.approx(350, abs=1)
    ev = [(round((t - log.loop_offset_ns) * 1e-9, 3), e["kind"], e["detail"])
          for t, e in zip(log.topic("/rig/events").times_ns, log.topic("/rig/events").payloads)]
    assert (0.3, "bench_io", "E-stop opened while safe (interlock_open door_closed)") in ev
    # the E-stop changed no state: the last is the interlock's
    assert [d for _, d in states(log)][-2:] == ["running", "safe: interlock_open door_closed"]


def test_rig_run_names_the_unit_operator_and_station_and_says_a_stale_calibration(tmp_path):
    """`rig run --dut --operator --station` in the log's provenance; a stale calibration in
    force (--allow-stale-calibration) is one console line and one event of the log."""
    from rig.logs.reader import read_log
    cal = tmp_path / "calibration.toml"
    cal.write_text("[signal.torsion_bar_torque_nm]\noffset = 0.01\ngain = 1.0\n"
                   "made_utc = 2026-01-02T03:04:05Z\nmade_by = \"x\"\nvalid_days = 30\n")
    r = subprocess.run([RIG, "run", "--sim-plant", "--duration", "0.2", "--log-dir",
                        str(tmp_path / "logs"), "--dut", "SN-7", "--operator", "ana",
                        "--station", "hil-3", "--calibration", str(cal),
                        "--allow-stale-calibration"], capture_output=True, text=True,
                       timeout=120)
    assert r.returncode == 0, r.stderr
    lines = [ln for ln in r.stderr.splitlines() if "calibration" in ln]
    assert lines == ["rig run: warning: calibration stale: signal.torsion_bar_torque_nm "
                     "expired on 2026-02-01 03:04 UTC (in force by --allow-stale-calibration)"]
    log = read_log(next((tmp_path / "logs").glob("rig-*.mcap")))
    prov = log.metadata["rig.provenance"]
    assert (prov["dut"], prov["operator"], prov["station"]) == ("SN-7", "ana", "hil-3")
    ev = [e["detail"] for e in log.topic("/rig/events").payloads if e["kind"] == "calibration"]
    assert ev == ["stale: signal.torsion_bar_torque_nm expired on 2026-02-01 03:04 UTC (in "
                  "force by --allow-stale-calibration)"]
    bad = subprocess.run([RIG, "run", "--sim-plant", "--duration", "0.2", "--log-dir",
                          str(tmp_path / "logs2"), "--operator", "a\nb"], capture_output=True,
                         text=True, timeout=120)
    assert bad.returncode == 2 and bad.stderr.startswith("rig: --operator: ")
    assert not (tmp_path / "logs2").exists()


def test_every_event_has_its_utc_time_beside_its_log_time(tmp_path):
    """Each event's date is the run's wall-clock start plus its log time since (both in the
    log's metadata), computed here on its own; and it is left out of the comparisons of two
    runs, as a cycle's compute time is."""
    import datetime

    from rig.logs import channels as ch
    _, log, _ = bench(tmp_path, duration=0.3, at=[(0.1, "enable"), (0.2, "disable")])
    run = log.metadata["rig.run"]
    start = datetime.datetime.fromisoformat(run["start_utc"])
    t0 = float(run["log_time_at_start_s"])
    ev = log.topic("/rig/events")
    assert len(ev.payloads) >= 4
    for t_ns, e in zip(ev.times_ns, ev.payloads):
        want = start + datetime.timedelta(seconds=t_ns * 1e-9 - t0)
        got = datetime.datetime.fromisoformat(e["utc"])
        assert abs((got - want).total_seconds()) < 1e-6, (e, want)
    assert "utc" in ch.WALL_CLOCK_FIELDS["/rig/events"]


class SlowPump(Pump):
    """A loop that takes its requests in time but answers only once the test releases it
    (its thread busy: a stall)."""

    def __init__(self, requests):
        self.release = threading.Event()
        super().__init__(requests)

    def operator_request(self, word, now_s, by="operator"):
        reply = super().operator_request(word, now_s, by)    # done: asked is kept
        self.release.wait(30.0)
        return reply


def test_a_request_the_loop_took_but_answers_late_is_never_called_not_executed(tmp_path):
    """Taken within its ttl, answered only after the client's margin: the answer says the
    outcome is unknown, never "not executed" (it may well have been done)."""
    requests = OperatorRequests()
    srv = ControlServer(tmp_path, requests)
    pump = SlowPump(requests)
    try:
        reply = send_request(srv.path, "enable", ttl_s=0.2)
        assert reply["ok"] is False and "not_executed" not in reply
        assert "the outcome is unknown" in reply["error"]
        assert pump.asked == [("enable", f"root (uid 0, pid {os.getpid()})")]  # it was done
    finally:
        pump.release.set()
        pump.stop()
        srv.close()


def test_an_answer_that_trickles_is_a_timeout_at_the_client_s_deadline(tmp_path):
    """A socket that answers a byte every 0.2 s: rig ctl gives up at ttl + 1.5 s for the
    whole answer, exit 4, not after the answer's last byte."""
    s = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    s.bind(str(tmp_path / SOCKET_NAME))
    os.chmod(tmp_path / SOCKET_NAME, 0o660)
    s.listen(1)
    stop = threading.Event()

    def dribble():
        conn, _ = s.accept()
        with conn:
            while not stop.is_set():
                try:
                    conn.send(b" ")
                except OSError:
                    return
                stop.wait(0.2)
    t = threading.Thread(target=dribble)
    t.start()
    try:
        # (a client that waited per byte would run into this timeout: 64 kB at 5 a second)
        r = subprocess.run([RIG, "ctl", "status", "--dir", str(tmp_path), "--ttl", "0.1"],
                           capture_output=True, text=True, timeout=60)
    finally:
        stop.set()
        t.join()
        s.close()
    assert r.returncode == 4, r


@pytest.mark.skipif(os.getuid() != 0, reason="another user's connection needs root")
def test_one_user_s_silent_connections_block_nobody_else():
    """Six silent connections of one user fill that user's share: a seventh is turned away
    at once (an event says so), while another user's request goes through."""
    import shutil
    import tempfile

    from rig.bench.control_socket import PER_PEER
    folder = Path(tempfile.mkdtemp(prefix="rig-ctl-"))
    os.chmod(folder, 0o750)
    requests = OperatorRequests()
    srv = ControlServer(folder, requests)
    pump = Pump(requests)
    silent = [socket.socket(socket.AF_UNIX, socket.SOCK_STREAM) for _ in range(PER_PEER)]
    try:
        for c in silent:                     # (accepted and counted in their order, before
            c.connect(str(srv.path))         # the request below)
        reply = send_request(srv.path, "disable", ttl_s=1.0)
        assert reply["ok"] is False and reply["error"].startswith(
            f"busy: root has {PER_PEER} connections open already")
        assert "'ok': True" in _as_nobody(srv.path, "disable")       # another user's
        turned_away = [d for k, d in pump.events if "turned away" in d]
        assert turned_away and turned_away[0].startswith("connection by root (uid 0, pid ")
    finally:
        for c in silent:
            c.close()
        pump.stop()
        srv.close()
        shutil.rmtree(folder)


def test_a_request_read_after_its_client_s_deadline_is_never_served(server):
    """The call carries its client's deadline (the machine's monotonic clock): one the
    daemon reads only after it (a stopped daemon, resumed) is refused and logged, and the
    loop is never asked."""
    import json as _json
    srv, pump = server
    s = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    s.connect(str(srv.path))
    s.settimeout(5.0)
    call = {"jsonrpc": "2.0", "id": "late-1", "method": "enable",
            "params": {"ttl_s": 2.0, "until_monotonic_s": time.monotonic() - 0.5}}
    try:
        s.sendall(_json.dumps(call).encode() + b"\n")
        answer = _json.loads(s.makefile().readline())
    finally:
        s.close()
    assert answer["not_executed"] is True and answer["id"] == "late-1"
    assert pump.logged.wait(5.0)
    assert pump.asked == []
    assert pump.events[0][1].startswith("enable by root (uid 0, pid ")
    assert "after its client's time to live ran out" in pump.events[0][1]


@pytest.mark.real_clock
def test_a_stopped_daemon_resumed_never_acts_on_a_request_its_client_gave_up(tmp_path):
    """Two processes: `rig run --sim-plant` armed, then stopped (SIGSTOP); `rig ctl enable
    --ttl 0.3` gives up (exit 4); the daemon resumed (SIGCONT) reads the request only then
    and refuses it unserved: the log says not executed (before the client's deadline
    travelled with the call, the loop was asked, and answered, after its client had
    gone). The resumed loop trips on its own stall, as it should: that is not what is
    checked."""
    import signal as _signal

    from rig.logs.reader import read_log
    logs = tmp_path / "run"
    daemon = subprocess.Popen([RIG, "run", "--sim-plant", "--duration", "8", "--log-dir",
                               str(logs)], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                              text=True)
    try:
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline:
            r = subprocess.run([RIG, "ctl", "status", "--dir", str(logs)], capture_output=True,
                               text=True, timeout=30)
            if "state armed" in r.stdout:
                break           # each status request is a process of its own: no sleep
        else:
            pytest.fail("the daemon never armed")
        daemon.send_signal(_signal.SIGSTOP)
        try:
            late = subprocess.run([RIG, "ctl", "enable", "--dir", str(logs), "--ttl", "0.3"],
                                  capture_output=True, text=True, timeout=30)
        finally:
            daemon.send_signal(_signal.SIGCONT)
        assert late.returncode == 4, late
        out, err = daemon.communicate(timeout=60)
    finally:
        if daemon.poll() is None:
            daemon.kill()
            daemon.wait()
    log = read_log(next(logs.glob("rig-*.mcap")))
    details = [(e["kind"], e["detail"]) for e in log.topic("/rig/events").payloads]
    assert not [d for k, d in details if k == "state" and d.startswith("running")], details
    assert any(k == "operator" and d.startswith("enable by ") and "not executed" in d
               for k, d in details), details


def test_a_request_names_whom_its_client_acts_for_beside_the_peer(server):
    """A station sends for its web user: the loop hears the peer (who may command) and the
    user; a `for` that is not printable or too long is refused before it is queued."""
    srv, pump = server
    reply = send_request(srv.path, "enable", ttl_s=1.0, for_="web user ana at station hil-3")
    me = f"root (uid 0, pid {os.getpid()})"
    assert reply["ok"] and reply["by"] == f"{me} for web user ana at station hil-3"
    assert pump.asked == [("enable", f"{me} for web user ana at station hil-3")]
    for bad in ("ana\x1b[2J", "", "x" * 121):
        with pytest.raises(RigInputError, match="params.for"):
            reply = send_request(srv.path, "enable", ttl_s=1.0, for_=bad)
            raise RigInputError("socket", reply.get("error", repr(reply)))
    assert len(pump.asked) == 1
