"""`rig export` round trips (python-can's readers, asammdf) and the open-loop replay of an
exported trace. Expected frames and signals are taken from the MCAP log directly and
decoded with cantools, independently of the exporter's own code."""
import csv
import json
import xml.etree.ElementTree as ET

import can
import cantools
import numpy as np
import pytest

from rig.errors import RigInputError
from rig.open_loop import open_loop_replay
from rig.replay import replay
from tests.conftest import make_setup
from tools.logs.export import export
from tools.logs.mcap_log import read_log

FRAME_FORMATS = {            # suffix: timestamp resolution of the format (s)
    "blf": 1e-9,             # python-can writes BLF objects with 1 ns time stamps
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


def test_mf4_signals_units_and_bus_logging(run, tmp_path):
    from asammdf import MDF
    d, log_path, log, db, expected = run
    out = d / "run.mf4"
    export(log_path, out)
    want = _decoded_by_message(db, expected)
    mdf = MDF(str(out), process_bus_logging=False)
    try:
        # the rig's decoded groups: one per DBC message, named after it, DBC units
        groups = {g.channel_group.acq_name: i for i, g in enumerate(mdf.groups)}
        for name, (t, sigs) in want.items():
            gi = groups[name]
            for sname, values in sigs.items():
                s = mdf.get(sname, group=gi)
                unit = db.get_message_by_name(name).get_signal_by_name(sname).unit or ""
                assert s.unit == unit
                np.testing.assert_array_equal(s.samples, values)
                np.testing.assert_allclose(s.timestamps, t, atol=1e-9)
        comment = db.get_message_by_name("SENSOR_PRESSURE").get_signal_by_name(
            "supply_pressure").comment
        assert comment and mdf.get("supply_pressure", group=groups["SENSOR_PRESSURE"]).comment \
            == comment
        # the run's metadata: the header comment and the configuration attached
        text = ET.fromstring(mdf.header.comment).find("TX").text      # MDF4's HDcomment
        assert json.loads(text)["rig.run"]["kind"] == "replay"
        names = [a.file_name for a in mdf.attachments]
        assert "rig_config.json" in [str(n) for n in names]
        # the raw frames: asammdf decodes the bus logging with the DBC to the same signals
        dbc = tmp_path / "rig.dbc"
        dbc.write_text(log.metadata["rig.config"]["dbc"], encoding="cp1252")
        decoded = mdf.extract_bus_logging({"CAN": [(str(dbc), 0)]})
        for name, (t, sigs) in want.items():
            message = db.get_message_by_name(name)
            for sname, values in sigs.items():
                if message.get_signal_by_name(sname).choices:    # asammdf gives the text:
                    s = decoded.get(f"{name}.{sname}", raw=True)  # compare the raw value
                    values = np.array([db.decode_message(fid, data, scaling=False,
                                                         decode_choices=False)[sname]
                                       for _, fid, data, _ in expected
                                       if fid == message.frame_id], dtype=float)
                else:
                    s = decoded.get(f"{name}.{sname}")
                np.testing.assert_array_equal(s.samples.astype(float), values)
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
    code = ("import sys; from rig.cli import _keep_out_mdf; _keep_out_mdf(sys.argv[1:]); "
            "import can.io.mf4 as m; print(m.asammdf is not None)")
    for argv, has in ((["replay", "x.toml", "--out", "y.mcap"], "False"),
                      (["export", "a.mcap", "b.mf4"], "True"),
                      (["replay", "--can-log", "t.mf4", "--out", "y.mcap"], "True")):
        out = subprocess.run([sys.executable, "-c", code] + argv, capture_output=True,
                             text=True, check=True).stdout.strip()
        assert out == has, argv
