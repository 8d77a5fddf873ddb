"""Sweeps on Dask: the same table from a local cluster, from separately started scheduler
and workers on 127.0.0.1, and from each run done directly; a killed worker and a killed
sweep lose no row; bad sweep files are one line, exit 2."""
import json
import os
import signal
import subprocess
import sys
import time
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

from tests.conftest import ROOT

SMOKE = ROOT / "config" / "sweeps" / "smoke.toml"
PY = sys.executable
DASK = str(Path(sys.executable).with_name("dask"))


def rig(*argv, **kw):
    return subprocess.run([PY, "-m", "rig.cli", *map(str, argv)], cwd=ROOT, capture_output=True,
                          text=True, timeout=300, **kw)


def table(out):
    from rig.studies.sweep_results import table_rows
    rows = json.loads((Path(out) / "results.json").read_text())["rows"]
    return [{k: v for k, v in r.items() if k != "log"} for r in table_rows(rows)]


@pytest.fixture(scope="module")
def local_smoke(tmp_path_factory):
    out = tmp_path_factory.mktemp("sweep") / "local"
    r = rig("sweep", SMOKE, "--out", out, "--workers", "2", "--no-progress")
    assert r.returncode == 0, r.stderr
    return out


def test_local_sweep_equals_each_run_done_directly(local_smoke, tmp_path):
    from rig.studies.sweep import run_case
    from rig.studies.sweep_file import load_sweep
    from rig.studies.sweep_results import table_rows
    _, plan = load_sweep(SMOKE)
    direct = [run_case(s, str(tmp_path)) for s in plan]
    ours = table(local_smoke)
    assert len(ours) == len(plan) == 4
    assert ours == [{k: v for k, v in r.items() if k != "log"} for r in table_rows(direct)]
    assert {r["status"] for r in ours} == {"passed"}
    assert all(r["measures"]["final_state"] == "running" for r in ours)
    # the outputs: csv row per run, JUnit test case per run with the overrides as properties
    lines = (local_smoke / "results.csv").read_text().splitlines()
    assert len(lines) == 5 and lines[0].startswith("index,case,scenario,controller.prefilter_break_hz")
    suite = ET.parse(local_smoke / "junit.xml").getroot()
    assert suite.get("tests") == "4" and suite.get("failures") == "0"
    props = {p.get("name"): p.get("value") for p in suite[0].iter("property")}
    assert props["set controller.prefilter_break_hz"] == "20.0"
    assert float(props["oscillation_envelope_bar"]) == ours[0]["measures"]["oscillation_envelope_bar"]
    assert (local_smoke / "heatmap_oscillation_envelope_bar.png").read_bytes()[:4] == b"\x89PNG"


def start_cluster(tmp_path, n_workers=2):
    """A `dask scheduler` and n `dask worker` processes on 127.0.0.1 (no dashboards)."""
    sched_file = tmp_path / "scheduler.json"
    procs = [subprocess.Popen([DASK, "scheduler", "--host", "127.0.0.1", "--port", "0",
                               "--no-dashboard", "--dashboard-address", "127.0.0.1:0",
                               "--scheduler-file", str(sched_file)],
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                              start_new_session=True)]
    try:
        return _connect(sched_file, procs, n_workers)
    except BaseException:
        stop_cluster(procs)
        raise


def _connect(sched_file, procs, n_workers):
    deadline = time.monotonic() + 60
    address = None
    while address is None and time.monotonic() < deadline:      # written, then complete
        try:
            address = json.loads(sched_file.read_text())["address"]
        except (OSError, ValueError, KeyError):
            os.sched_yield()
    assert address.startswith("tcp://127.0.0.1:")
    for _ in range(n_workers):
        procs.append(subprocess.Popen([DASK, "worker", "--scheduler-file", str(sched_file),
                                       "--host", "127.0.0.1", "--nthreads", "1",
                                       "--no-dashboard", "--dashboard-address", "127.0.0.1:0"],
                                      cwd=ROOT,
                                      env=dict(os.environ, PYTHONPATH=str(ROOT)),
                                      stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                                      start_new_session=True))
    from dask.distributed import Client
    with Client(address, timeout=60) as c:
        c.wait_for_workers(n_workers, timeout=60)
    assert_loopback_only(procs)
    return address, procs


