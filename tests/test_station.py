"""The station's web server (rig station) held to its promises without a browser: no page or
action without a session, a viewer who cannot enable, no state change without the CSRF
token, wrong passwords slowed, the lab's proxy trusted only from where the file says, no
bind beyond the loopback unless the file allows it, and a plan run from the station (the
real `rig test --sim --json-lines` as its child) that answers to the page, ends with its
verdict, and is aborted safely when no browser watches it where the file says so.

The daemon's end is the real control socket (ControlServer) served by the pump of
tests/test_control_path (a loop's answers between cycles); the daemon itself, and the pages
in a real browser, are tests/test_station_browser.py's."""
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

pytest.importorskip("starlette")
pytest.importorskip("argon2")

from starlette.testclient import TestClient  # noqa: E402

from rig.bench.control_socket import ControlServer  # noqa: E402
from rig.bench.requests import OperatorRequests  # noqa: E402
from rig.config.station import read_station  # noqa: E402
from rig.errors import RigInputError  # noqa: E402
from rig.station.server import StationServer, check_bind  # noqa: E402
from rig.station.users import LoginLimiter, add_user, may, read_users  # noqa: E402
from tests.conftest import BENCH, ROOT  # noqa: E402
from tests.test_control_path import Pump  # noqa: E402

HOST = "http://127.0.0.1:8410"
PASSWORDS = {"ana": "ana-operator-pw", "vic": "vic-viewer-pw", "eve": "eve-engineer-pw"}
ROLES = {"ana": "operator", "vic": "viewer", "eve": "engineer"}


class Clock:
    def __init__(self):
        self.t = 1000.0

    def __call__(self):
        return self.t


def plan_file(folder, seconds=0.4):
    """A plan of one manual step (the operator's Done starts it) and its measures."""
    path = folder / "station_check.toml"
    path.write_text(f'''name = "station check"
bench = "{BENCH}"
[[steps]]
name = "check the hoses"
kind = "manual"
instruction = "Check that every hose is tight, then press Done"
duration_s = {seconds}
[[steps.measures]]
measure = "final_state"
equals = "running"
[[steps.measures]]
measure = "fault_events"
max = 0
''')
    return path


def station_file(folder, web="", sim=True):
    (folder / "daemon").mkdir(mode=0o700, exist_ok=True)
    plan_file(folder)
    path = folder / "station.toml"
    path.write_text(f'''[station]
name = "hil-test"
[results]
url = "results.sqlite"
[web]
users = "users.toml"
runs = "runs"
{web}
[[benches]]
name = "cc-1"
control_dir = "daemon"
plans = ["station_check.toml", "closed_centre_ehps/conformity"]
sim = {"true" if sim else "false"}
''')
    return path


@pytest.fixture(scope="module")
def users_file(tmp_path_factory):
    path = tmp_path_factory.mktemp("users") / "users.toml"
    for name, pw in PASSWORDS.items():
        add_user(path, name, ROLES[name], pw)
    return path


@pytest.fixture
def station(tmp_path, users_file):
    """(StationServer, TestClient, pump): the station of a file in tmp_path on a clock of the
    test's, its bench's daemon socket served by the pump."""
    path = station_file(tmp_path)
    (tmp_path / "users.toml").write_bytes(users_file.read_bytes())
    requests = OperatorRequests()
    srv = ControlServer(tmp_path / "daemon", requests)
    pump = Pump(requests)
    clock = Clock()
    server = StationServer(read_station(path), clock=clock)
    server.clock = clock
    try:
        with TestClient(server.app, base_url=HOST) as client:
            yield server, client, pump
    finally:
        for run in server.st.runs.values():
            if run.active:
                run.abort("the test ended")
            run.wait(60)
        pump.stop()
        srv.close()


def login(client, name):
    r = client.post("/api/login", json={"user": name, "password": PASSWORDS[name]})
    assert r.status_code == 200, r.text
    return client.get("/api/me").json()["csrf"]


def live(client, **headers):
    """The page's live socket, with the client's session (the test client's WebSocket does
    not send its cookies by itself)."""
    return client.websocket_connect("/live", headers={
        "cookie": f"rig_station={client.cookies['rig_station']}", **headers})


