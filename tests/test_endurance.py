"""Endurance logs: the bench daemon's log split into a sequence of files (`[log]
split_every_s`, `split_bytes`), each complete and readable alone (the mcap library and the
rig's own reader), every cycle in exactly one of them, in order; read as one run by its
run's path (inspect, export); and a run killed in the middle leaves every earlier file
complete."""
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from mcap.reader import make_reader

from rig.logs.reader import _read_file, read_log, segments
from tests.conftest import ROOT
from tests.test_operator import bench

RIG = str(Path(sys.executable).with_name("rig"))


def cycles_of(path):
    """The sensor cycles in one file, read by the mcap library (not the rig's reader)."""
    out = []
    with open(path, "rb") as fh:
        reader = make_reader(fh)
        summary = reader.get_summary()
        assert summary is not None and summary.statistics.message_count > 0, path
        for _schema, _channel, msg in reader.iter_messages(topics=["/rig/sensors"]):
            out.append(json.loads(msg.data)["cycle"])
    return out


def check_sequence(base, n_min):
    files = segments(base)
    assert len(files) >= n_min, files
    assert [f.name for f in files] == [f"{base.stem}-{i:04d}.mcap" for i in range(len(files))]
    every = []
    for i, f in enumerate(files):
        log = _read_file(f)
        assert log.finished, (f, log.stop_reason)
        assert "bench.toml" in log.metadata["rig.config"]
        assert log.metadata["rig.segment"] == {"run": base.name, "index": str(i)}
        c = cycles_of(f)
        assert c == sorted(c) and c, f
        if every:
            assert c[0] == every[-1] + 1, (f, c[0], every[-1])      # no gap, no duplicate
        every += c
    assert every == list(range(every[0], every[0] + len(every)))
    return files, every


def test_a_lockstep_run_split_by_time_has_every_cycle_once_and_reads_as_one(tmp_path):
    summary, log, _ = bench(tmp_path, duration=3.3, auto_enable=True,
                            **{"log.split_every_s": 1.0, "scenario.duration_s": 4.0})
    base = Path(summary.path)
    assert not base.exists()
    files, every = check_sequence(base, 4)
    assert len(files) == 4                  # 0-1, 1-2, 2-3, 3-3.3 s (and the safe cycles)
    # read as one run by its run's path: the files joined
    assert log.finished and log.metadata["rig.segments"]["files"] == "4"
    assert [p["cycle"] for p in log.topic("/rig/sensors").payloads] == every
    assert log.channels["/rig/sensors"].count == len(every)
    # each file spans its second of log time
    for _i, f in enumerate(files[:-1]):
        t = _read_file(f).channels["/rig/sensors"].times_ns
        assert (t[-1] - t[0]) * 1e-9 == pytest.approx(1.0, abs=0.01)
    r = subprocess.run([RIG, "inspect", str(base), "--json"], capture_output=True, text=True,
                       cwd=ROOT)
    assert r.returncode == 0, r.stderr
    s = json.loads(r.stdout)
    assert s["finished"] and {t["topic"]: t["count"] for t in s["topics"]}["/rig/sensors"] \
        == len(every)
    r = subprocess.run([RIG, "export", str(base), str(tmp_path / "run.blf"), "--json"],
                       capture_output=True, text=True, cwd=ROOT)
    assert r.returncode == 0, r.stderr
    frames = sum(len(p["items"]) for topic in ("/can/rx", "/can/tx")
                 for p in log.topic(topic).payloads)
    assert json.loads(r.stdout)["frames"] == frames
    r = subprocess.run([RIG, "inspect", str(tmp_path)], capture_output=True, text=True,
                       cwd=ROOT)
    assert r.returncode == 0, r.stderr
    assert r.stdout.count(base.name) == 1 and "-0001.mcap" not in r.stdout, r.stdout


def test_a_run_split_by_size(tmp_path):
    summary, _, _ = bench(tmp_path, duration=5.0, auto_enable=True,
                          **{"log.split_bytes": 1 << 20, "scenario.duration_s": 6.0})
    files, _ = check_sequence(Path(summary.path), 2)
    for f in files[:-1]:
        # a file closes at the first batch boundary past the size: over it by a batch
        assert (1 << 20) <= f.stat().st_size < (1 << 20) + (512 << 10), f


