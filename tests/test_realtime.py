"""The loop's real-time set-up and what it must not do to its helpers: the log writer and the
control socket's thread run at normal scheduling and off the loop's CPU whatever
[realtime] says; the log's hand-off never blocks and writes a bounded amount per call; the
clock's busy-wait tail; the spin's cross-field check."""
import json
import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest

from rig.logs import channel as channel_mod
from rig.logs import handoff as handoff_mod
from rig.logs import writer as rl
from rig.logs.reader import read_log
from rig.loop.clock import MonotonicClock

ROOT = Path(__file__).resolve().parents[1]

# run in a child: the set-up pins and raises the calling process, which the test runner
# must not be
PLACEMENT = r"""
import json, os, sys, tempfile
from pathlib import Path
from rig.logs import writer as rl
from rig.logs import handoff as handoff_mod
from rig.logs import channel as channel_mod
from rig.config import RealtimeSection
from rig.bench.control_socket import ControlServer
from rig.bench.requests import OperatorRequests
from rig.loop.realtime import apply_realtime
rl.start_writer()                                   # a writer started before the set-up
before = os.sched_getaffinity(0)
applied, warnings = apply_realtime(RealtimeSection(priority=10, cpu=0))
tmp = Path(tempfile.mkdtemp())
ahead = rl.McapLog(tmp / "a.mcap", [channel_mod.Channel("/x", ("i",))], {})
after = rl.McapLog(tmp / "b.mcap", [channel_mod.Channel("/x", ("i",))], {})   # started after it
server = ControlServer(tmp, OperatorRequests())
import socket
with socket.socket(socket.AF_UNIX) as c:            # a reply: the thread is serving
    c.connect(str(server.path)); c.sendall(b"\xff\n"); assert b"error" in c.recv(4096)
tid = server._thread.native_id
out = {"before": sorted(before), "warnings": warnings,
       "loop": [os.sched_getscheduler(0), sorted(os.sched_getaffinity(0))],
       "writers": [[os.sched_getscheduler(p), sorted(os.sched_getaffinity(p))]
                   for p in (ahead._proc.pid, after._proc.pid)],
       "control": [os.sched_getscheduler(tid), sorted(os.sched_getaffinity(tid))]}
server.close()
ahead.close(); after.close()
print(json.dumps(out))
"""


def fifo_permitted():
    try:
        return subprocess.run(["chrt", "-f", "10", "true"], capture_output=True).returncode == 0
    except FileNotFoundError:
        return False


@pytest.mark.skipif(len(os.sched_getaffinity(0)) < 2, reason="needs two CPUs: one for the "
                    "loop, one for its helpers")
@pytest.mark.skipif(not fifo_permitted(), reason="SCHED_FIFO is not permitted to this user "
                    "(CI runs as root, where it is)")
def test_the_writer_and_the_control_thread_run_normal_and_off_the_loop_s_cpu():
    r = subprocess.run([sys.executable, "-c", PLACEMENT], capture_output=True, text=True,
                       cwd=ROOT, env=dict(os.environ, PYTHONPATH=str(ROOT)), timeout=120)
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    assert out["warnings"] == []
    assert out["loop"] == [os.SCHED_FIFO | os.SCHED_RESET_ON_FORK, [0]]
    others = [c for c in out["before"] if c != 0]
    for sched, cpus in out["writers"] + [out["control"]]:
        assert sched == os.SCHED_OTHER
        assert cpus == others


def test_a_helper_stays_where_it_is_while_the_loop_is_not_pinned(tmp_path):
    """No [realtime] cpu (this process never pinned its loop): nothing is moved, a helper
    keeps the CPUs it had."""
    from rig.loop import realtime
    assert realtime.helper_cpus() is None
    with rl.McapLog(tmp_path / "n.mcap", [channel_mod.Channel("/x", ("i",))], {}) as log:
        assert os.sched_getaffinity(log._proc.pid) == os.sched_getaffinity(0)
        assert os.sched_getscheduler(log._proc.pid) == os.SCHED_OTHER


def test_the_hand_off_never_blocks_and_writes_a_bounded_amount_per_call(tmp_path,
                                                                       monkeypatch):
    """The writer stopped (SIGSTOP: a starved or frozen process): a minute of 1 kHz records
    of a kilobyte each goes in without one call waiting, no call writes more than
    WRITE_PER_CALL, and once the writer runs again every record is in the log, in order."""
    writes = []
    real_write = os.write

    def counted_write(fd, data):
        writes.append(len(data))
        return real_write(fd, data)
    chan = channel_mod.Channel("/x", ("i", "pad"), ("integer", "string"))
    log = rl.McapLog(tmp_path / "h.mcap", [chan], {}, batch_records=250)   # a 0.5 s flush
    pad = "p" * 1000
    n = 60_000
    os.kill(log._proc.pid, signal.SIGSTOP)
    try:
        assert not os.get_blocking(log._fd)
        monkeypatch.setattr(rl.os, "write", counted_write)
        for i in range(n):
            log.record(0, i * 1_000_000, (i, pad))
            log.poll(i * 1e-3)
        # more than the pipe holds is waiting in memory: the writer took none of it
        assert log._pending_bytes > 1 << 20
        monkeypatch.setattr(rl.os, "write", real_write)
    finally:
        os.kill(log._proc.pid, signal.SIGCONT)
    assert writes and max(writes) <= handoff_mod.WRITE_PER_CALL
    log.close()
    rows = read_log(tmp_path / "h.mcap").channels["/x"].payloads
    assert [r["i"] for r in rows] == list(range(n))


