"""`rig export` round trips (python-can's readers, asammdf) and the open-loop replay of an
exported trace. Expected frames and signals are taken from the MCAP log directly and
decoded with cantools, independently of the exporter's own code."""
import csv
import json
import xml.etree.ElementTree as ET
from datetime import UTC

import can
import cantools
import numpy as np
import pytest

from rig.errors import RigInputError
from rig.logs.export import export
from rig.logs.reader import read_log
from rig.sim.open_loop import open_loop_replay
from rig.sim.replay import replay
from tests.conftest import make_setup

FRAME_FORMATS = {            # suffix: timestamp resolution of the format (s)
    "blf": 5e-7,             # 1 ns objects, but python-can's float time of a 2026 date
    #                          holds 0.24 us: a frame's time is within half a microsecond
    "asc": 1e-6,             # "%.6f" s
    "log": 1e-6,             # candump: (seconds.microseconds)
    "trc": 1e-6,             # PCAN TRC 2.1: milliseconds with 3 decimals
}


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    d = tmp_path_factory.mktemp("export")
    log_path = d / "run.mcap"
    replay(make_setup(**{"scenario.duration_s": 1.5}), log_path)
    log = read_log(log_path)
    db = cantools.database.load_string(log.metadata["rig.config"]["dbc"], database_format="dbc")
    expected = []          # (t_s, id, data, is_rx), a cycle's received frames first
    for topic, is_rx in (("/can/rx", True), ("/can/tx", False)):
        for t_ns, p in zip(*log.rows(topic)):
            for item in p["items"]:
                expected.append((t_ns, 0 if is_rx else 1, item["id"], bytes.fromhex(item["data"]),
                                 is_rx))
    expected.sort(key=lambda e: (e[0], e[1]))
    expected = [(t * 1e-9, fid, data, rx) for t, _, fid, data, rx in expected]
    return d, log_path, log, db, expected


@pytest.mark.parametrize("suffix", sorted(FRAME_FORMATS))
def test_frames_read_back_with_python_can(run, suffix):
    d, log_path, _, _, expected = run
    out = d / f"trace.{suffix}"
    summary = export(log_path, out)
    assert summary["frames"] == len(expected) > 5000
    back = list(can.LogReader(str(out)))
    assert len(back) == len(expected)
    t0_back, t0 = back[0].timestamp, expected[0][0]
    worst = 0.0
    for m, (t, fid, data, is_rx) in zip(back, expected):
        assert (m.arbitration_id, bytes(m.data), m.is_rx) == (fid, data, is_rx)
        assert not m.is_extended_id
        worst = max(worst, abs((m.timestamp - t0_back) - (t - t0)))
    # relative to the trace's start, within the format's resolution (and under 1 us)
    assert worst <= max(FRAME_FORMATS[suffix], 1e-9) + 1e-9


def _decoded_by_message(db, expected):
    """{message name: (t array, {signal: values})} decoded with cantools."""
    out = {}
    for m in db.messages:
        rows = [(t, db.decode_message(m.frame_id, data, decode_choices=False))
                for t, fid, data, _ in expected if fid == m.frame_id]
        if rows:
            out[m.name] = (np.array([t for t, _ in rows]),
                           {s.name: np.array([r[s.name] for _, r in rows], dtype=float)
                            for s in m.signals})
    return out


def mf4_attachment(mdf, name):
    """The JSON attachment `name` of an open MDF, as asammdf extracts it."""
    names = [str(a.file_name) for a in mdf.attachments]
    assert name in names, names
    data, _path, _md5 = mdf.extract_attachment(names.index(name))
    return json.loads(data)