def test_too_small_a_split_is_refused(tmp_path):
    for key, value, needle in (("log.split_every_s", "0.5", "less than a second"),
                               ("log.split_bytes", "1000", "1 MiB")):
        r = subprocess.run([RIG, "run", "--sim-plant", "--set", f"{key}={value}",
                            "--log-dir", str(tmp_path)], capture_output=True, text=True,
                           cwd=ROOT, timeout=60)
        assert r.returncode == 2 and r.stderr.startswith(f"rig: --set {key}"), r.stderr
        assert needle in r.stderr and len(r.stderr.strip().splitlines()) == 1


@pytest.mark.real_clock
def test_a_killed_run_leaves_every_earlier_file_complete(tmp_path):
    from tests.test_daemon_process import RELAXED
    proc = subprocess.Popen([RIG, "run", "--sim-plant", "--log-dir", str(tmp_path), *RELAXED,
                             "--set", "log.split_every_s=1.0", "--set",
                             "log.flush_interval_s=0.1"], cwd=ROOT,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True)
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and proc.poll() is None:
        third = list(tmp_path.glob("rig-*-0002.mcap"))
        if third and third[0].stat().st_size > 50_000:
            break
        os.sched_yield()
    else:
        raise AssertionError("no third file: " + (proc.stderr.read() if proc.poll() else ""))
    os.killpg(proc.pid, signal.SIGKILL)              # the daemon and its log writer
    proc.communicate()
    base = third[0].with_name(third[0].name.replace("-0002.mcap", ".mcap"))
    files = segments(base)
    assert len(files) == 3
    every = []
    for f in files[:2]:                              # finished before the kill: complete
        assert _read_file(f).finished
        every += cycles_of(f)
    last = _read_file(files[2])                      # the open one: readable, unfinished
    assert not last.finished and last.channels["/rig/sensors"].count > 0
    run = read_log(base)
    assert not run.finished and files[2].name in run.stop_reason
    got = [p["cycle"] for p in run.topic("/rig/sensors").payloads]
    assert got[:len(every)] == every and got == list(range(got[0], got[0] + len(got)))


def _tmpfs(size):
    import shutil
    if os.geteuid() != 0 or not shutil.which("unshare"):
        return None, "needs root and unshare for a small file system of its own"
    r = subprocess.run(["unshare", "-m", "sh", "-c", "mount -t tmpfs -o size=1m tmpfs /mnt"],
                       capture_output=True)
    return (None, "unshare -m / mount is not permitted here") if r.returncode else (size, None)