def post(client, path, body, csrf):
    return client.post(path, json=body, headers={"X-CSRF-Token": csrf})


# -- who ------------------------------------------------------------------------------
def test_no_page_and_no_action_without_a_session(station):
    """Every route the application has (read off its route table: a new one is covered
    here as it is added) answers a client without a session with the login page's address
    or 401, and tells nothing; the static scripts and styles alone are open."""
    server, client, pump = station
    checked = 0
    for route in server.app.routes:
        path = getattr(route, "path", "")
        if path in ("/login", "/api/login", "/favicon.ico") or path.startswith("/static"):
            continue
        concrete = path.replace("{bench}", "cc-1").replace("{word}", "enable").replace(
            "{folder}", "x").replace("{file}", "report.html")
        if path == "/live":
            from starlette.websockets import WebSocketDisconnect
            with pytest.raises(WebSocketDisconnect) as e, \
                    client.websocket_connect(concrete) as ws:
                ws.receive_text()
            assert e.value.code == 1008
            checked += 1
            continue
        for method in sorted(getattr(route, "methods", None) or {"GET"}):
            if method == "HEAD":
                continue
            r = client.request(method, concrete, follow_redirects=False,
                               **({"json": {}} if method == "POST" else {}))
            assert (r.status_code == 401) or (r.status_code == 303 and
                                              r.headers["location"] == "/login"), (path, r)
            assert "csrf" not in r.text and "cc-1" not in r.text
            checked += 1
    assert checked >= 15
    assert pump.asked == []
    assert client.get("/static/station.js").status_code == 200
    assert client.get("/static/../pages/bench.html").status_code == 404


def test_a_viewer_sees_the_bench_but_cannot_enable_or_reset(station):
    server, client, pump = station
    csrf = login(client, "vic")
    assert client.get("/bench", follow_redirects=False).status_code == 200
    for word in ("enable", "reset"):
        r = post(client, f"/api/benches/cc-1/{word}", {}, csrf)
        assert r.status_code == 403 and "viewer" in r.json()["error"]
    assert pump.asked == []                          # nothing reached the daemon
    # disable makes the rig safer: never refused for who asks (the daemon's own rule)
    r = post(client, "/api/benches/cc-1/disable", {}, csrf)
    assert r.status_code == 200 and r.json()["ok"]
    assert [w for w, _ in pump.asked] == ["disable"]
    r = post(client, "/api/test/start", {"bench": "cc-1", "plan": "station_check.toml",
                                         "dut": "SN1"}, csrf)
    assert r.status_code == 403 and server.st.runs == {}


def test_an_operator_request_names_the_web_user_and_the_station(station):
    server, client, pump = station
    csrf = login(client, "ana")
    r = post(client, "/api/benches/cc-1/enable", {}, csrf)
    assert r.status_code == 200 and r.json()["state"] == "running"
    me = f"root (uid 0, pid {os.getpid()})"
    assert pump.asked == [("enable", f"{me} for ana at station hil-test")]
    assert r.json()["by"] == f"{me} for ana at station hil-test"


def test_a_state_change_without_the_csrf_token_is_refused(station):
    server, client, pump = station
    csrf = login(client, "ana")
    for headers in ({}, {"X-CSRF-Token": "not-the-token"}, {"X-CSRF-Token": ""}):
        r = client.post("/api/benches/cc-1/enable", json={}, headers=headers)
        assert r.status_code == 403 and "CSRF" in r.json()["error"]
    # the right token from another origin (a page of another site that has the token)
    r = client.post("/api/benches/cc-1/enable", json={},
                    headers={"X-CSRF-Token": csrf, "Origin": "http://evil.example"})
    assert r.status_code == 403
    # a form post (no JSON) is no action either
    r = client.post("/api/test/abort", content=b"bench=cc-1",
                    headers={"X-CSRF-Token": csrf,
                             "Content-Type": "application/x-www-form-urlencoded"})
    assert r.status_code == 415
    assert pump.asked == []
    assert post(client, "/api/benches/cc-1/enable", {}, csrf).status_code == 200
    # the token is the session's: another session's does not pass
    other = TestClient(server.app, base_url=HOST)
    login(other, "ana")
    assert other.post("/api/benches/cc-1/enable", json={},
                      headers={"X-CSRF-Token": csrf}).status_code == 403