def tcp_listeners(pgids):
    """(pid, address, port) of every listening TCP socket that a process of these process
    groups holds, read from /proc (the sockets' inodes in /proc/PID/fd, the addresses in
    /proc/net/tcp and tcp6), so that no tool is needed."""
    import ipaddress
    owners = {}
    for d in Path("/proc").iterdir():
        if not d.name.isdigit():
            continue
        try:
            if os.getpgid(int(d.name)) not in pgids:
                continue
            for fd in (d / "fd").iterdir():
                link = os.readlink(fd)
                if link.startswith("socket:["):
                    owners[link[8:-1]] = int(d.name)
        except OSError:               # gone, or not ours to read
            continue
    found = []
    for table in ("/proc/net/tcp", "/proc/net/tcp6"):
        try:
            lines = Path(table).read_text().splitlines()[1:]
        except OSError:
            continue
        for line in lines:
            f = line.split()
            if f[3] != "0A" or f[9] not in owners:          # 0A: LISTEN
                continue
            host, port = f[1].split(":")
            raw = bytes.fromhex(host)
            # the kernel prints each 32-bit word in host (little-endian) order
            raw = b"".join(raw[i:i + 4][::-1] for i in range(0, len(raw), 4))
            addr = ipaddress.ip_address(raw)
            found.append((owners[f[9]], addr, int(port, 16)))
    return found


def assert_loopback_only(procs):
    """Nothing these processes (or their children) listen on is outside the loopback
    range; and they do listen (the scheduler and each worker), so the check saw them."""
    listeners = tcp_listeners({p.pid for p in procs})
    assert listeners, "no listening socket found for the cluster's processes"
    for pid, addr, port in listeners:
        mapped = getattr(addr, "ipv4_mapped", None)
        assert (mapped or addr).is_loopback, f"pid {pid} listens on {addr}:{port}"


def stop_cluster(procs):
    for p in procs:
        if p.poll() is None:
            os.killpg(p.pid, signal.SIGTERM)
    for p in procs:
        try:
            p.wait(timeout=30)
        except subprocess.TimeoutExpired:
            os.killpg(p.pid, signal.SIGKILL)
            p.wait()


def test_separate_scheduler_and_workers_give_the_same_table(local_smoke, tmp_path):
    address, procs = start_cluster(tmp_path)
    try:
        r = rig("sweep", SMOKE, "--out", tmp_path / "remote", "--scheduler", address,
                "--no-progress")
        assert r.returncode == 0, r.stderr
    finally:
        stop_cluster(procs)
    assert table(tmp_path / "remote") == table(local_smoke)


def slow_sweep(tmp_path, n=8):
    """A sweep of n one-second replays (long enough to kill something in the middle)."""
    sw = tmp_path / "slow.toml"
    values = ", ".join(f"{20.0 + 5 * i}" for i in range(n))
    sw.write_text(f'name = "slow"\nbench = "{ROOT}/config/closed_centre_ehps/bench.toml"\n'
                  f'scenarios = ["{ROOT}/config/closed_centre_ehps/scenarios/step_10deg.toml"]\n'
                  f'set = ["scenario.duration_s=1.0", "controller.prefilter=\\"lowpass\\""]\n'
                  f'measures = ["oscillation_envelope_bar", "final_state"]\n'
                  f'[grid]\n"controller.prefilter_break_hz" = [{values}]\n')
    return sw


def await_rows(results, n, proc, timeout_s=120):
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline and proc.poll() is None:
        if results.exists() and len(results.read_text().splitlines()) >= n:
            return
        os.sched_yield()
    raise AssertionError("no rows appeared")


