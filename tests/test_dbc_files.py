"""Every shipped DBC (and the new-article template's) carries the attributes Vector's and
ASAM's tools read: BusType, VFrameFormat and CANFD_BRS on CAN FD frames, GenMsgCycleTime on
every frame, GenMsgSendType, GenSigStartValue at each command's safe value.

Each file is read by two independent parsers, cantools and canmatrix, and what they read is
compared frame by frame with what the bench file that names the DBC says, read here with
tomllib alone: the loop's rate (an every-cycle frame's period), the commands' safe values.
A round trip through canmatrix's DBC writer reads back the same, and still loads in the
rig. The rig's own checks (rig.canbus.codec, rig.config) refuse a DBC that disagrees."""
import logging
import math
import tomllib

import cantools
import pytest

from rig.canbus.codec import UNIT_TO_SI, RigCodec
from rig.config import RigSetup, parse_overrides
from rig.errors import RigInputError
from tests.conftest import ROOT

TEMPLATE = ROOT / "rig" / "config" / "article_template"


def _benches():
    """(bench label, DBC text, rate Hz, {command: safe SI}) for each shipped bench file and
    the template's, the DBC as the bench names it."""
    out = []
    for bench in sorted(ROOT.glob("config/*/bench*.toml")):
        cfg = tomllib.loads(bench.read_text())
        out.append((f"{bench.parent.name}/{bench.name}",
                    (bench.parent / cfg["dbc"]).read_text(encoding="cp1252"), cfg))
    cfg = tomllib.loads((TEMPLATE / "bench.toml.tmpl").read_text().replace("@NAME@", "x"))
    out.append(("template", (TEMPLATE / "dbc.tmpl").read_text().replace("@NAME@", "x"), cfg))
    return [(label, text, float(cfg["loop"]["rate_hz"]),
             {c["name"]: float(c["safe"]) for c in cfg["article"]["commands"]})
            for label, text, cfg in out]


BENCHES = _benches()
IDS = [b[0] for b in BENCHES]


def _every_cycle_ids(db):
    return {m.frame_id for m in db.messages
            if "RigEveryCycle" in m.dbc.attributes and m.dbc.attributes["RigEveryCycle"].value}


def _si_key(signal):
    suffix, _ = UNIT_TO_SI[signal.unit or ""]
    return f"{signal.name}_{suffix}" if suffix else signal.name


def _canmatrix(path):
    import canmatrix.formats
    logging.getLogger("canmatrix").setLevel(logging.ERROR)
    return canmatrix.formats.loadp_flat(str(path))


def check_with_cantools(text, rate_hz, safe):
    db = cantools.database.load_string(text, database_format="dbc", strict=True)
    fd = any(m.length > 8 for m in db.messages)
    assert db.dbc.attributes["BusType"].value == ("CAN FD" if fd else "CAN")
    every = _every_cycle_ids(db)
    assert every, "no frame goes every cycle"
    starts = {}
    for m in db.messages:
        assert m.is_fd == (m.length > 8), m.name
        if m.is_fd:
            brs = db.dbc.attribute_definitions["CANFD_BRS"]
            assert brs.choices[m.dbc.attributes["CANFD_BRS"].value] == "1", m.name
        assert m.send_type == "Cyclic", m.name
        if m.frame_id in every:
            assert m.cycle_time == pytest.approx(1000.0 / rate_hz, rel=1e-12), m.name
        else:
            assert m.cycle_time > 0 and (m.cycle_time * rate_hz / 1000.0) % 1.0 == 0.0, m.name
        if "RIG" in m.senders:
            for s in m.signals:
                if _si_key(s) in safe:
                    starts[_si_key(s)] = s.initial * UNIT_TO_SI[s.unit][1]
    assert starts.keys() == safe.keys()
    for name, value in safe.items():
        assert math.isclose(starts[name], value, abs_tol=1e-12), name
    return db


def check_with_canmatrix(path, cantools_db):
    """canmatrix's reading of the same file, frame by frame against cantools'."""
    db = _canmatrix(path)
    by_id = {m.frame_id: m for m in cantools_db.messages}
    assert sorted(f.arbitration_id.id for f in db.frames) == sorted(by_id)
    if not any(m.is_fd for m in cantools_db.messages):
        # (canmatrix 1.2's parser reads no global string with a space: "CAN FD" is lost;
        # it infers an FD bus from its frames instead)
        assert db.attributes["BusType"] == "CAN"
    else:
        assert db.contains_fd
    for f in db.frames:
        m = by_id[f.arbitration_id.id]
        assert f.is_fd == m.is_fd, f.name
        assert f.attribute("GenMsgSendType", db) == "Cyclic", f.name
        if f.is_fd:
            assert str(f.attribute("CANFD_BRS", db)) == "1", f.name
        # as written (its cycle_time property truncates to whole milliseconds)
        assert float(f.attributes["GenMsgCycleTime"]) == pytest.approx(m.cycle_time), f.name
        for s in f.signals:
            expected = m.get_signal_by_name(s.name).initial
            if expected is not None:
                assert float(s.initial_value) == pytest.approx(expected), (f.name, s.name)