def test_a_logout_ends_the_session_on_the_server(station):
    server, client, pump = station
    csrf = login(client, "ana")
    cookie = client.cookies.get("rig_station")
    assert post(client, "/api/logout", {}, csrf).status_code == 200
    stolen = TestClient(server.app, base_url=HOST, cookies={"rig_station": cookie})
    assert stolen.get("/api/me").status_code == 401
    assert server.st.sessions == {}


def test_a_session_expires_after_its_hours(station):
    server, client, pump = station
    login(client, "ana")
    server.clock.t += 3600 * 8 - 1
    assert client.get("/api/me").status_code == 200
    server.clock.t += 2
    assert client.get("/api/me").status_code == 401


def test_wrong_passwords_are_rate_limited_and_the_lock_runs_out(station):
    server, client, pump = station
    for _ in range(LoginLimiter.FREE):
        r = client.post("/api/login", json={"user": "ana", "password": "wrong-wrong"})
        assert r.status_code == 401 and r.json()["error"] == "wrong user or password"
    # locked: even the right password is not checked now, and the answer says how long
    r = client.post("/api/login", json={"user": "ana", "password": PASSWORDS["ana"]})
    assert r.status_code == 429 and r.headers["Retry-After"] == "30"
    server.clock.t += LoginLimiter.FIRST_LOCK_S - 0.5
    assert client.post("/api/login", json={"user": "ana", "password": PASSWORDS["ana"]}) \
        .status_code == 429
    server.clock.t += 1.0
    assert client.post("/api/login", json={"user": "ana", "password": PASSWORDS["ana"]}) \
        .status_code == 200
    # an unknown user is answered as a wrong password is
    r = client.post("/api/login", json={"user": "mallory", "password": "whatever-pw"})
    assert r.status_code == 401 and r.json()["error"] == "wrong user or password"


def test_the_lock_doubles_with_each_failure_past_the_free_ones():
    clock = Clock()
    lim = LoginLimiter(clock)
    locks = []
    for _ in range(LoginLimiter.FREE + 6):
        lim.failed("user:ana")
        locks.append(lim.locked_for("user:ana"))
        clock.t += locks[-1]
    assert locks[:LoginLimiter.FREE - 1] == [0.0] * (LoginLimiter.FREE - 1)
    assert locks[LoginLimiter.FREE - 1:] == [30.0, 60.0, 120.0, 240.0, 480.0, 900.0, 900.0]
    lim.succeeded("user:ana")
    assert lim.locked_for("user:ana") == 0.0


def test_no_password_and_no_token_in_the_station_s_lines(station, caplog):
    server, client, pump = station
    import logging
    caplog.set_level(logging.INFO, logger="rig.station")
    client.post("/api/login", json={"user": "ana", "password": "a-wrong-password"})
    csrf = login(client, "ana")
    post(client, "/api/benches/cc-1/enable", {}, csrf)
    text = caplog.text
    assert "ana" in text and "logged in" in text and "enable cc-1: done" in text
    for secret in (PASSWORDS["ana"], "a-wrong-password", csrf, client.cookies["rig_station"]):
        assert secret not in text


def test_the_lab_s_proxy_header_is_trusted_only_from_its_address(tmp_path, users_file):
    path = station_file(tmp_path, web='proxy_user_header = "X-Remote-User"\n'
                                       'trusted_proxies = ["10.1.2.3"]')
    (tmp_path / "users.toml").write_bytes(users_file.read_bytes())
    server = StationServer(read_station(path))
    hdr = {"X-Remote-User": "ana"}
    with TestClient(server.app, base_url=HOST, client=("10.9.9.9", 5000)) as other:
        assert other.get("/api/me", headers=hdr).status_code == 401
    with TestClient(server.app, base_url=HOST, client=("10.1.2.3", 5000)) as proxy:
        me = proxy.get("/api/me", headers=hdr).json()
        assert (me["user"], me["role"], me["via"]) == ("ana", "operator", "proxy")
        # a name the users file does not know is nobody, whoever the proxy says it is
        assert proxy.get("/api/me", headers={"X-Remote-User": "root"}).status_code == 401


