"""The CDR encoding of the log's numeric channels (`[log] encoding = "cdr"`): the same run
logged in JSON and in CDR reads back to the same payloads, an independent CDR decoder
(mcap-ros2-support, ROS 2's message definitions) reads the rig's messages to the same
values, inspect and the CSV export give the same tables, and hostile CDR (a short message,
a nested definition) is counted or listed, never a crash. The JSON encoding's messages are
the objects their fields say, every double read back bit for bit by Python's own json."""
import math
import struct
import subprocess
import sys
from pathlib import Path

import pytest

from rig.logs.channels import WALL_CLOCK_FIELDS
from rig.logs.reader import cdr_decoder, read_log
from tests.conftest import ROOT

RIG = str(Path(sys.executable).with_name("rig"))
STEP = ROOT / "config/closed_centre_ehps/scenarios/step_10deg.toml"
WALL_CLOCK = WALL_CLOCK_FIELDS        # not reproducible: compute times, event dates


@pytest.fixture(scope="module")
def pair(tmp_path_factory):
    d = tmp_path_factory.mktemp("enc")
    for enc in ("json", "cdr"):
        r = subprocess.run([RIG, "replay", str(STEP), "--out", str(d / f"{enc}.mcap"),
                            "--no-progress", "--set", "scenario.duration_s=0.5",
                            "--set", f'log.encoding="{enc}"'], cwd=ROOT, capture_output=True,
                           text=True)
        assert r.returncode == 0, r.stderr
    return d, read_log(d / "json.mcap"), read_log(d / "cdr.mcap")


def _strip(payloads, topic):
    drop = WALL_CLOCK.get(topic, ())
    return [{k: v for k, v in p.items() if k not in drop} for p in payloads]


def test_the_same_run_reads_back_the_same_in_both_encodings(pair):
    _, j, c = pair
    assert set(j.channels) == set(c.channels)
    binary = {"/rig/sensors", "/rig/commands", "/rig/controller", "/rig/loop_timing",
              "/plant/truth"}
    for topic, cj in j.channels.items():
        cc = c.channels[topic]
        assert cc.encoding == ("cdr" if topic in binary else "json"), topic
        assert cj.times_ns == cc.times_ns
        assert len(cj.payloads) == (500 if topic not in ("/rig/events", "/rig/log")
                                    else len(cc.payloads))
        assert _strip(cj.payloads, topic) == _strip(cc.payloads, topic), topic
        assert cc.fields == cj.fields and cc.malformed == 0
        # the integers stay integers (cycle, state), the rest doubles bit for bit
        if "cycle" in cc.fields:
            assert type(cc.payloads[0]["cycle"]) is int
    # the configuration, but for the encoding asked for (in bench.toml and the overrides)
    def same(log):
        return {k: v for k, v in log.metadata["rig.config"].items()
                            if k not in ("bench.toml", "overrides")}
    assert same(c) == same(j) and '"encoding":"cdr"' in c.metadata["rig.config"]["bench.toml"]


def test_an_independent_cdr_decoder_reads_the_rigs_messages(pair):
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory
    d, _, c = pair
    factory = DecoderFactory()
    checked = 0
    with open(d / "cdr.mcap", "rb") as fh:
        for schema, channel, msg in make_reader(fh).iter_messages():
            if channel.message_encoding != "cdr":
                continue
            assert schema.encoding == "ros2msg" and schema.name.startswith("ehps_rig/msg/")
            decoded = factory.decoder_for("cdr", schema)(msg.data)
            ours = c.channels[channel.topic].payloads[msg.sequence - 1]
            for k, v in ours.items():
                theirs = getattr(decoded, k)
                # a non-finite value reads as None in the rig, as it is in JSON logs
                assert (not math.isfinite(theirs)) if v is None else theirs == v, \
                    (channel.topic, k, v, theirs)
            checked += 1
    assert checked == 5 * 500


def test_inspect_and_the_csv_export_are_the_same_for_both(pair):
    d, _, _ = pair
    out = {}
    for enc in ("json", "cdr"):
        r = subprocess.run([RIG, "inspect", str(d / f"{enc}.mcap"), "--csv", "sensors"],
                           cwd=ROOT, capture_output=True, text=True)
        assert r.returncode == 0, r.stderr
        out[enc] = r.stdout
        r = subprocess.run([RIG, "export", str(d / f"{enc}.mcap"), str(d / f"{enc}.blf")],
                           cwd=ROOT, capture_output=True, text=True)
        assert r.returncode == 0, r.stderr
    assert out["json"] == out["cdr"] and out["json"].count("\n") == 501
    assert (d / "json.blf").stat().st_size > 0


def test_the_decoder_against_hand_packed_cdr():
    """Alignment from the header's end (an int32 then a float64: 4 bytes of padding), the
    header checked, the length exact, non-finite values as None (as JSON logs write them),
    and definitions that are not flat primitives refused."""
    names, dec = cdr_decoder("int32 a  # a comment\n\nfloat64 b\nuint8 c\n")
    assert names == ("a", "b", "c")
    data = b"\x00\x01\x00\x00" + struct.pack("<i4xdB", -7, 2.5, 200)
    assert dec(data) == {"a": -7, "b": 2.5, "c": 200}
    assert dec(data[:-1]) is None and dec(data + b"\x00") is None
    assert dec(b"\x01\x00\x00\x00" + data[4:]) is None              # big-endian CDR
    assert dec(b"\x00\x01\x00\x00" + struct.pack("<i4xdB", 1, math.inf, 0))["b"] is None
    for bad in ("string s\n", "float64[] xs\n", "geometry_msgs/Point p\n", "float64 a\nint8 a\n",
                "", "float64\n", "float64 1x\n"):
        assert cdr_decoder(bad) is None, bad


