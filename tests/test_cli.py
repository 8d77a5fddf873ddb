"""The CLI: replay and inspect, and bad input refused with one line and exit status 2."""
import json
import os
import signal
import subprocess
import sys
import time

import pytest

from rig.cli import main
from tests.conftest import CONFIG, ROOT, SINE


def run_cli(capsys, *argv):
    code = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return code, out, err


def assert_refused(code, err, *needles):
    assert code == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert "Traceback" not in err
    for n in needles:
        assert n in lines[0], lines[0]


def test_replay_in_the_sweep_mode_and_what_it_refuses(tmp_path, capsys):
    import gc
    a, b = tmp_path / "a.mcap", tmp_path / "b.mcap"
    assert gc.isenabled()
    for out, extra in ((a, ()), (b, ("--sweep-mode",))):
        code, text, _ = run_cli(capsys, "replay", SINE, "--out", out, "--set",
                                "scenario.duration_s=0.3", *extra)
        assert code == 0 and "300 cycles" in text and "lockstep instead" not in text
        assert gc.isenabled()            # the replay's start paused the collector, no more
    from rig.logs.compare import compare
    assert all(diff == 0 for _, diff, _ in compare(a, b).values())
    code, text, _ = run_cli(capsys, "replay", SINE, "--out", tmp_path / "c.mcap",
                            "--sweep-mode", "--set", "scenario.duration_s=0.05", "--set",
                            "plant.sensor_offsets.supply_pressure_pa=2e7")
    assert code == 0 and "the sweep mode ran in lockstep instead: at t = 0.0000 s " \
        "SENSOR_PRESSURE" in text
    for extra, needle in ((("--pace", "1"), "--pace"), (("--live",), "--live"),
                          (("--can-log", tmp_path / "t.blf"), "--can-log")):
        code, _, err = run_cli(capsys, "replay", *([] if "--can-log" in extra else [SINE]),
                               "--out", tmp_path / "d.mcap", "--sweep-mode", *extra)
        assert_refused(code, err, "--sweep-mode", needle)
        assert gc.isenabled()
    assert not (tmp_path / "d.mcap").exists()


def test_replay_then_inspect(tmp_path, capsys):
    out = tmp_path / "r.mcap"
    code, text, _ = run_cli(capsys, "replay", SINE, "--out", out, "--set", "scenario.duration_s=0.5",
                            "--bench", CONFIG / "bench.toml")
    assert code == 0 and "500 cycles" in text and "0 unaccounted" in text
    code, text, _ = run_cli(capsys, "inspect", out)
    assert code == 0
    assert "/rig/sensors" in text and "500" in text and "faults: none" in text
    code, text, _ = run_cli(capsys, "inspect", out, "--json")
    summary = json.loads(text)
    assert summary["finished"] is True
    assert {t["topic"]: t["count"] for t in summary["topics"]}["/can/rx"] == 500
    assert summary["rx_frames_by_id"] == {"0x050": 500, "0x110": 500, "0x111": 500,
                                          "0x112": 500}
    assert summary["loop_timing"]["cycles"] == 500
    csv_path = tmp_path / "s.csv"
    code, _, _ = run_cli(capsys, "inspect", out, "--csv", "sensors", "-o", csv_path)
    lines = csv_path.read_text().splitlines()
    assert code == 0 and lines[0].startswith("log_time_s,cycle,torsion_bar_torque_nm")
    assert len(lines) == 501
    png = tmp_path / "p.png"
    code, _, _ = run_cli(capsys, "inspect", out, "--plot", "sensors.load_pressure_bar",
                         "controller.reference_load_pressure_bar", "-o", png)
    assert code == 0 and png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_unknown_plot_signal_is_refused(default_replay, capsys):
    code, _, err = run_cli(capsys, "inspect", default_replay[0].path, "--plot", "sensors.nope",
                           "-o", "x.png")
    assert_refused(code, err, "has no field 'nope'")


def _bench(config_copy, old, new):
    p = config_copy / "bench.toml"
    text = p.read_text()
    assert old in text
    p.write_text(text.replace(old, new, 1))
    return p