def test_a_killed_worker_is_replaced_and_every_row_arrives(tmp_path):
    sw = slow_sweep(tmp_path)
    address, procs = start_cluster(tmp_path)
    try:
        out = tmp_path / "out"
        sweep = subprocess.Popen([PY, "-m", "rig.cli", "sweep", str(sw), "--out", str(out),
                                  "--scheduler", address, "--no-progress"], cwd=ROOT,
                                 stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        await_rows(out / "results.jsonl", 1, sweep)
        os.killpg(procs[1].pid, signal.SIGKILL)     # a whole worker (and its nanny) gone
        stdout, stderr = sweep.communicate(timeout=300)
        assert sweep.returncode == 0, stderr
    finally:
        stop_cluster(procs)
    rows = json.loads((out / "results.json").read_text())["rows"]
    assert len(rows) == 8 and {r["status"] for r in rows} == {"passed"}


def test_a_stopped_sweep_keeps_its_rows_and_leaves_no_lock(tmp_path):
    """SIGTERM (or Ctrl-C) in the middle of a sweep: exit 143, one line, no traceback; the
    rows written so far are complete and --resume can finish them; no lock is left."""
    sw = slow_sweep(tmp_path)
    out = tmp_path / "out"
    sweep = subprocess.Popen([PY, "-m", "rig.cli", "sweep", str(sw), "--out", str(out),
                              "--workers", "2", "--no-progress"], cwd=ROOT,
                             stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    await_rows(out / "results.jsonl", 1, sweep)
    sweep.send_signal(signal.SIGTERM)
    _, err = sweep.communicate(timeout=120)
    assert sweep.returncode == 143, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "stopped by SIGTERM" in lines[0], err
    assert not (out / "sweep.lock").exists() and not (out / ".sweep.lock.lock").exists()
    from rig.studies.sweep_file import load_sweep
    from rig.studies.sweep_results import read_rows
    s, plan = load_sweep(sw)
    assert len(read_rows(out, plan, s.measures)) >= 1       # every line a complete row


def test_a_killed_sweep_resumes_to_the_uninterrupted_table(tmp_path):
    sw = slow_sweep(tmp_path)
    out = tmp_path / "out"
    sweep = subprocess.Popen([PY, "-m", "rig.cli", "sweep", str(sw), "--out", str(out),
                              "--workers", "2", "--no-progress"], cwd=ROOT,
                             stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                             start_new_session=True)
    await_rows(out / "results.jsonl", 2, sweep)
    os.killpg(sweep.pid, signal.SIGKILL)            # the sweep, its cluster, its workers
    sweep.communicate()
    done_before = len((out / "results.jsonl").read_text().splitlines())
    assert 2 <= done_before < 8
    r = rig("sweep", sw, "--out", out, "--workers", "2", "--no-progress")
    assert r.returncode == 2 and "--resume" in r.stderr       # never silently redone
    r = rig("sweep", sw, "--out", out, "--workers", "2", "--no-progress", "--resume")
    assert r.returncode == 0, r.stderr
    # the uninterrupted table: each run done directly, in this process (no cluster)
    from rig.studies.sweep import run_case
    from rig.studies.sweep_file import load_sweep
    from rig.studies.sweep_results import table_rows
    _, plan = load_sweep(sw)
    direct = [run_case(case, str(tmp_path / "direct")) for case in plan]
    assert [r["status"] for r in direct] == ["passed"] * 8      # rows worth comparing
    assert table(out) == [{k: v for k, v in r.items() if k != "log"} for r in table_rows(direct)]
    # the resumed sweep ran only what was missing
    assert len((out / "results.jsonl").read_text().splitlines()) == 8


def _damage(lines, how):
    """results.jsonl's lines, one of them damaged as a crash, a disk or a person might."""
    row = json.loads(lines[1])
    bad = {
        "not utf-8": lambda: b"\xff\xfe" + lines[1].encode()[2:],
        "not json": lambda: lines[1][:-5].encode(),
        "nested": lambda: ("[" * 100_000 + "]" * 100_000).encode(),
        "measures null": lambda: json.dumps({**row, "measures": None}).encode(),
        "a field missing": lambda: json.dumps({k: v for k, v in row.items()
                                               if k != "status"}).encode(),
        "a list as id": lambda: json.dumps({**row, "id": [1, 2]}).encode(),
        "another sweep's run": lambda: json.dumps({**row, "id": "0123456789ab"}).encode(),
        "overrides forged": lambda: json.dumps({**row, "overrides": ["x=1"]}).encode(),
        "an infinite measure": lambda: lines[1].replace(
            json.dumps(row["measures"]["oscillation_envelope_bar"]), "1e999", 1).encode(),
        "a huge line": lambda: json.dumps({**row, "reason": "x" * (2 << 20)}).encode(),
    }[how]()
    return b"\n".join([lines[0].encode(), bad] + [x.encode() for x in lines[2:]]) + b"\n"


@pytest.mark.parametrize("how", ["not utf-8", "not json", "nested", "measures null",
                                 "a field missing", "a list as id", "another sweep's run",
                                 "overrides forged", "an infinite measure", "a huge line"])
def test_resume_refuses_a_damaged_results_file_by_its_line_and_changes_nothing(
        local_smoke, tmp_path, capsys, how):
    import shutil

    from rig.cli import main
    out = tmp_path / "out"
    shutil.copytree(local_smoke, out)
    lines = (out / "results.jsonl").read_text().splitlines()
    (out / "results.jsonl").write_bytes(_damage(lines, how))
    before = {p: (p.read_bytes(), p.stat().st_mtime_ns) for p in out.rglob("*") if p.is_file()}
    assert main(["sweep", str(SMOKE), "--out", str(out), "--resume", "--no-progress"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "results.jsonl:2: " in err[0] and "Traceback" not in err[0], err
    after = {p: (p.read_bytes(), p.stat().st_mtime_ns) for p in out.rglob("*") if p.is_file()}
    assert after == before


def test_resume_takes_a_torn_last_line_as_the_run_a_kill_cut(local_smoke, tmp_path, capsys):
    """The line a killed sweep was writing (no newline yet) is dropped and that run done
    again; every complete row is kept."""
    import shutil

    from rig.studies.sweep_file import load_sweep
    from rig.studies.sweep_results import read_rows
    out = tmp_path / "out"
    shutil.copytree(local_smoke, out)
    text = (out / "results.jsonl").read_text()
    (out / "results.jsonl").write_text(text + text.splitlines()[0][:40])
    sw, plan = load_sweep(SMOKE)
    assert len(read_rows(out, plan, sw.measures)) == 4


@pytest.mark.parametrize("edit,needle", [
    (lambda t: t.replace('"fault_events"', '"nonsense"'), "'nonsense' is not one of"),
    (lambda t: t.replace("step_10deg.toml", "nope.toml"), "not found"),
    (lambda t: t.replace('"scenario.duration_s=0.5"', '"scenario.duration_s=nan"'), "run 0"),
    (lambda t: t.replace("[20.0, 50.0]", "[20.0, 20.0]"), "same"),
    (lambda t: t.replace("max = 1.0", "maximum = 1.0"), "unknown key"),
    (lambda t: t.replace('"pressure_loop.crossover_hz" = [40.0, 60.0]',
                         '"controller.prefilter" = ["lowpass", "none"]')
     + '[[marks]]\nx = 20.0\ny = 1.0\ncase = "-"\nlabel = "here"\n', "not numeric"),
])
def test_bad_sweep_files_are_one_line(edit, needle, tmp_path):
    sw = tmp_path / "bad.toml"
    sw.write_text(edit(SMOKE.read_text().replace('"../closed_centre_ehps/',
                                                 f'"{ROOT}/config/closed_centre_ehps/')))
    r = rig("sweep", sw, "--out", tmp_path / "o", "--workers", "1", "--no-progress")
    lines = r.stderr.strip().splitlines()
    assert r.returncode == 2 and len(lines) == 1 and needle in lines[0], r.stderr
    assert not (tmp_path / "o").exists()            # refused before anything ran


def test_inspect_a_folder_summarises_every_log(tmp_path, default_replay, capsys):
    import shutil

    from rig.cli import main
    shutil.copy(default_replay[0].path, tmp_path / "a.mcap")
    shutil.copy(default_replay[0].path, tmp_path / "b.mcap")
    (tmp_path / "junk.mcap").write_bytes(b"not a log")
    assert main(["inspect", str(tmp_path), "--json", "--workers", "1"]) == 0
    rows = json.loads(capsys.readouterr().out)
    assert [Path(r["file"]).name for r in rows] == ["a.mcap", "b.mcap", "junk.mcap"]
    assert rows[0]["finished"] and rows[0]["final"] == "running"
    assert "not an MCAP file" in rows[2]["problem"]