# -- where ----------------------------------------------------------------------------
def test_the_server_binds_beyond_the_loopback_only_where_the_file_allows_it(tmp_path,
                                                                             users_file):
    config = read_station(station_file(tmp_path))
    for host in ("0.0.0.0", "127.0.0.2", "::", "192.0.2.1"):
        with pytest.raises(RigInputError, match="web.allow_remote"):
            check_bind(config, host, "--host")
    assert check_bind(config, "127.0.0.1", "--host") == "127.0.0.1"
    allowed = read_station(station_file(tmp_path, web="allow_remote = true"))
    assert check_bind(allowed, "0.0.0.0", "--host") == "0.0.0.0"


def test_rig_station_refuses_a_wider_bind_in_one_line(tmp_path, users_file):
    path = station_file(tmp_path)
    (tmp_path / "users.toml").write_bytes(users_file.read_bytes())
    out = subprocess.run([sys.executable, "-m", "rig.cli", "station", "--station-file",
                          str(path), "--host", "0.0.0.0", "--port", "0"], capture_output=True,
                         text=True, timeout=60, cwd=ROOT)
    assert out.returncode == 2
    assert out.stderr.strip().splitlines() == [
        "rig: --host: 0.0.0.0: the station serves this machine only (127.0.0.1) unless its "
        "file says web.allow_remote = true"]