def test_a_record_the_hand_off_cannot_pack_goes_pickled_in_its_place(tmp_path):
    """A value MessagePack refuses (an int of 70 bits, which the payload's JSON writes as
    it is) goes pickled and does not reorder the records; a Decimal and a Fraction are
    written as floats, as the payload's encoder always wrote them."""
    from decimal import Decimal
    from fractions import Fraction
    chan = channel_mod.Channel("/x", ("i", "v"))
    odd = {3: Decimal("0.5"), 5: 2 ** 70, 7: Fraction(1, 4)}
    with rl.McapLog(tmp_path / "p.mcap", [chan], {}, batch_records=4) as log:
        for i in range(10):
            log.record(0, i, (i, odd.get(i, i)))
            log.poll()
    rows = read_log(tmp_path / "p.mcap").channels["/x"].payloads
    assert [r["i"] for r in rows] == list(range(10))
    assert [r["v"] for r in rows] == [0, 1, 2, 0.5, 4, 2 ** 70, 6, 0.25, 8, 9]
    assert b'{"i":5,"v":1180591620717411303424}' in raw_payloads(tmp_path / "p.mcap")


def raw_payloads(path):
    """Every message's bytes of a log, joined."""
    from mcap.reader import make_reader
    with open(path, "rb") as fh:
        return b"".join(m.data for _, _, m in make_reader(fh).iter_messages())


@pytest.mark.parametrize("values", [(1,), (1, 2.0, 3.0)])
def test_a_record_of_the_wrong_length_ends_the_log_complete_and_says_where(tmp_path, values):
    """Values fewer or more than the channel's fields (a defect of the loop's side): the
    writer writes no message short of a field nor one with an extra value; it finishes
    the file, complete up to the record before, and the loop's side is told which
    channel."""
    from mcap.reader import make_reader
    chan = channel_mod.Channel("/x", ("i", "v"))
    log = rl.McapLog(tmp_path / "p.mcap", [chan], {}, batch_records=4)
    for i in range(10):
        log.record(0, i, (i, i / 2))
        log.poll()
    log.record(0, 10, values)
    log.record(0, 11, (11, 5.5))
    with pytest.raises(rl.LogWriteError) as err:
        log.close()
    assert f"a record of /x it cannot write ({len(values)} values for 2 fields)" \
        in str(err.value)
    with open(tmp_path / "p.mcap", "rb") as fh:
        assert make_reader(fh).get_summary() is not None          # finished, not cut
    rows = read_log(tmp_path / "p.mcap").channels["/x"].payloads
    assert rows == [{"i": i, "v": i / 2} for i in range(10)]


class FakeTime:
    """A time source that moves 1 us per reading, and a sleep that jumps and is recorded."""

    def __init__(self):
        self.t = 0.0
        self.sleeps = []
        self.readings = 0

    def now(self):
        self.readings += 1
        self.t += 1e-6
        return self.t

    def sleep(self, s):
        self.sleeps.append(s)
        self.t += s


@pytest.mark.parametrize("spin_s", [0.0, 50e-6])
def test_the_clock_sleeps_to_the_spin_tail_and_busy_waits_the_rest(spin_s):
    ft = FakeTime()
    clock = MonotonicClock(spin_s, now=ft.now, sleep=ft.sleep)
    clock.sleep_until(1e-3)
    # slept once, to spin_s before the deadline (read at 1 us)
    assert ft.sleeps == [pytest.approx(1e-3 - spin_s - 1e-6)]
    if spin_s:
        assert ft.t >= 1e-3                       # never returns before the deadline
        assert ft.readings == pytest.approx(1 + spin_s / 1e-6, abs=2)   # it polled the rest
    else:
        assert ft.readings == 1                   # no busy-wait at all
    ft.sleeps.clear()
    clock.sleep_until(ft.t - 1e-3)                # a deadline already past: no sleep
    assert ft.sleeps == []


def test_the_daemon_s_clock_takes_its_spin_from_the_bench():
    """Only a daemon that applies the real-time set-up (`rig run`'s) spins."""
    from rig.bench.daemon import BenchDaemon
    from rig.config import RigSetup, parse_overrides
    setup = RigSetup(ROOT / "config/closed_centre_ehps/bench.toml", None,
                     parse_overrides(["realtime.spin_us=40"]))
    assert BenchDaemon(setup, "/nonexistent/x.mcap", realtime=True).clock.spin_s == \
        pytest.approx(40e-6)
    assert BenchDaemon(setup, "/nonexistent/x.mcap").clock.spin_s == 0.0     # not asked for


@pytest.mark.parametrize("rate, spin, ok", [(1000.0, 250.0, True), (1000.0, 251.0, False),
                                            (500.0, 500.0, True), (500.0, 501.0, False)])
def test_a_spin_over_a_quarter_period_is_refused(rate, spin, ok):
    """On the closed-centre rig's 1 kHz bench and the wheel loader's 500 Hz one (each at the
    rate its DBC's periods say)."""
    from rig.config import RigSetup, parse_overrides
    from rig.errors import RigInputError
    article = "closed_centre_ehps" if rate == 1000.0 else "wheel_loader_osp"
    bench = ROOT / "config" / article / "bench.toml"
    over = parse_overrides([f"loop.rate_hz={rate}", f"realtime.spin_us={spin}"])
    if ok:
        RigSetup(bench, None, over)
        return
    with pytest.raises(RigInputError, match="realtime.spin_us .* quarter"):
        RigSetup(bench, None, over)