def test_broken_dbc(config_copy, tmp_path, capsys):
    (config_copy / "closed_centre_ehps.dbc").write_text("BO_ 272 SENSOR_STEERING: 8 PLANT\n SG_ broken :: x\n")
    code, _, err = run_cli(capsys, "replay", SINE, "--out", tmp_path / "x.mcap",
                           "--bench", config_copy / "bench.toml")
    assert_refused(code, err, "closed_centre_ehps.dbc", "cannot parse DBC")


def test_unknown_config_key(config_copy, tmp_path, capsys):
    bench = _bench(config_copy, "[controller]\n", "[controller]\nprefiltre = \"none\"\n")
    code, _, err = run_cli(capsys, "replay", SINE, "--out", tmp_path / "x.mcap", "--bench", bench)
    assert_refused(code, err, "bench.toml", "unknown key 'controller.prefiltre'")


def test_unknown_key_from_set(tmp_path, capsys):
    code, _, err = run_cli(capsys, "replay", SINE, "--out", tmp_path / "x.mcap",
                           "--set", "loop.rate=2000")
    assert_refused(code, err, "--set loop.rate", "unknown key 'loop.rate'")


def test_wrong_type(config_copy, tmp_path, capsys):
    bench = _bench(config_copy, "bitrate = 1000000", 'bitrate = "1M"')
    code, _, err = run_cli(capsys, "replay", SINE, "--out", tmp_path / "x.mcap", "--bench", bench)
    assert_refused(code, err, "bench.toml", "can.bitrate", "valid integer")


def test_wrong_type_from_set(tmp_path, capsys):
    code, _, err = run_cli(capsys, "replay", SINE, "--out", tmp_path / "x.mcap",
                           "--set", "controller.prefilter_break_hz=fast")
    assert_refused(code, err, "--set controller.prefilter_break_hz", "valid number")


def test_out_of_range_value(config_copy, tmp_path, capsys):
    bench = _bench(config_copy, "mean_pressure_offset_bar = 50.0", "mean_pressure_offset_bar = -5")
    code, _, err = run_cli(capsys, "replay", SINE, "--out", tmp_path / "x.mcap", "--bench", bench)
    assert_refused(code, err, "bench.toml", "controller.mean_pressure_offset_bar",
                   "greater than or equal to 0")


def test_unknown_choice(tmp_path, capsys):
    code, _, err = run_cli(capsys, "replay", SINE, "--out", tmp_path / "x.mcap",
                           "--set", "controller.prefilter=butterworth")
    assert_refused(code, err, "--set controller.prefilter", "'none', 'lowpass' or 'open_centre'")


def test_bus_load_over_80_percent_is_refused_with_the_figure(tmp_path, capsys):
    code, _, err = run_cli(capsys, "replay", SINE, "--out", tmp_path / "x.mcap",
                           "--set", "can.bitrate=500000")
    assert_refused(code, err, "--set can.bitrate", "bus load 136.3 %", "exceeds 80 %")


def test_missing_scenario_file(tmp_path, capsys):
    code, _, err = run_cli(capsys, "replay", tmp_path / "nope.toml", "--out", tmp_path / "x.mcap")
    assert_refused(code, err, "nope.toml", "file not found")


def test_bad_scenario_table(tmp_path, capsys):
    sc = tmp_path / "t.toml"
    sc.write_text((CONFIG / "scenarios/table_example.toml").read_text())
    (tmp_path / "table_example.csv").write_text("time_s,angle_deg\n0,0\n1,abc\n")
    code, _, err = run_cli(capsys, "replay", sc, "--out", tmp_path / "x.mcap")
    assert_refused(code, err, "table_example.csv", "line 3: not a number")


def test_not_an_mcap_file(tmp_path, capsys):
    p = tmp_path / "junk.mcap"
    p.write_bytes(os.urandom(4096))
    code, _, err = run_cli(capsys, "inspect", p)
    assert_refused(code, err, "junk.mcap", "not an MCAP file")