def test_mf4_signals_units_and_bus_logging(run, tmp_path):
    from asammdf import MDF
    d, log_path, log, db, expected = run
    out = d / "run.mf4"
    export(log_path, out)
    want = _decoded_by_message(db, expected)
    mdf = MDF(str(out))         # as a user opens it: the bus logging decoded with its DBC
    try:
        # every DBC signal once (by name alone), the values cantools decodes
        for name, (_t, sigs) in want.items():
            message = db.get_message_by_name(name)
            for sname, values in sigs.items():
                if sname in ("alive_counter", "crc8"):
                    continue                 # in every frame: the group names them apart
                s = mdf.get(sname, raw=bool(message.get_signal_by_name(sname).choices))
                if message.get_signal_by_name(sname).choices:
                    values = np.array([db.decode_message(fid, data, scaling=False,
                                                         decode_choices=False)[sname]
                                       for _, fid, data, _ in expected
                                       if fid == message.frame_id], dtype=float)
                np.testing.assert_array_equal(s.samples.astype(float), values)
        # every numeric channel the rig logged, as TOPIC.FIELD with its SI unit
        for topic in ("/rig/sensors", "/rig/commands", "/rig/controller", "/rig/loop_timing",
                      "/plant/truth"):
            ch = log.channels[topic]
            short = topic.rsplit("/", 1)[1]
            for f in ch.fields:
                s = mdf.get(f"{short}.{f}", raw=True)
                np.testing.assert_array_equal(
                    s.samples, np.array([np.nan if p[f] is None else p[f] for p in ch.payloads],
                                        dtype=float))
        assert mdf.get("sensors.torsion_bar_torque_nm").unit == "N m"
        assert mdf.get("controller.kc_hat_right_m3_s_pa").unit == "m^3/(s Pa)"
        assert mdf.get("loop_timing.compute_s").unit == "s"
        # the header's start: the run's wall-clock start (to the second the format keeps)
        from datetime import datetime
        start = datetime.fromisoformat(log.metadata["rig.run"]["start_utc"])
        assert abs((mdf.header.start_time - start).total_seconds()) < 1.0
        # the run's metadata where MDF tools show it (a replay names no unit or operator)
        assert mdf.header.project == "closed_centre_ehps"
        assert mdf.header.author == "" and mdf.header.subject == ""
        text = ET.fromstring(mdf.header.comment).find("TX").text      # MDF4's HDcomment
        assert text.startswith("ehps-rig replay of closed_centre_ehps, started 20")
        record = mf4_attachment(mdf, "rig_run.json")
        assert record["rig.run"] == log.metadata["rig.run"]
        assert record["rig.versions"] == log.metadata["rig.versions"]
        assert mf4_attachment(mdf, "rig_config.json")["dbc"] == log.metadata["rig.config"]["dbc"]
    finally:
        mdf.close()
    # and python-can reads the bus logging back frame for frame
    back = list(can.LogReader(str(out)))
    assert [(m.arbitration_id, bytes(m.data), m.is_rx) for m in back] == \
        [(fid, data, rx) for _, fid, data, rx in expected]


def test_csv_of_chosen_topics(run):
    d, log_path, log, _, _ = run
    out = d / "sc.csv"
    export(log_path, out, topics=["sensors", "/rig/commands"])
    with open(out, newline="") as fh:
        rows = list(csv.reader(fh))
    head = rows[0]
    assert head[0] == "log_time_s" and "/rig/sensors.supply_pressure_pa" in head
    assert "/rig/commands.load_valve_frac" in head
    times, payloads = log.rows("/rig/sensors")
    assert len(rows) - 1 == len(times)
    i = head.index("/rig/sensors.supply_pressure_pa")
    assert [float(r[i]) for r in rows[1:]] == [p["supply_pressure_pa"] for p in payloads]


def test_open_loop_replay_of_an_exported_trace_reproduces_the_commands(run):
    d, log_path, log, _, expected = run
    trace = d / "trace_ol.blf"
    export(log_path, trace)
    out = d / "open_loop.mcap"
    r = open_loop_replay(make_setup(scenario=None), trace, out)
    sent = sum(1 for e in expected if not e[3])
    assert r.recorded_commands == r.compared == r.identical == sent
    assert r.max_difference == {}
    ol = read_log(out)
    assert ol.rows("/can/tx") == log.rows("/can/tx")
    assert ol.rows("/rig/commands") == log.rows("/rig/commands")
    # what was commanded then is in the log beside it
    assert ol.rows("/trace/tx") == log.rows("/can/tx")
    # a controller change shows as differences, named by signal
    changed = open_loop_replay(make_setup(scenario=None, **{"controller.prefilter": "lowpass"}),
                               trace, d / "changed.mcap")
    assert changed.identical < changed.compared == sent
    assert changed.max_difference["right_meter_in_valve_frac"] > 0.01


def test_bad_exports_and_traces_are_one_line(run, tmp_path):
    _, log_path, _, _, _ = run
    with pytest.raises(RigInputError, match="unknown export format"):
        export(log_path, tmp_path / "x.pdf")
    with pytest.raises(RigInputError, match="only for a .csv"):
        export(log_path, tmp_path / "x.blf", topics=["sensors"])
    with pytest.raises(RigInputError, match="no topic"):
        export(log_path, tmp_path / "x.csv", topics=["nope"])
    assert list(tmp_path.iterdir()) == []
    setup = make_setup(scenario=None)
    with pytest.raises(RigInputError, match="trace file not found"):
        open_loop_replay(setup, tmp_path / "none.blf", tmp_path / "o.mcap")
    with pytest.raises(RigInputError, match="a trace is one of"):
        open_loop_replay(setup, log_path, tmp_path / "o.mcap")
    bad = tmp_path / "bad.blf"
    bad.write_bytes(b"LOGG" + bytes(range(200)))
    with pytest.raises(RigInputError, match="cannot read the trace|no frames"):
        open_loop_replay(setup, bad, tmp_path / "o.mcap")
    assert not (tmp_path / "o.mcap").exists()