@pytest.mark.real_clock
def test_too_little_disk_is_refused_and_a_filling_disk_stops_the_run_cleanly(tmp_path):
    """A 24 MiB file system of the test's own (tmpfs in a mount namespace): asked for an
    hour of room, the daemon refuses to start (one line, exit 2, nothing written); with a
    stop margin of 23 MiB it runs until it has written about 1 MiB (some 5 s of its 6 s
    scenario), then goes safe and stops, every file of the log complete and readable."""
    from tests.test_daemon_process import RELAXED
    size, why = _tmpfs("24m")
    if why:
        pytest.skip(why)
    mnt = tmp_path / "disk"
    mnt.mkdir()
    run = f"{RIG} run --sim-plant --log-dir {mnt} {' '.join(RELAXED)} --set log.split_every_s=1.0"
    # (mode 0755: a tmpfs is mounted 1777, writable by everyone, and the daemon keeps its
    # control socket out of such a folder)
    script = (f"set -e; mount -t tmpfs -o size={size},mode=0755 tmpfs {mnt}; "
              f"{run} > {tmp_path}/refused.txt 2>&1 || echo $? > {tmp_path}/refused.rc; "
              f"ls {mnt} > {tmp_path}/after_refusal.txt; "
              f"{run} --set log.min_free_s=1 --set log.stop_free_bytes={23 << 20} "
              f"--set log.flush_interval_s=0.1 > {tmp_path}/full.txt 2>&1 "
              f"|| echo $? > {tmp_path}/full.rc; "
              f"mkdir {tmp_path}/kept; cp {mnt}/*.mcap {tmp_path}/kept/")
    r = subprocess.run(["unshare", "-m", "bash", "-c", script], cwd=ROOT, capture_output=True,
                       text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    refused = (tmp_path / "refused.txt").read_text().strip().splitlines()
    assert (tmp_path / "refused.rc").read_text().strip() == "2"
    assert len(refused) == 1 and refused[0].startswith(f"rig: {mnt}: "), refused
    assert "log.min_free_s asks for 1 h" in refused[0]
    assert (tmp_path / "after_refusal.txt").read_text().strip() == ""
    full = (tmp_path / "full.txt").read_text()
    assert (tmp_path / "full.rc").read_text().strip() == "2", full
    assert "disk nearly full" in full and "the rig was put safe" in full, full
    kept = sorted((tmp_path / "kept").glob("*.mcap"))
    assert kept
    for f in kept:
        assert _read_file(f).finished, f                 # every file complete
    base = kept[0].with_name(kept[0].name.replace("-0000.mcap", ".mcap"))
    log = read_log(base)
    written = sum(f.stat().st_size for f in kept)
    assert 512 << 10 < written < 2 << 20, written
    assert log.finished and log.channels["/rig/sensors"].count > 1000
    # the rig was put safe (the daemon's summary; the cycles after the writer stopped, the
    # trip among them, are not in the log: it ends at the writer's last flush)
    assert "final state safe" in full, full


def test_a_split_log_s_file_names_are_made_and_read_by_one_pair_of_functions(tmp_path):
    """segment_path names the files (the writer), segment_of reads a name back (the reader,
    rig inspect of a folder): inverse of each other, in a folder whose name has a dot, and
    nothing else is taken for a file of a run."""
    from rig.logs.writer_process import segment_of, segment_path
    run = tmp_path / "bench.v2" / "rig-20261217-101500.mcap"
    for i in (0, 7, 9999):
        name = segment_path(run, i)
        assert Path(name).parent == run.parent
        assert Path(name).name == f"rig-20261217-101500-{i:04d}.mcap"
        assert segment_of(name) == (run, i)
    for other in ("rig-20261217-101500.mcap", "rig-x-123.mcap", "rig-x-12345.mcap",
                  "-0001.mcap", "rig-x-00a1.mcap", "rig-x-\u0661\u0662\u0663\u0664.mcap"):
        assert segment_of(tmp_path / other) is None, other


@pytest.fixture(scope="module")
def two_runs(tmp_path_factory):
    """Two split runs of 2.3 s in folders of their own (files of 1 s): a run and another."""
    out = []
    for name in ("a", "b"):
        d = tmp_path_factory.mktemp(name)
        summary, _, _ = bench(d, duration=2.3, auto_enable=True,
                              **{"log.split_every_s": 1.0, "scenario.duration_s": 3.0})
        base = Path(summary.path)
        out.append((base, segments(base)))
    return out


def _assembled(tmp_path, files):
    """A folder holding `files` (source paths) under the names of one run's files."""
    run = tmp_path / "rig-20261222-090000.mcap"
    tmp_path.mkdir()
    for i, f in enumerate(files):
        shutil.copyfile(f, tmp_path / f"{run.stem}-{i:04d}.mcap")
    return run


def test_a_split_run_with_a_file_missing_is_read_with_the_gap_reported(two_runs, tmp_path,
                                                                         capsys):
    """A run whose middle file is gone (deleted, a disk that lost it) is read: both
    readers give the other files' messages, in order, and say which file is missing and
    the log times it leaves empty; the log is not finished. rig inspect warns of it."""
    import numpy as np

    from rig.cli import main
    from rig.logs.columns import open_log
    (a, files), _ = two_runs
    folder = tmp_path / "run"
    folder.mkdir()
    for f in (files[0], files[2]):
        shutil.copyfile(f, folder / f.name)
    run = folder / a.name
    whole = open_log(a).read("/rig/sensors")
    kept = [open_log(f).read("/rig/sensors") for f in (files[0], files[2])]
    for log in (read_log(run), open_log(run)):
        assert not log.finished
        gap = [d for d in log.damage if "missing" in d]
        assert len(gap) == 1 and gap[0]["missing"] == "0001", log.damage
        assert gap[0]["file"] == files[2].name
        assert (gap[0]["from_ns"], gap[0]["to_ns"]) == (
            max(t.last_ns for t in open_log(files[0]).topics.values() if t.last_ns),
            min(t.first_ns for t in open_log(files[2]).topics.values()
                if t.first_ns is not None))
    t = open_log(run).read("/rig/sensors").t_ns
    assert np.array_equal(t, np.concatenate([k.t_ns for k in kept]))
    assert read_log(run).channels["/rig/sensors"].times_ns == list(t)
    assert 0 < len(t) < len(whole.t_ns)
    assert main(["inspect", str(run), "--json"]) == 0
    out = capsys.readouterr()
    assert json.loads(out.out)["finished"] is False
    assert "files 0001" not in out.err and "file 0001 of the run missing" in out.err


def test_a_split_run_exports_as_one_parquet_dataset(two_runs, tmp_path):
    """The Parquet archive of a split run: a file a topic holding every file's messages in
    order, the same as the run read whole."""
    pq = pytest.importorskip("pyarrow.parquet")
    from rig.logs.export import export
    (a, files), _ = two_runs
    export(a, tmp_path / "run.parquet")
    whole = read_log(a)
    table = pq.read_table(tmp_path / "run.parquet" / "sensors.parquet")
    assert table.column("log_time_ns").to_pylist() == whole.channels["/rig/sensors"].times_ns
    assert sum(_read_file(f).channels["/rig/sensors"].count for f in files) == table.num_rows
    assert table.column("load_pressure_pa").to_pylist() == [
        p["load_pressure_pa"] for p in whole.channels["/rig/sensors"].payloads]


def test_a_split_run_is_the_files_that_say_they_are_it(two_runs, tmp_path):
    """A run's files are read by what they say of themselves (rig.segment: the run's name
    and their place in it; rig.run: the same run), not by their names: copies of its own
    files under another run's name, a file of another run, a copy of file 1 saved as
    file 0 and a file that is no rig log are each refused, naming the file."""
    from rig.errors import RigInputError
    (a, a_files), (b, b_files) = two_runs
    assert len(a_files) == len(b_files) == 3
    assert read_log(a).metadata["rig.segments"]["files"] == "3"        # the run itself
    cases = [
        ("renamed", a_files, f"rig-20261222-090000-0000.mcap says it is file '0' of "
                             f"'{a.name}', not file 0 of rig-20261222-090000.mcap"),
    ]
    for label, files, needle in cases:
        with pytest.raises(RigInputError) as info:
            read_log(_assembled(tmp_path / label, files))
        assert needle in str(info.value), str(info.value)
    # within one run's own names: a file of another run, file 1 as file 0, not a rig log
    for label, index, source, needle in (
            ("another", 1, b_files[1], "is another run's (its rig.run differs"),
            ("shifted", 0, a_files[1], "says it is file '1' of"),
            ("foreign", 2, None, "is not a segment of a rig run (no rig.segment metadata)")):
        d = tmp_path / label
        d.mkdir()
        for f in a_files:
            shutil.copyfile(f, d / f.name)
        target = d / a_files[index].name
        if source is None:
            from mcap.writer import Writer
            with open(target, "wb") as fh:
                w = Writer(fh)             # another program's log: a channel, a message
                w.start(profile="", library="not the rig")
                sid = w.register_schema("T", "jsonschema", b'{"type": "object"}')
                cid = w.register_channel("/rig/sensors", "json", sid)
                w.add_message(cid, 2_500_000_000, b'{"x": 1}', 2_500_000_000)
                w.finish()
        else:
            shutil.copyfile(source, target)
            if label == "another":          # its own name, so that only its run tells
                _rename_segment(target, a.name, index)
        with pytest.raises(RigInputError) as info:
            read_log(d / a.name)
        assert needle in str(info.value) and target.name in str(info.value), str(info.value)


def _rename_segment(path, run_name, index):
    """Rewrite a file's rig.segment to say it is file `index` of run_name (as a file copied
    from another run and renamed by hand would not: this is the harder case, a forged
    name), keeping everything else: through the mcap library's reader and writer."""
    from mcap.reader import make_reader
    from mcap.writer import Writer
    with open(path, "rb") as fh:
        data = fh.read()
    import io
    reader = make_reader(io.BytesIO(data))
    meta = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
    meta["rig.segment"] = {"run": run_name, "index": str(index)}
    reader = make_reader(io.BytesIO(data))
    with open(path, "wb") as out:
        w = Writer(out)
        w.start(profile="", library="test")
        schemas, channels = {}, {}
        for schema, channel, message in reader.iter_messages(log_time_order=False):
            if schema.id not in schemas:
                schemas[schema.id] = w.register_schema(schema.name, schema.encoding,
                                                       schema.data)
            if channel.id not in channels:
                channels[channel.id] = w.register_channel(channel.topic,
                                                          channel.message_encoding,
                                                          schemas[schema.id])
            w.add_message(channels[channel.id], message.log_time, message.data,
                          message.publish_time)
        for name, m in meta.items():
            w.add_metadata(name, m)
        w.finish()