def test_corrupt_mcap_chunk(default_replay, tmp_path, capsys):
    from mcap.reader import make_reader
    with open(default_replay[0].path, "rb") as fh:
        chunks = make_reader(fh).get_summary().chunk_indexes
        fh.seek(0)
        data = bytearray(fh.read())
    chunk = chunks[len(chunks) // 2]
    mid = chunk.chunk_start_offset + chunk.chunk_length // 2     # inside compressed records
    data[mid:mid + 64] = bytes(64)
    p = tmp_path / "corrupt.mcap"
    p.write_bytes(bytes(data))
    # what that chunk held, counted by the mcap library on the undamaged file
    from io import BytesIO

    from mcap.data_stream import ReadDataStream
    from mcap.records import Chunk, Message
    from mcap.stream_reader import breakup_chunk
    original = open(default_replay[0].path, "rb").read()
    body = original[chunk.chunk_start_offset + 9:chunk.chunk_start_offset + chunk.chunk_length]
    held = sum(isinstance(r, Message)
               for r in breakup_chunk(Chunk.read(ReadDataStream(BytesIO(body)))))
    with open(default_replay[0].path, "rb") as fh:
        total = sum(1 for _ in make_reader(fh).iter_messages())
    code, text, err = run_cli(capsys, "inspect", p, "--json")
    assert code == 0
    warning = err.strip().splitlines()
    assert len(warning) == 1 and f"byte {chunk.chunk_start_offset}" in warning[0], err
    summary = json.loads(text)
    assert summary["finished"] is False
    assert summary["damage"] == [{"offset": chunk.chunk_start_offset,
                                  "bytes": chunk.chunk_length,
                                  "problem": summary["damage"][0]["problem"]}]
    assert held > 0 and summary["messages"] == total - held


def test_truncated_mcap_before_any_data(default_replay, tmp_path, capsys):
    p = tmp_path / "cut.mcap"
    p.write_bytes(open(default_replay[0].path, "rb").read()[:40])
    code, _, err = run_cli(capsys, "inspect", p)
    assert_refused(code, err, "cut.mcap")


@pytest.mark.parametrize("fraction", [0.3, 0.5, 0.77, 0.95, 0.999])
def test_truncated_log_is_read_as_far_as_complete(default_replay, tmp_path, capsys, fraction):
    full = open(default_replay[0].path, "rb").read()
    p = tmp_path / "cut.mcap"
    p.write_bytes(full[: int(len(full) * fraction)])
    code, text, err = run_cli(capsys, "inspect", p, "--json")
    assert code == 0, err
    s = json.loads(text)
    assert code == 0 and s["finished"] is False
    n = {t["topic"]: t["count"] for t in s["topics"]}["/rig/sensors"]
    assert 0 < n <= 6000


def test_log_of_a_killed_writer_is_unfinished_but_readable(tmp_path):
    """SIGKILL the writer process while a run is logging: what it flushed stays readable."""
    from rig.config.tables import LogSection
    from rig.logs.channel import Channel
    from rig.logs.reader import read_log
    from rig.logs.writer import McapLog
    chan = Channel("/x", ("i", "v"))
    # the shortest flush interval a bench may set: the writer flushes its chunk at once
    log = McapLog(tmp_path / "k.mcap", [chan], {}, LogSection(flush_interval_s=1e-6),
                  batch_records=100)
    for i in range(5000):
        log.record(0, i * 1000, (i, 0.5 * i))
    log.flush()
    # await (bounded, no fixed sleep) the writer's first flushed chunks on disk
    deadline = time.monotonic() + 30
    path = tmp_path / "k.mcap"
    while (not path.exists() or path.stat().st_size < 20000) and time.monotonic() < deadline:
        os.sched_yield()
    log._proc.send_signal(signal.SIGKILL)
    log._proc.wait()
    log._proc = None
    rl = read_log(tmp_path / "k.mcap")
    assert not rl.finished
    assert rl.channels["/x"].count > 0
    rows = rl.channels["/x"].payloads
    assert [r["i"] for r in rows] == list(range(len(rows)))     # a prefix, in order


def test_a_writer_started_ahead_writes_where_the_log_was_opened(tmp_path, monkeypatch):
    """`rig replay` starts its writer before its imports; that writer may be older than a
    change of directory, and must still write where the log was opened."""
    from rig.logs import channel as channel_mod
    from rig.logs import writer as rl
    from rig.logs.reader import read_log
    rl.start_writer()
    assert len(rl._SPARE) == 1
    monkeypatch.chdir(tmp_path)
    with rl.McapLog("rel.mcap", [channel_mod.Channel("/x", ("i",))], {}) as log:
        assert not rl._SPARE            # the log took the writer started ahead
        for i in range(10):
            log.record(0, i, (i,))
    assert [r["i"] for r in read_log(tmp_path / "rel.mcap").channels["/x"].payloads] == \
        list(range(10))


def test_a_writer_started_ahead_that_no_log_takes_ends_quietly():
    from rig.logs.writer import _spawn_writer
    proc = _spawn_writer()
    proc.stdin.close()
    assert proc.wait(timeout=60) == 0
    assert proc.stdout.read() == b""
    proc.stdout.close()


def test_batches_keep_their_values_and_a_cut_one_is_the_end():
    import io
    import math
    import struct

    import numpy as np

    from rig.logs.handoff import batch_frame, frame, pack_records, read_frame
    rng = np.random.default_rng(3)
    floats = [float(v) for v in rng.standard_normal(200) * 10.0 ** rng.integers(-12, 12, 200)]
    plain = [(0, 5, tuple(floats) + (1, -0.0, 1e-300, "x", True, None)),
             (1, 6, ([(0x101, "ab", True, "")],))]
    odd = [(0, 7, (np.int64(3), np.float32(0.5), np.float64(0.25), float("nan"), np.bool_(1),
                   np.float32(0.1), np.array([np.float32(0.1), 2], dtype=np.float32)))]
    unpackable = [(0, 8, (2 ** 70, "x"))]
    heads = [frame(x)[0][:1] for x in (plain, odd, unpackable, None)]
    assert heads == [b"M", b"M", b"P", b"P"]
    stream = io.BytesIO(b"".join(frame(plain) + frame(odd) + frame(unpackable) + frame(None)))
    got = read_frame(stream)
    # tuples come back as lists; every double bit for bit, -0.0 included
    assert [(i, t, list(v)) for i, t, v in got[:1]] == [(0, 5, list(plain[0][2]))]
    assert struct.pack(f"<{len(floats)}d", *got[0][2][:len(floats)]) == \
        struct.pack(f"<{len(floats)}d", *floats)
    assert math.copysign(1.0, got[0][2][len(floats) + 1]) == -1.0
    assert got[1] == [1, 6, [[[0x101, "ab", True, ""]]]]
    got = read_frame(stream)
    # NumPy scalars as the Python numbers they hold; NaN as itself (CDR writes it so)
    assert got[0][2][:3] == [3, 0.5, 0.25] and math.isnan(got[0][2][3])
    assert got[0][2][4] is True
    # a float32 in its own shortest digits (as orjson wrote it), not the double it widens to
    assert got[0][2][5:] == [0.1, [0.1, 2.0]]
    assert read_frame(stream) == unpackable
    assert read_frame(stream) is None
    with pytest.raises(EOFError):
        read_frame(stream)
    cut = b"".join(frame(plain))[:-3]                  # a parent killed mid-write
    with pytest.raises(EOFError):
        read_frame(io.BytesIO(cut))
    # a batch of cycles of every array-head size (1, 3 and 5 bytes in MessagePack)
    cycles = [[(k, j, (float(j),)) for j in range(n)] for k, n in
              enumerate((1, 15, 16, 300, 65535, 65536))]
    head, body = batch_frame([pack_records(c) for c in cycles], sum(map(len, cycles)))
    assert read_frame(io.BytesIO(head + body)) == \
        [[i, t, list(v)] for c in cycles for i, t, v in c]


def test_console_script_prints_one_line_no_traceback(tmp_path):
    exe = os.path.join(os.path.dirname(sys.executable), "rig")
    r = subprocess.run([exe, "inspect", str(tmp_path / "missing.mcap")], capture_output=True,
                       text=True, cwd=ROOT)
    assert r.returncode == 2
    assert r.stderr.strip().count("\n") == 0 and "log file not found" in r.stderr


def test_articles_lists_every_article_folder(capsys):
    from rig.config import SHIPPED_CONFIG
    code, out, _ = run_cli(capsys, "articles", "--json")
    rows = json.loads(out)
    folders = sorted(p.parent.name for p in SHIPPED_CONFIG.glob("*/bench.toml"))
    assert code == 0 and [r["article"] for r in rows] == folders
    cc = next(r for r in rows if r["article"] == "closed_centre_ehps")
    assert "sine_25deg" in cc["scenarios"] and cc["bus_load_percent"] == 68.1
    code, out, _ = run_cli(capsys, "articles")
    assert code == 0 and len(out.strip().splitlines()) == len(folders)


def test_replay_takes_the_article_of_the_scenario_folder(tmp_path, capsys):
    out = tmp_path / "r.mcap"
    code, text, err = run_cli(capsys, "replay", SINE, "--out", out, "--set",
                              "scenario.duration_s=0.05")
    assert code == 0, err
    from rig.logs.reader import read_log
    assert read_log(out).metadata["rig.run"]["article"] == "closed_centre_ehps"


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_a_stop_signal_ends_a_replay_cleanly(tmp_path, sig):
    """Ctrl-C or a SIGTERM during a replay: exit 128 + the signal, one line and no
    traceback, no partial file and no lock left, and the final name never written."""
    import subprocess
    import sys
    from pathlib import Path
    scenario = tmp_path / "long.toml"
    text = (CONFIG / "scenarios" / "sine_25deg.toml").read_text()
    scenario.write_text("\n".join("duration_s = 600.0" if line.startswith("duration_s")
                                  else line for line in text.splitlines()) + "\n")
    out = tmp_path / "stopped.mcap"
    proc = subprocess.Popen([str(Path(sys.executable).with_name("rig")), "replay", str(scenario),
                             "--bench", str(CONFIG / "bench.toml"), "--out", str(out)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    partial = tmp_path / "stopped.partial.mcap"
    deadline = time.monotonic() + 120           # await (bounded) the replay under way
    while not (partial.exists() and partial.stat().st_size > 100_000):
        assert time.monotonic() < deadline and proc.poll() is None, proc.stderr.read()
        os.sched_yield()
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 128 + sig, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and f"stopped by {signal.Signals(sig).name}" in lines[0], err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["long.toml"]


def test_version_is_the_installed_distribution_s(capsys):
    """Looked up only when asked for (the parser no longer reads the package metadata for
    every command), and what the metadata says."""
    from importlib.metadata import version
    with pytest.raises(SystemExit) as stop:
        main(["--version"])
    out, _ = capsys.readouterr()
    assert stop.value.code == 0 and out == f"rig (ehps-rig) {version('ehps-rig')}\n"


def test_the_command_line_keeps_numpy_to_one_thread_and_pydantic_to_no_plugins():
    """OpenBLAS would start a thread for each further core that spins beside the log writer,
    and pydantic would look through every distribution's entry points: the command line's
    process asks for neither, before NumPy is imported, and a user's own setting stands."""
    env = {k: v for k, v in os.environ.items() if k not in (
        "OPENBLAS_NUM_THREADS", "GOTO_NUM_THREADS", "OMP_NUM_THREADS", "PYDANTIC_DISABLE_PLUGINS")}
    code = ("import os, rig.cli, numpy; print(len(os.listdir('/proc/self/task')),"
            " os.environ.get('OPENBLAS_NUM_THREADS', '-'),"
            " os.environ.get('PYDANTIC_DISABLE_PLUGINS', '-'))")
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, env=env, check=True,
                         capture_output=True, text=True).stdout.split()
    assert out == ["1", "1", "__all__"]
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, check=True,
                         env={**env, "OPENBLAS_NUM_THREADS": "2", "PYDANTIC_DISABLE_PLUGINS": ""},
                         capture_output=True, text=True).stdout.split()
    assert out[1:] == ["2"]           # "" split away: the user's empty setting kept
    cores = len(os.sched_getaffinity(0))      # OpenBLAS starts no more threads than these
    for name in ("OMP_NUM_THREADS", "GOTO_NUM_THREADS"):     # OpenBLAS reads these too
        out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, check=True,
                             env={**env, name: "2"}, capture_output=True, text=True).stdout.split()
        assert out[:2] == [str(min(2, cores)), "-"], name
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, check=True,   # "" is unset
                         env={**env, "OMP_NUM_THREADS": ""}, capture_output=True,
                         text=True).stdout.split()
    assert out[:2] == ["1", "1"]