@pytest.mark.parametrize("label, text, rate_hz, safe", BENCHES, ids=IDS)
def test_every_dbc_says_what_bus_tools_read(label, text, rate_hz, safe, tmp_path):
    path = tmp_path / "rig.dbc"
    path.write_text(text, encoding="cp1252")
    db = check_with_cantools(text, rate_hz, safe)
    check_with_canmatrix(path, db)


@pytest.mark.parametrize("label, text, rate_hz, safe", BENCHES, ids=IDS)
def test_a_round_trip_through_canmatrix_reads_back_the_same(label, text, rate_hz, safe,
                                                            tmp_path):
    import canmatrix.formats
    src = tmp_path / "rig.dbc"
    src.write_text(text, encoding="cp1252")
    back = tmp_path / "back.dbc"
    canmatrix.formats.dumpp({"": _canmatrix(src)}, str(back), "dbc")
    written = back.read_bytes().decode("cp1252")
    db = check_with_cantools(written, rate_hz, safe)
    check_with_canmatrix(back, db)
    # and the rig reads the written file as it reads its own
    original, again = RigCodec(src), RigCodec(back)
    assert [(f.name, f.frame_id, f.length, f.is_fd, f.bitrate_switch, f.cycle_time_s,
             f.every_cycle, f.signals, f.start_values) for f in again.frames] == \
        [(f.name, f.frame_id, f.length, f.is_fd, f.bitrate_switch, f.cycle_time_s,
          f.every_cycle, f.signals, f.start_values) for f in original.frames]


# --- the rig's checks --------------------------------------------------------------------
FD_DBC = ROOT / "config" / "closed_centre_ehps" / "closed_centre_ehps_fd.dbc"
CC_DBC = ROOT / "config" / "closed_centre_ehps" / "closed_centre_ehps.dbc"


def edited(tmp_path, source, old, new):
    text = source.read_text()
    assert text.count(old) == 1, old
    p = tmp_path / source.name
    p.write_text(text.replace(old, new))
    return p


@pytest.mark.parametrize("old, new, needle", [
    ('BA_ "VFrameFormat" BO_ 272 14;\n', "",
     "SENSOR_ALL has 16 bytes but is not flagged CAN FD"),
    ('BA_ "VFrameFormat" BO_ 272 14;', 'BA_ "VFrameFormat" BO_ 272 0;',
     "SENSOR_ALL has 16 bytes but is not flagged CAN FD"),
    ('BA_ "GenMsgSendType" BO_ 1280 0;', 'BA_ "GenMsgSendType" BO_ 1280 0;\n'
     'BA_ "VFrameFormat" BO_ 1280 14;', "RIG_STATUS is flagged CAN FD with 8 bytes"),
    ('BA_ "CANFD_BRS" BO_ 512 1;', 'BA_ "CANFD_BRS" BO_ 512 0;',
     "COMMAND_ALL: CANFD_BRS is 0"),
    ('BA_DEF_DEF_ "CANFD_BRS" "1";', 'BA_DEF_DEF_ "CANFD_BRS" "0";\n'
     'BA_ "VFrameFormat" BO_ 1280 0;', None),            # the default 0, each frame says 1
    ('BA_ "BusType" "CAN FD";', 'BA_ "BusType" "CAN";',
     "frame SENSOR_ALL is a CAN FD frame on a bus whose BusType is 'CAN'"),
    ('BA_ "BusType" "CAN FD";\n', "", "the DBC has no BusType"),
    ('BA_ "BusType" "CAN FD";', 'BA_ "BusType" "FlexRay";', "has BusType 'FlexRay'"),
    ('BA_ "GenMsgSendType" BO_ 512 0;', 'BA_ "GenMsgSendType" BO_ 512 1;',
     "COMMAND_ALL has GenMsgSendType 'Spontaneous'"),
    ('BA_ "GenMsgSendType" BO_ 512 0;\n', "", "COMMAND_ALL has GenMsgSendType 'NoMsgSendType'"),
])
def test_the_codec_refuses_a_frame_format_bus_tools_would_misread(tmp_path, old, new, needle):
    p = edited(tmp_path, FD_DBC, old, new)
    if needle is None:
        assert {f.name: f.bitrate_switch for f in RigCodec(p).frames} == {
            "BENCH_SAFETY": False, "SENSOR_ALL": True, "COMMAND_ALL": True,
            "RIG_STATUS": False}
        return
    with pytest.raises(RigInputError) as info:
        RigCodec(p)
    assert needle in str(info.value), str(info.value)