def test_hostile_cdr_in_a_log_is_counted_or_listed(tmp_path):
    from mcap.writer import Writer
    path = tmp_path / "foreign.mcap"
    with open(path, "wb") as fh:
        w = Writer(fh)
        w.start()
        flat = w.register_schema("x/msg/Flat", "ros2msg", b"float64 v\n")
        nested = w.register_schema("x/msg/Nested", "ros2msg", b"geometry_msgs/Point p\n")
        a = w.register_channel("/flat", "cdr", flat)
        b = w.register_channel("/nested", "cdr", nested)
        w.add_message(a, 1, b"\x00\x01\x00\x00" + struct.pack("<d", 1.0), 1)
        w.add_message(a, 2, b"\x00\x01\x00", 2)                          # cut short
        w.add_message(b, 3, b"\x00\x01\x00\x00" + bytes(24), 3)
        w.finish()
    log = read_log(path)
    assert log.channels["/flat"].payloads == [{"v": 1.0}]
    assert log.channels["/flat"].malformed == 1
    assert not log.channels["/nested"].decodable and log.channels["/nested"].count == 1
    r = subprocess.run([RIG, "inspect", str(path)], cwd=ROOT, capture_output=True, text=True)
    assert r.returncode == 0 and "/nested" in r.stdout and "not decoded" in r.stdout, r.stderr


@pytest.mark.parametrize("encoding", ["json", "cdr"])
def test_a_non_finite_value_is_logged_not_the_end_of_the_log(tmp_path, encoding):
    """A NaN or an infinity in a record (a sensor's decode gone wrong, a diverged state):
    the log keeps it and every record after it. CDR carries the double as it is; JSON, which
    has no such number, writes null. (The hand-off once turned a NaN into null on the way,
    and CDR's packing of the null ended the writer, the log lost to its first chunk.)"""
    from mcap.reader import make_reader

    from rig.config.tables import LogSection
    from rig.logs.channel import Channel
    from rig.logs.writer import McapLog
    path = tmp_path / f"{encoding}.mcap"
    odd = [float("nan"), float("inf"), -float("inf")]
    with McapLog(path, [Channel("/x", ("i", "v"), ("integer", "number"))], {},
                 LogSection(encoding=encoding), batch_records=4) as log:
        for i in range(10):
            log.record(0, i, (i, odd[i - 3] if 3 <= i < 6 else i / 2))
            log.poll()
    with open(path, "rb") as fh:
        data = [m.data for _, _, m in make_reader(fh).iter_messages()]
    assert len(data) == 10
    if encoding == "cdr":
        values = [struct.unpack("<qd", d[4:])[1] for d in data]
        assert math.isnan(values[3]) and values[4:6] == [math.inf, -math.inf]
    else:
        assert data[3] == b'{"i":3,"v":null}' and data[5] == b'{"i":5,"v":null}'
    rows = read_log(path).channels["/x"].payloads
    assert [r["i"] for r in rows] == list(range(10))
    assert [rows[i]["v"] for i in (0, 6, 9)] == [0.0, 3.0, 4.5]


def test_json_messages_are_their_fields_in_order_and_every_double_exact():
    """Each message is the JSON object of its channel's fields in their order (any field
    name, not only identifiers), read back by Python's own json module: every double bit for
    bit, in the digits of Python's repr (the shortest that read back); ints as ints, NaN and infinities as
    null, NumPy scalars as the numbers they hold; a channel of items as a list of objects."""
    import json
    import re

    import numpy as np

    from rig.logs.channel import Channel
    rng = np.random.default_rng(11)
    doubles = [float(v) for v in rng.standard_normal(3000) * 10.0 ** rng.integers(-30, 30, 3000)]
    doubles += [0.0, -0.0, 5e-324, 1.7976931348623157e308, 1e16, 1e22, 1.5e-5, 9e-6, 1e-4]
    fields = ("a b", "class", "1x", "v")

    def digits(text):           # the significant digits, without sign, point or exponent
        return text.lstrip("-").lower().split("e")[0].replace(".", "").strip("0")
    enc = Channel("/t", fields).encoder("json")
    for v in doubles:
        data = enc((7, np.float64(v), np.int32(-3), v))
        pairs = json.loads(data, object_pairs_hook=lambda p: p)
        assert [k for k, _ in pairs] == list(fields)
        assert pairs[0][1] == 7 and type(pairs[0][1]) is int and pairs[2][1] == -3
        assert struct.pack("<dd", pairs[1][1], pairs[3][1]) == struct.pack("<dd", v, v)
        text = re.fullmatch(rb'\{"a b":7,"class":(\S+),"1x":-3,"v":(\S+)\}', data)
        assert text and text[1] == text[2] and digits(text[2].decode()) == digits(repr(v)), data
    assert enc((None, math.nan, math.inf, True)) == \
        b'{"a b":null,"class":null,"1x":null,"v":true}'
    with pytest.raises(TypeError):
        enc((1.0, 2.0, 3.0))                    # a value short: no message without a field
    items = Channel("/c", ("items",), item_fields=("id", "data", "ok"),
                    item_types=("integer", "string", "boolean")).encoder("json")
    assert json.loads(items(([(0x101, "ab\"\n", True), (7, "", False)],))) == \
        {"items": [{"id": 257, "data": 'ab"\n', "ok": True},
                   {"id": 7, "data": "", "ok": False}]}