def test_rig_station_says_at_start_that_it_serves_beyond_the_machine(tmp_path, users_file):
    """Allowed by the file, on a loopback address other than 127.0.0.1 (no traffic leaves
    the machine): the first line says so; the server answers there."""
    import urllib.request
    path = station_file(tmp_path, web="allow_remote = true")
    (tmp_path / "users.toml").write_bytes(users_file.read_bytes())
    proc = subprocess.Popen([sys.executable, "-m", "rig.cli", "station", "--station-file",
                             str(path), "--host", "127.0.0.2", "--port", "0"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT)
    try:
        warning = proc.stderr.readline()
        url = proc.stdout.readline().split()[3]
        assert "serving beyond this machine on 127.0.0.2:" in warning
        assert "web.allow_remote = true" in warning and url.startswith("http://127.0.0.2:")
        with urllib.request.urlopen(url + "login", timeout=30) as r:
            assert r.status == 200
    finally:
        proc.terminate()
        proc.wait(30)


def test_a_station_file_is_checked_before_anything_serves(tmp_path, users_file):
    cases = {
        "[web]\nport = 70000\n": "web.port",
        "[web]\nproxy_user_header = \"X-User\"\n": "trusted_proxies",
        "[web]\nproxy_user_header = \"X-User\"\ntrusted_proxies = [\"proxy\"]\n": "IP address",
        "[web]\non_browser_lost = \"pause\"\n": "on_browser_lost",
        "[[benches]]\nname = \"a b\"\ncontrol_dir = \".\"\nplans = [\"x\"]\n": "name",
        "[[benches]]\nname = \"a\"\ncontrol_dir = \".\"\nplans = [\"nope.toml\"]\n":
            "no such plan file",
        # a misspelt key is also a missing one: the misspelling is what is named
        "[[benches]]\nname = \"a\"\ncontrl_dir = \".\"\nplans = [\"x\"]\n":
            r"unknown key 'benches.0.contrl_dir' \(and 1 more\)",
    }
    for text, needle in cases.items():
        path = tmp_path / "s.toml"
        path.write_text(text)
        with pytest.raises(RigInputError, match=needle):
            read_station(path)


def test_a_users_file_is_written_whole_with_hashes_and_mode_0600(tmp_path):
    path = tmp_path / "users.toml"
    add_user(path, "ana", "operator", "first-password")
    add_user(path, "bob", "viewer", "second-password")
    add_user(path, "ana", "engineer", "third-password")        # replaced, not added
    assert oct(path.stat().st_mode & 0o777) == "0o600"
    text = path.read_text()
    assert "password" in text and "first-password" not in text and "third" not in text
    users = read_users(path)
    assert {n: u.role for n, u in users.items()} == {"ana": "engineer", "bob": "viewer"}
    assert list(tmp_path.iterdir()) == [path]                    # no temporary left
    for name, role, pw, needle in (("Ana!", "viewer", "long-enough", "login name"),
                                   ("cat", "admin", "long-enough", "--role"),
                                   ("cat", "viewer", "short", "8 to")):
        with pytest.raises(RigInputError, match=needle):
            add_user(path, name, role, pw)
    assert read_users(path).keys() == {"ana", "bob"}


def test_roles_each_have_the_rights_of_those_before():
    assert [r for r in ("view", "disable", "enable", "reset", "run", "dry_run")
            if may("viewer", r)] == ["view", "disable"]
    assert not may("operator", "dry_run") and may("operator", "run")
    assert all(may("engineer", r) for r in ("view", "enable", "reset", "run", "dry_run"))


# -- a plan from the station ----------------------------------------------------------
def wait_for(run, kind, n=1, timeout_s=120):
    """The run's n-th event of a kind, awaited as the child sends it (each event wakes the
    wait; the child's end does too: its exit is an event); the timeout only bounds a hang."""
    def have(events):
        return sum(e["event"] == kind for e in events) >= n or \
            any(e["event"] == "exit" for e in events)
    if not run.wait_until(have, timeout_s):
        raise AssertionError(f"no {kind} event in {timeout_s} s: {run.console}")
    got = [e for e in run.snapshot()["events"] if e["event"] == kind]
    if len(got) < n:
        raise AssertionError(f"the run ended without a {kind} event: {run.console}")
    return got[n - 1]

def test_a_plan_from_the_station_waits_for_the_operator_and_ends_with_its_verdict(station):
    server, client, pump = station
    csrf = login(client, "ana")
    # a serial that is no serial, a plan the bench does not have, a bench there is not
    for body, needle in (({"dut": "SN 1\n"}, "serial"), ({"plan": "../x.toml"}, "plan"),
                         ({"bench": "cc-9"}, "bench")):
        r = post(client, "/api/test/start", {"bench": "cc-1", "plan": "station_check.toml",
                                             "dut": "SN-1", **body}, csrf)
        assert r.status_code == 400 and needle in r.json()["error"], r.text
    r = post(client, "/api/test/start", {"bench": "cc-1", "plan": "station_check.toml",
                                         "dut": "SN-0001"}, csrf)
    assert r.status_code == 200, r.text
    run = server.st.runs["cc-1"]
    prompt = wait_for(run, "prompt")
    assert prompt["instruction"] == "Check that every hose is tight, then press Done"
    # a second plan on the same bench while this one runs: refused
    r = post(client, "/api/test/start", {"bench": "cc-1", "plan": "station_check.toml",
                                         "dut": "SN-0002"}, csrf)
    assert r.status_code == 400 and "a plan is running" in r.json()["error"]
    # an answer to another prompt than the open one changes nothing
    r = post(client, "/api/test/answer", {"bench": "cc-1", "prompt": prompt["prompt"] + 1,
                                          "answer": "done"}, csrf)
    assert r.status_code == 409
    assert not [e for e in run.snapshot()["events"] if e["event"] == "step"]
    r = post(client, "/api/test/answer", {"bench": "cc-1", "prompt": prompt["prompt"],
                                          "answer": "done"}, csrf)
    assert r.status_code == 200
    verdict = wait_for(run, "verdict")
    assert run.wait(60) == 0
    assert verdict["verdict"] == "pass" and verdict["steps"][0]["outcome"] == "pass"
    # the page's view: the plan, the step, its measures by their limits, the verdict, all
    # from the events; and the record in the run's folder says the same
    events = client.get("/api/state").json()["runs"]["cc-1"]["events"]
    kinds = [e["event"] for e in events]
    assert kinds[0] == "plan" and kinds.index("prompt") < kinds.index("answer") \
        < kinds.index("step") < kinds.index("measure") < kinds.index("verdict")
    record = json.loads((run.folder / "record.json").read_text())
    assert (record["operator"], record["station"], record["dut"]) == ("ana", "hil-test",
                                                                       "SN-0001")
    measures = {e["key"]: e for e in events if e["event"] == "measure"}
    by_record = {m["name"]: m for m in record["steps"][0]["measures"]}
    assert set(measures) == set(by_record)
    for key, m in measures.items():
        assert m["value"] == by_record[key]["value"] and m["outcome"] == by_record[key][
            "outcome"]
    # the report is served to a session, with a policy that runs none of its scripts
    r = client.get(f"/runs/{run.id}/report.html")
    assert r.status_code == 200 and "SN-0001" in r.text
    assert "sandbox" in r.headers["content-security-policy"]
    assert client.get(f"/runs/{run.id}/../../station.toml").status_code == 404
    # and the store has it, for the history page
    h = client.get("/api/history", params={"dut": "SN-0001"}).json()
    assert [(x["dut"], x["verdict"], x["folder_name"]) for x in h["runs"]] == [
        ("SN-0001", "pass", run.id)]


def test_abort_from_the_station_leaves_an_aborted_record(station):
    server, client, pump = station
    csrf = login(client, "ana")
    assert post(client, "/api/test/start", {"bench": "cc-1", "plan": "station_check.toml",
                                            "dut": "SN-0003"}, csrf).status_code == 200
    run = server.st.runs["cc-1"]
    wait_for(run, "prompt")
    assert post(client, "/api/test/abort", {"bench": "cc-1"}, csrf).status_code == 200
    verdict = wait_for(run, "verdict")
    assert run.wait(60) == 3 and verdict["verdict"] == "aborted"
    assert post(client, "/api/test/abort", {"bench": "cc-1"}, csrf).status_code == 409


@pytest.mark.parametrize("rule", ["continue", "abort"])
def test_a_plan_no_browser_watches_goes_on_or_is_aborted_as_the_file_says(tmp_path,
                                                                            users_file, rule):
    """No page is open (no WebSocket) while the plan waits for its operator: past the
    grace time the station aborts it where the file says abort, and leaves it waiting where
    it says continue (the operator's next page answers it)."""
    path = station_file(tmp_path, web=f'on_browser_lost = "{rule}"\nbrowser_grace_s = 10.0')
    (tmp_path / "users.toml").write_bytes(users_file.read_bytes())
    clock = Clock()
    server = StationServer(read_station(path), clock=clock)
    run = server.start_run("cc-1", "station_check.toml", "SN-0004", "ana", False, None)
    try:
        wait_for(run, "prompt")
        server.tick()                               # the grace starts
        clock.t += 9.0
        server.tick()
        assert run.active and run.open_prompt() is not None
        clock.t += 2.0
        server.tick()
        if rule == "abort":
            assert wait_for(run, "verdict")["verdict"] == "aborted"
            assert run.wait(60) == 3
            assert any("no browser watched it for 11 s" in e.get("text", "")
                       for e in run.snapshot()["events"] if e["event"] == "station")
        else:
            assert run.active and run.open_prompt() is not None
            assert run.answer(run.open_prompt()["prompt"], "done", "ana") is None
            assert wait_for(run, "verdict")["verdict"] == "pass"
    finally:
        if run.active:
            run.abort("the test ended")
        run.wait(60)


def test_a_bench_with_its_daemon_running_refuses_a_plan(tmp_path, users_file):
    """On a real bench a plan runs the bench itself: while the bench's own daemon answers on
    its socket, a plan is refused (two masters on one bus)."""
    path = station_file(tmp_path, sim=False)
    (tmp_path / "users.toml").write_bytes(users_file.read_bytes())
    requests = OperatorRequests()
    srv = ControlServer(tmp_path / "daemon", requests)
    pump = Pump(requests)
    try:
        server = StationServer(read_station(path))
        with pytest.raises(RigInputError, match="daemon \\(rig run\\) answers"):
            server.start_run("cc-1", "station_check.toml", "SN-0005", "ana", False, None)
        assert server.st.runs == {}
    finally:
        pump.stop()
        srv.close()


def test_the_station_asks_each_daemon_once_a_period_whoever_watches(station):
    """Two pages or none: the daemon hears one status per poll; the points are the values in
    display units (bar, deg) of the replies."""
    server, client, pump = station
    watch = server.st.watches["cc-1"]
    asked = []

    def request(path, word, ttl_s, daemon_user, for_=None):
        asked.append(word)
        return {"ok": True, "state": "armed", "values": {"load_pressure_pa": 4.0e6,
                                                         "steering_wheel_angle_rad": 0.5}}
    watch._request = request
    login(client, "ana")
    watch.poll()
    with live(client) as a, live(client) as b:
        first_a, first_b = json.loads(a.receive_text()), json.loads(b.receive_text())
    assert asked == ["status"]
    for snap in (first_a, first_b):
        bench = snap["benches"]["cc-1"]
        assert [s["unit"] for s in bench["series"]] == ["bar", "deg"]
        assert bench["points"][0][1:] == [40.0, pytest.approx(28.64788975654116)]


def test_a_page_from_another_origin_gets_no_live_socket(station):
    server, client, pump = station
    login(client, "ana")
    from starlette.websockets import WebSocketDisconnect
    with pytest.raises(WebSocketDisconnect) as e, live(client, origin="http://evil.example") \
            as ws:
        ws.receive_text()
    assert e.value.code == 1008
    with live(client, origin="http://testserver") as ws:     # its own origin: served
        assert "benches" in json.loads(ws.receive_text())


def test_the_shipped_station_file_reads(tmp_path):
    path = ROOT / "config" / "stations" / "example.toml"
    config = read_station(path)
    assert [b.name for b in config.benches] and all(p.is_file() for b in config.benches
                                                     for _, p in b.plans)
    assert Path(config.users_path).name == "users.toml"


def test_rig_test_s_machine_channel_takes_only_an_answer_to_the_open_prompt(tmp_path):
    """`rig test --json-lines` (what the station drives): stdout is strict JSON events
    only; a line on stdin that is not an answer to the open prompt is refused with an
    event and changes nothing; the answer starts the step; the console's lines are on
    stderr."""
    plan = plan_file(tmp_path)
    answers = "not json\n" + json.dumps({"prompt": 2, "answer": "done"}) + "\n" + \
        json.dumps({"prompt": 1, "answer": "later"}) + "\n" + \
        json.dumps({"prompt": 1, "answer": "done"}) + "\n"
    out = subprocess.run([sys.executable, "-m", "rig.cli", "test", str(plan), "--dut", "SN-9",
                          "--sim", "--json-lines", "--out", str(tmp_path / "run"),
                          "--results", str(tmp_path / "r.sqlite")], input=answers,
                         capture_output=True, text=True, timeout=300, cwd=ROOT)
    assert out.returncode == 0, out.stderr
    events = [json.loads(line, parse_constant=pytest.fail) for line in out.stdout.splitlines()]
    kinds = [e["event"] for e in events]
    assert kinds[:5] == ["plan", "prompt", "answer_refused", "answer_refused",
                         "answer_refused"]
    assert kinds[5] == "answer" and events[5]["answer"] == "done"
    assert kinds.index("step") > 5 and kinds[-2:] == ["verdict", "stored"]
    assert events[-2]["verdict"] == "pass" and events[-1]["stored"] is True
    assert "rig test: PASS: unit SN-9" in out.stderr


def test_rig_test_s_machine_channel_closed_aborts_the_plan(tmp_path):
    plan = plan_file(tmp_path)
    out = subprocess.run([sys.executable, "-m", "rig.cli", "test", str(plan), "--dut", "SN-9",
                          "--sim", "--json-lines", "--out", str(tmp_path / "run"),
                          "--results", str(tmp_path / "r.sqlite")], input="",
                         capture_output=True, text=True, timeout=300, cwd=ROOT)
    assert out.returncode == 3
    events = [json.loads(line) for line in out.stdout.splitlines()]
    assert [e for e in events if e["event"] == "answer"][0]["why"] == \
        "the station's channel closed"
    assert [e["verdict"] for e in events if e["event"] == "verdict"] == ["aborted"]


def test_a_user_removed_from_the_file_is_nobody_from_their_next_request(station):
    server, client, pump = station
    login(client, "vic")
    assert client.get("/api/me").status_code == 200
    users = server.config.users_path
    text = users.read_text()
    start = text.index("[users.vic]")
    users.write_text(text[:start])                    # vic's entry gone
    assert client.get("/api/me").status_code == 401
    users.write_text("this is [not toml")             # a file that no longer reads
    login_again = client.post("/api/login", json={"user": "ana",
                                                  "password": PASSWORDS["ana"]})
    assert login_again.status_code == 401


def test_abort_during_a_step_stops_it_and_leaves_the_rig_safe(tmp_path, users_file):
    """Abort while a step runs (no prompt open): the child is stopped as Ctrl+C stops it;
    the step's daemon sends the safe commands and finishes its log, the record is aborted."""
    path = station_file(tmp_path)
    plan_file(tmp_path, seconds=600.0)          # far longer than the test waits
    (tmp_path / "users.toml").write_bytes(users_file.read_bytes())
    server = StationServer(read_station(path))
    run = server.start_run("cc-1", "station_check.toml", "SN-0006", "ana", False, None)
    try:
        prompt = wait_for(run, "prompt")
        assert run.answer(prompt["prompt"], "done", "ana") is None
        wait_for(run, "step")                    # running
        assert run.open_prompt() is None and run.abort("ana pressed Abort") is None
        verdict = wait_for(run, "verdict")
        assert run.wait(120) == 3 and verdict["verdict"] == "aborted"
        ended = [e for e in run.snapshot()["events"] if e["event"] == "step"][-1]
        assert ended["state"] == "ended" and ended["aborted"] is True
        from rig.logs.reader import read_log
        log = read_log(next(run.folder.glob("*.mcap")))
        assert log.finished
        states = [e["detail"] for e in log.topic("/rig/events").payloads
                  if e["kind"] == "state"]
        assert states[-1] == "safe: shutdown"
        from tests.conftest import make_setup
        assert list(log.topic("/rig/commands").payloads[-1].values())[1:-1] == \
            list(make_setup().safe_commands)
    finally:
        if run.active:
            run.abort("the test ended")
        run.wait(120)


def test_one_operator_s_typos_lock_their_name_not_the_bench_pc(station):
    """Every login at a bench PC comes from 127.0.0.1: ana's wrong passwords lock ana, and
    vic logs in from the same address; an address is locked only after many more."""
    server, client, pump = station
    for _ in range(LoginLimiter.FREE + 1):
        client.post("/api/login", json={"user": "ana", "password": "wrong-wrong"})
    assert client.post("/api/login", json={"user": "ana", "password": PASSWORDS["ana"]}) \
        .status_code == 429
    assert client.post("/api/login", json={"user": "vic", "password": PASSWORDS["vic"]}) \
        .status_code == 200
    for i in range(LoginLimiter.ADDRESS_FREE):
        client.post("/api/login", json={"user": f"guess{i}", "password": "wrong-wrong"})
    assert client.post("/api/login", json={"user": "eve", "password": PASSWORDS["eve"]}) \
        .status_code == 429


def test_rig_station_user_list_and_remove(tmp_path):
    users = tmp_path / "users.toml"
    run = [sys.executable, "-m", "rig.cli", "station", "user"]
    for name in ("ana", "bob"):
        out = subprocess.run(run + ["add", str(users), name, "--role", "viewer"],
                             input="long-enough-pw\n", capture_output=True, text=True,
                             timeout=60)
        assert out.returncode == 0, out.stderr
    empty = subprocess.run(run + ["add", str(users), "cat", "--role", "viewer"], input="",
                           capture_output=True, text=True, timeout=60)
    assert empty.returncode == 2 and "no password on standard input" in empty.stderr
    out = subprocess.run(run + ["remove", str(users), "ana"], capture_output=True, text=True,
                         timeout=60)
    assert out.returncode == 0
    listed = subprocess.run(run + ["list", str(users)], capture_output=True, text=True,
                            timeout=60)
    assert listed.stdout.split() == ["bob", "viewer", "password"]
    assert "argon2" not in listed.stdout
    gone = subprocess.run(run + ["remove", str(users), "ana"], capture_output=True, text=True,
                          timeout=60)
    assert gone.returncode == 2 and "no user 'ana'" in gone.stderr


def test_a_port_out_of_range_is_one_line(tmp_path):
    for port in ("70000", "-1", "http"):
        out = subprocess.run([sys.executable, "-m", "rig.cli", "station", "--port", port],
                             capture_output=True, text=True, timeout=60, cwd=ROOT)
        assert out.returncode == 2 and len(out.stderr.strip().splitlines()) == 1, out.stderr
        assert "a port number 0 to 65535" in out.stderr