def setup_with(dbc, bench="bench.toml", *sets):
    return RigSetup(ROOT / "config" / "closed_centre_ehps" / bench, None,
                    parse_overrides([f'dbc="{dbc}"', *sets]))


@pytest.mark.parametrize("old, new, needle", [
    ('BA_ "GenMsgCycleTime" BO_ 273 1;', 'BA_ "GenMsgCycleTime" BO_ 273 2;',
     "frame SENSOR_PRESSURE goes every loop cycle (RigEveryCycle) but its GenMsgCycleTime is "
     "2 ms, and the loop's period at 1000 Hz is 1 ms"),
    ('BA_ "GenSigStartValue" SG_ 512 right_meter_out_valve 4000;',
     'BA_ "GenSigStartValue" SG_ 512 right_meter_out_valve 3999;',
     "signal COMMAND_ASSIST.right_meter_out_valve: GenSigStartValue is 99.975 %, but the "
     "command's safe value is 100 %"),
    ('BA_ "GenSigStartValue" SG_ 513 load_valve 0;', 'BA_ "GenSigStartValue" SG_ 513 load_valve 1;',
     "GenSigStartValue is 0.005 %, but the command's safe value is 0 %"),
    ('BA_ "GenSigStartValue" SG_ 512 right_meter_out_valve 4000;\n', "",
     "signal COMMAND_ASSIST.right_meter_out_valve: no GenSigStartValue"),
])
def test_the_bench_refuses_a_dbc_that_disagrees_with_it(tmp_path, old, new, needle):
    p = edited(tmp_path, CC_DBC, old, new)
    with pytest.raises(RigInputError) as info:
        setup_with(p)
    assert needle in str(info.value), str(info.value)
    setup_with(CC_DBC)                                   # the shipped one loads


@pytest.mark.parametrize("status_ms", ["100.1", "0.1"])
def test_a_frame_between_whole_loop_periods_is_refused(tmp_path, status_ms):
    """The FD bench's 5 kHz loop (0.2 ms): RIG_STATUS at 100.1 ms (500.5 periods) or 0.1 ms
    (faster than the loop) is a period the rig cannot keep."""
    p = edited(tmp_path, FD_DBC, 'BA_ "GenMsgCycleTime" BO_ 1280 100;',
               f'BA_ "GenMsgCycleTime" BO_ 1280 {status_ms};')
    with pytest.raises(RigInputError, match=f"frame RIG_STATUS: GenMsgCycleTime {status_ms} "
                                            f"ms is not a whole number of loop periods"):
        setup_with(p, "bench_fd.toml")


def test_a_rate_the_dbc_does_not_say_is_refused_naming_the_option():
    with pytest.raises(RigInputError) as info:
        setup_with(CC_DBC, "bench.toml", "loop.rate_hz=2000")
    assert str(info.value).startswith("--set loop.rate_hz: frame BENCH_SAFETY goes every "
                                      "loop cycle"), str(info.value)
    # the FD bench at its 5 kHz: 0.2 ms, which the FD file writes as a FLOAT
    s = setup_with(FD_DBC, "bench_fd.toml")
    assert {f.name: f.cycle_time_s for f in s.codec.frames} == {
        "BENCH_SAFETY": 1e-3, "SENSOR_ALL": pytest.approx(2e-4),
        "COMMAND_ALL": pytest.approx(2e-4), "RIG_STATUS": 0.1}


def test_an_fd_frame_must_say_its_bit_rate_switch(tmp_path):
    """No CANFD_BRS in the file at all: the FD frames are refused (a tool's default may be
    either), naming the first."""
    p = tmp_path / "no_brs.dbc"
    p.write_text("\n".join(line for line in FD_DBC.read_text().splitlines()
                           if "CANFD_BRS" not in line) + "\n")
    with pytest.raises(RigInputError, match="frame SENSOR_ALL: has no CANFD_BRS"):
        RigCodec(p)