def test_commands_without_mdf_keep_asammdf_out_of_python_can():
    """`rig replay` and the others start a third of a second faster without asammdf, which
    python-can imports for MF4; `rig export` and an open-loop replay keep it."""
    import subprocess
    import sys
    code = ("import sys; from rig.cli.process import _keep_out_mdf; _keep_out_mdf(sys.argv[1:]); "
            "import can.io.mf4 as m; print(m.asammdf is not None)")
    for argv, has in ((["replay", "x.toml", "--out", "y.mcap"], "False"),
                      (["export", "a.mcap", "b.mf4"], "True"),
                      (["replay", "--can-log", "t.mf4", "--out", "y.mcap"], "True")):
        out = subprocess.run([sys.executable, "-c", code] + argv, capture_output=True,
                             text=True, check=True).stdout.strip()
        assert out == has, argv


# --- CAN FD logs and real dates ----------------------------------------------------------
@pytest.fixture(scope="module")
def fd_run(tmp_path_factory):
    from rig.config import RigSetup
    from tests.conftest import CONFIG, SINE
    d = tmp_path_factory.mktemp("export_fd")
    setup = RigSetup(CONFIG / "bench_fd.toml", SINE, {("scenario", "duration_s"): 0.2})
    log_path = d / "fd.mcap"
    replay(setup, log_path)
    log = read_log(log_path)
    expected = sorted(((t, 0 if rx else 1, it["id"], bytes.fromhex(it["data"]), rx)
                       for topic, rx in (("/can/rx", True), ("/can/tx", False))
                       for t, p in zip(*log.rows(topic)) for it in p["items"]),
                      key=lambda e: (e[0], e[1]))
    return d, log_path, [(fid, data, rx) for _, _, fid, data, rx in expected]


@pytest.mark.parametrize("suffix", ["blf", "asc", "log", "mf4"])
def test_a_can_fd_log_exports_every_frame_to_the_formats_that_carry_fd(fd_run, suffix):
    d, log_path, expected = fd_run
    out = d / f"fd.{suffix}"
    summary = export(log_path, out)
    assert any(len(data) > 8 for _, data, _ in expected)
    assert summary["frames"] == len(expected)
    back = list(can.LogReader(str(out)))
    assert [(m.arbitration_id, bytes(m.data), m.is_rx) for m in back] == expected
    assert all(m.is_fd == (len(m.data) > 8) or m.is_fd for m in back)


def test_a_can_fd_log_is_refused_by_trc_before_anything_is_written(fd_run):
    d, log_path, expected = fd_run
    out = d / "fd.trc"
    with pytest.raises(RigInputError, match="TRC cannot carry CAN FD"):
        export(log_path, out)
    assert not out.exists() and not list(d.glob("*partial*"))


@pytest.mark.parametrize("suffix", ["asc", "blf", "trc"])
def test_exports_carry_the_run_s_real_start_date(run, suffix):
    from datetime import datetime
    d, log_path, log, _, _ = run
    start = datetime.fromisoformat(log.metadata["rig.run"]["start_utc"])
    out = d / f"dated.{suffix}"
    export(log_path, out)
    reader = can.ASCReader(str(out), relative_timestamp=False) if suffix == "asc" \
        else can.LogReader(str(out))
    first = next(iter(reader)).timestamp
    # the first frame is the plant's, at the run's start (ASC's header keeps milliseconds)
    assert abs(first - start.timestamp()) < 0.002
    if suffix == "asc":
        line = out.read_text().splitlines()[0]
        assert line.startswith("date ") and str(start.astimezone().year) in line
    assert datetime.fromtimestamp(first, UTC).year == start.year >= 2026


def test_asc_header_keeps_the_milliseconds_of_its_start(tmp_path):
    """python-can's own ASC writer writes 9 ms as ".9" (read back as 900 ms); the rig's
    export pads it: a start 9 ms into a second reads back 9 ms into it."""
    from rig.logs.export import write_frames
    t0 = 1797480786.009
    msgs = [can.Message(timestamp=t0 + 0.001 * k, arbitration_id=0x110, data=bytes(8),
                        is_extended_id=False, is_rx=True, channel=0) for k in range(3)]
    out = tmp_path / "t.asc"
    write_frames(msgs, out)
    assert ".009 " in out.read_text().splitlines()[3]           # Begin Triggerblock ...
    back = list(can.ASCReader(str(out), relative_timestamp=False))
    assert [round(m.timestamp - t0, 6) for m in back] == [0.0, 0.001, 0.002]
