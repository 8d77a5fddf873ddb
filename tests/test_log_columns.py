"""Columnar, streamed reads of a log (rig.logs.columns): the indexed reader (through the
summary's chunk and message indexes) and the walking one (for a file without a summary)
give the same arrays as each other and as the dict reader (rig.logs.reader) that every
record goes through; a time range and a topic filter select exactly the messages numpy
selects from the whole; a killed writer's file is read as far as it goes; the streaming
figures (percentiles, the plot's decimation) against the exact ones; the Parquet archive
read back by DuckDB equals the log's values."""
import json
import math
import struct
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from rig.logs.columns import open_log
from rig.logs.reader import read_log
from tests.conftest import ROOT

RIG = str(Path(sys.executable).with_name("rig"))
SECONDS = 3.0       # three 1 MiB chunks and more at 1 kHz


@pytest.fixture(scope="module")
def logs(tmp_path_factory):
    d = tmp_path_factory.mktemp("columns")
    out = {}
    for enc in ("cdr", "json"):
        path = d / f"{enc}.mcap"
        r = subprocess.run([RIG, "replay", "closed_centre_ehps", "--out", str(path),
                            "--no-progress", "--set", f"scenario.duration_s={SECONDS}",
                            "--set", f'log.encoding="{enc}"'], cwd=ROOT, capture_output=True,
                           text=True)
        assert r.returncode == 0, r.stderr
        out[enc] = path
    return out


def _summary_start(path):
    """Where the file's summary begins (its footer's summary_start)."""
    data = Path(path).read_bytes()
    footer = data[-8 - 29:-8]
    opcode, _length, summary_start, _, _ = struct.unpack("<BQQQI", footer)
    assert opcode == 0x02
    return summary_start


def _killed(path, at, out):
    """The file as a killed writer leaves it: the first `at` bytes."""
    out.write_bytes(Path(path).read_bytes()[:at])
    return out


def _same(a, b):
    """Two columns equal: the same dtype kind and values, NaN where the other has NaN."""
    assert a.dtype.kind == b.dtype.kind, (a.dtype, b.dtype)
    if a.dtype.kind == "f":
        return np.array_equal(a, b, equal_nan=True)
    return a.tolist() == b.tolist()


def _dict_columns(log, topic):
    """A topic's columns from the dict reader, made here by numpy from its payloads."""
    ch = log.channels[topic]
    return np.array(ch.times_ns, dtype=np.int64), {
        f: [p.get(f) for p in ch.payloads] for f in ch.fields}


@pytest.mark.parametrize("enc", ["cdr", "json"])
def test_indexed_walked_and_dict_readers_give_the_same_arrays(logs, enc, tmp_path):
    path = logs[enc]
    indexed = open_log(path)
    assert indexed.indexed and indexed.finished
    assert len(indexed._parts[0][0].chunks) >= 3
    # the same file without its summary, as a writer killed after its last chunk leaves it
    walked = open_log(_killed(path, _summary_start(path), tmp_path / "killed.mcap"))
    assert not walked.indexed and not walked.finished
    full = read_log(path)
    assert set(indexed.topics) == set(walked.topics) == set(full.channels)
    for topic, ch in full.channels.items():
        a, b = indexed.read(topic), walked.read(topic)
        t, cols = _dict_columns(full, topic)
        assert indexed.topics[topic].count == walked.topics[topic].count == ch.count
        assert np.array_equal(a.t_ns, t) and np.array_equal(b.t_ns, t), topic
        for f in ch.fields:
            assert _same(a.columns[f], b.columns[f]), (topic, f)
            if a.columns[f].dtype.kind == "f":
                want = np.array([math.nan if v is None else v for v in cols[f]])
                assert np.array_equal(a.columns[f], want, equal_nan=True), (topic, f)
            else:
                assert a.columns[f].tolist() == cols[f], (topic, f)
    sensors = indexed.topics["/rig/sensors"]
    assert sensors.kinds[0] == "int" and indexed.read("sensors").columns["cycle"].dtype == \
        np.int64
    assert indexed.start_ns == walked.start_ns and indexed.end_ns == walked.end_ns


@pytest.mark.parametrize("enc", ["cdr", "json"])
def test_a_time_range_selects_exactly_the_messages_inside_it_ends_included(logs, enc,
                                                                           tmp_path):
    path = logs[enc]
    walked = open_log(_killed(path, _summary_start(path), tmp_path / "killed.mcap"))
    for log in (open_log(path), walked):
        whole = log.read("/rig/sensors")
        t = whole.t_ns
        # ends on a message's time, and just beside one; a range inside one chunk, one
        # across chunks, an empty one, open ends
        ranges = [(t[1500], t[2500]), (t[1500] + 1, t[2500] - 1), (t[10], t[20]),
                  (t[100] + 1, t[101] - 1), (None, t[5]), (t[-5], None), (t[-1], t[-1]),
                  (t[-1] + 1, None)]
        for lo, hi in ranges:
            want = (t >= (lo if lo is not None else t[0])) & (t <= (hi if hi is not None
                                                                       else t[-1]))
            got = log.read("/rig/sensors", ("load_pressure_pa",), lo, hi)
            assert np.array_equal(got.t_ns, t[want]), (lo, hi)
            assert np.array_equal(got.columns["load_pressure_pa"],
                                  whole.columns["load_pressure_pa"][want])
            assert log.count("/rig/sensors", lo, hi) == int(want.sum())
            assert set(got.columns) == {"load_pressure_pa"}      # the fields asked only


def test_a_killed_writer_s_file_is_read_as_far_as_it_goes(logs, tmp_path):
    path = logs["cdr"]
    whole = open_log(path).read("/rig/sensors")
    cut = _killed(path, _summary_start(path) * 2 // 3, tmp_path / "cut.mcap")  # mid-chunk
    log = open_log(cut)
    assert not log.indexed and not log.finished
    assert "writer did not finish" in log.stop_reason
    part = log.read("/rig/sensors")
    assert 0 < len(part) < len(whole)
    n = len(part)
    assert np.array_equal(part.t_ns, whole.t_ns[:n])
    for f, col in part.columns.items():
        assert _same(col, whole.columns[f][:n]), f
    assert log.topics["/rig/sensors"].count == n


def test_a_damaged_chunk_is_reported_and_the_others_read(logs, tmp_path):
    path = logs["cdr"]
    log = open_log(path)
    chunks = log._parts[0][0].chunks
    bad = chunks[1]
    data = bytearray(Path(path).read_bytes())
    mid = bad.chunk_start_offset + bad.chunk_length // 2
    data[mid:mid + 64] = bytes(64)
    p = tmp_path / "damaged.mcap"
    p.write_bytes(bytes(data))
    damaged = open_log(p)
    got = damaged.read("/rig/sensors")
    assert [d["offset"] for d in damaged.damage] == [bad.chunk_start_offset]
    assert not damaged.finished
    whole = log.read("/rig/sensors")
    # the chunk's sensor messages, by its message index (read here with the mcap library)
    from mcap.reader import make_reader
    with open(path, "rb") as fh:
        rd = make_reader(fh)
        cid = next(c.id for c in rd.get_summary().channels.values()
                   if c.topic == "/rig/sensors")
        in_bad = {m.log_time for m in _chunk_messages(fh, bad) if m.channel_id == cid}
    lost = np.isin(whole.t_ns, list(in_bad))
    assert lost.any() and np.array_equal(got.t_ns, whole.t_ns[~lost])
    assert damaged.count("/rig/sensors") == len(got)


def _chunk_messages(fh, chunk_index):
    from io import BytesIO

    from mcap.data_stream import ReadDataStream
    from mcap.records import Chunk, Message
    from mcap.stream_reader import breakup_chunk
    fh.seek(chunk_index.chunk_start_offset + 9)
    body = fh.read(chunk_index.chunk_length - 9)
    return [r for r in breakup_chunk(Chunk.read(ReadDataStream(BytesIO(body))))
            if isinstance(r, Message)]


def test_cdr_columns_read_what_the_dict_reader_reads_non_finite_values_as_nan():
    """The structured-dtype decode against the struct one (rig.logs.reader.cdr_decoder) on
    messages of every primitive, with infinities, NaN, a bad header and the extremes of
    the integers."""
    from rig.logs.columns import cdr_columns, cdr_dtype
    from rig.logs.reader import cdr_decoder
    definition = "float64 a\nint32 b\nuint8 c\nfloat32 d\nint64 e\nbool f\n"
    fields, kinds, dtype = cdr_dtype(definition)
    _, decode = cdr_decoder(definition)
    # CDR aligns each field to its size after the 4-byte header: a at 0, b at 8, c at 12,
    # d at 16, e at 24, f at 32 (offsets from the end of the header)
    assert [dtype.fields[n][1] - 4 for n in fields] == [0, 8, 12, 16, 24, 32]
    rows = [(b"\x00\x01\x00\x00", math.inf, -2**31, 255, -math.inf, 2**63 - 1, True),
            (b"\x00\x01\x00\x00", math.nan, 7, 0, 1.5, -2**63, False),
            (b"\x00\x00\x00\x00", 1.0, 1, 1, 1.0, 1, True),          # big-endian header
            (b"\x00\x01\x00\x00", -0.0, 0, 9, 3.25, 12, False)]
    payloads = [_cdr_message(dtype, r) for r in rows]
    want = [decode(p) for p in payloads]
    assert want[2] is None
    raw = np.frombuffer(b"".join(payloads), dtype=np.uint8).reshape(len(rows), -1)
    ok, cols = cdr_columns(raw, dtype, fields)
    assert ok.tolist() == [True, True, False, True]
    for f, kind in zip(fields, kinds):
        got = cols[f]
        expected = [w[f] for w in want if w is not None]
        if kind == "float":
            assert got.dtype == np.float64
            assert np.array_equal(got, [math.nan if x is None else x for x in expected],
                                  equal_nan=True), f
        else:
            assert got.tolist() == expected, f


def _cdr_message(dtype, row):
    """One CDR message of dtype's layout from a row of (header, values...), packed field by
    field at the dtype's offsets (numpy's own description of the layout)."""
    buf = bytearray(dtype.itemsize)
    buf[:4] = row[0]
    for name, value in zip(dtype.names[1:], row[1:]):
        fmt, offset = dtype.fields[name][:2]
        buf[offset:offset + fmt.itemsize] = np.array([value], dtype=fmt).tobytes()
    return bytes(buf)


def test_percentiles_from_the_histogram_are_within_its_resolution():
    from rig.logs.stream_stats import Quantiles
    rng = np.random.default_rng(7)
    # a loop's times in us: compute around 20 us, overruns of milliseconds, a lateness of
    # either sign, exact zeros
    x = np.concatenate([rng.lognormal(math.log(20.0), 0.5, 100_000), np.zeros(1000),
                        rng.uniform(1000.0, 5000.0, 20_000), rng.normal(-5.0, 20.0, 30_000),
                        [-3e-6, 2.5e13]])
    q = Quantiles()
    for block in np.array_split(rng.permutation(x), 17):
        q.add(block)
    assert q.n == len(x) and q.min == x.min() and q.max == x.max()
    xs = np.sort(x)
    for p in (0.5, 1, 10, 25, 50, 75, 90, 99, 99.9, 99.999):
        rank = p / 100 * (len(x) - 1)       # numpy's: between the samples either side
        below, above = xs[int(math.floor(rank))], xs[int(math.ceil(rank))]
        lo, hi = min(below * (1 - 1e-3), below * (1 + 1e-3)), max(above * (1 - 1e-3),
                                                                   above * (1 + 1e-3))
        assert lo - 1e-6 <= q.percentile(p) <= hi + 1e-6, p
    assert q.percentile(0) == x.min() and q.percentile(100) == x.max()
    assert math.isnan(Quantiles().percentile(50))


def test_the_plot_s_decimation_keeps_each_column_s_extremes_and_ends():
    """M4 against a brute-force pass over the same samples: in each pixel column the
    first, lowest, highest and last sample, whatever blocks they came in."""
    from rig.logs.stream_stats import MinMaxColumns
    rng = np.random.default_rng(3)
    t = np.sort(rng.uniform(0.0, 10.0, 50_000))
    v = np.sin(3 * t) + rng.normal(0, 0.3, len(t))
    v[1234] = np.nan
    acc = MinMaxColumns(0.0, 10.0, 300)
    blocks = np.array_split(np.arange(len(t)), 517)     # ~97 samples: columns span blocks
    for i in rng.permutation(len(blocks)):
        acc.add(t[blocks[i]], v[blocks[i]])
    pt, pv = acc.points()
    assert np.all(np.diff(pt) >= 0) and len(pt) <= 4 * 300
    ok = ~np.isnan(v)
    col = np.minimum((t * 30).astype(int), 299)
    for c in range(300):
        sel = ok & (col == c)
        inside = (pt >= t[sel][0]) & (pt <= t[sel][-1])
        assert pv[inside].min() == v[sel].min() and pv[inside].max() == v[sel].max()
        assert pt[inside][0] == t[sel][0] and pt[inside][-1] == t[sel][-1]
    assert acc.samples == int(ok.sum())


def test_inspect_takes_topics_and_a_range_in_log_seconds_or_utc(logs, capsys):
    from rig.cli import main
    path = logs["cdr"]
    log = open_log(path)
    t = log.read("/rig/sensors").t_ns
    s0, s1 = 0.5, 1.25
    assert main(["inspect", str(path), "--json", "--topics", "sensors", "can/rx",
                 "--from", str(s0), "--to", str(s1)]) == 0
    s = json.loads(capsys.readouterr().out)
    want = int(((t >= log.start_ns + 5e8) & (t <= log.start_ns + 1.25e9)).sum())
    assert [r["topic"] for r in s["topics"]] == ["/rig/sensors", "/can/rx"]
    assert [r["count"] for r in s["topics"]] == [want, want] and want == 751
    assert s["range_s"] == [s0, s1] and s["messages"] == 2 * want
    assert sum(s["rx_frames_by_id"].values()) == 4 * want      # four sensor frames a cycle
    # the same range as UTC times, through the run's start_utc
    import datetime
    start = datetime.datetime.fromisoformat(log.metadata["rig.run"]["start_utc"])
    utc = [(start + datetime.timedelta(seconds=x)).isoformat() for x in (s0, s1)]
    assert main(["inspect", str(path), "--json", "--topics", "sensors",
                 "--from", utc[0], "--to", utc[1]]) == 0
    assert json.loads(capsys.readouterr().out)["topics"][0]["count"] == want
    # a CSV of the range: its rows are the range's messages
    assert main(["inspect", str(path), "--csv", "sensors", "--from", str(s0),
                 "--to", str(s1)]) == 0
    rows = capsys.readouterr().out.splitlines()
    assert len(rows) == want + 1 and float(rows[1].split(",")[0]) == pytest.approx(0.5)


@pytest.mark.parametrize("args, needle", [
    (["--from", "2", "--to", "1"], "--to: 1 is before --from 2"),
    (["--from", "soon"], "--from: 'soon' is neither seconds"),
    (["--from", "2026-12-24T10:00:00"], "needs its zone"),
    (["--from", "nan"], "is not a time in the log"),
    (["--topics", "nope"], "no topic 'nope'"),
    (["--topics", "sensors", "--csv", "sensors"], "--topics: chooses the summary's"),
])
def test_bad_ranges_and_topics_are_refused_in_one_line(logs, capsys, args, needle):
    from rig.cli import main
    assert main(["inspect", str(logs["cdr"])] + args) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("rig: ") and needle in err[0], err


@pytest.mark.parametrize("enc", ["cdr", "json"])
def test_the_parquet_archive_read_by_duckdb_equals_the_log(logs, enc, tmp_path):
    duckdb = pytest.importorskip("duckdb")
    from rig.logs.export import export
    path = logs[enc]
    out = tmp_path / "run.parquet"
    summary = export(path, out)
    log = read_log(path)
    assert {f["topic"] for f in summary["files"]} == set(log.channels)
    con = duckdb.connect()
    for f in summary["files"]:
        ch = log.channels[f["topic"]]
        rel = con.execute(f"SELECT * FROM read_parquet('{out / f['file']}') "
                          f"ORDER BY log_time_ns")
        names = [d[0] for d in rel.description]
        rows = rel.fetchall()
        assert names[:2] == ["log_time_ns", "log_time_utc"] and names[2:] == list(ch.fields)
        assert [r[0] for r in rows] == ch.times_ns, f["topic"]
        for i, field in enumerate(ch.fields, start=2):
            got = [r[i] for r in rows]
            want = [p.get(field) for p in ch.payloads]
            if f["topic"] in ("/can/rx", "/can/tx"):
                assert got == want, field             # the frames: lists of structs
            else:
                assert all((g is None or g != g) if w is None else g == w and type(g) is
                           type(w) for g, w in zip(got, want)), (f["topic"], field)
    # the wall-clock column is the run's start plus the log time, and the metadata rides
    import pyarrow.parquet as pq
    meta = pq.read_schema(out / "sensors.parquet").metadata
    run = json.loads(meta[b"rig.run"])
    assert run == log.metadata["rig.run"] and b"dbc" in meta[b"rig.config"]
    first = con.execute(f"SELECT epoch_ns(log_time_utc::TIMESTAMP_NS) FROM "
                        f"read_parquet('{out}/sensors.parquet') ORDER BY log_time_ns "
                        f"LIMIT 1").fetchone()[0]
    import datetime
    start = datetime.datetime.fromisoformat(run["start_utc"])
    start_us = (start - datetime.datetime(1970, 1, 1, tzinfo=datetime.UTC)) // \
        datetime.timedelta(microseconds=1)
    assert first == start_us * 1000 + log.channels["/rig/sensors"].times_ns[0] - \
        round(float(run["log_time_at_start_s"]) * 1e9)


def test_a_parquet_export_replaces_an_earlier_one_only_when_complete(logs, tmp_path):
    from rig.errors import RigInputError
    from rig.logs.export import export
    out = tmp_path / "run.parquet"
    export(logs["cdr"], out)
    before = sorted(p.name for p in out.iterdir())
    (tmp_path / "notes.parquet").mkdir()
    (tmp_path / "notes.parquet" / "mine.txt").write_text("keep")
    with pytest.raises(RigInputError, match="not an earlier Parquet export"):
        export(logs["cdr"], tmp_path / "notes.parquet")
    assert (tmp_path / "notes.parquet" / "mine.txt").read_text() == "keep"
    export(logs["json"], out)
    assert sorted(p.name for p in out.iterdir()) == before
    assert not list(tmp_path.glob("*.partial*"))


def _patched_summary(path, out, field_offset, value, pack="<Q", which=0):
    """The log with its `which`-th chunk index record's field at `field_offset` of its body
    set to value, and the footer's summary CRC zeroed (so that only the rig's own checks
    stand between the reader and the forged index)."""
    data = bytearray(Path(path).read_bytes())
    footer = len(data) - 8 - 29
    _, _, summary_start, _, _ = struct.unpack_from("<BQQQI", data, footer)
    struct.pack_into("<I", data, footer + 25, 0)
    pos, n = summary_start, 0
    while pos < footer:
        opcode, length = struct.unpack_from("<BQ", data, pos)
        if opcode == 0x08:
            if n == which:
                struct.pack_into(pack, data, pos + 9 + field_offset, value)
                break
            n += 1
        pos += 9 + length
    else:
        raise AssertionError("no chunk index")
    out.write_bytes(bytes(data))
    return out


# a chunk index's body: message_start_time, message_end_time, chunk_start_offset,
# chunk_length (u64 each), then the message index offsets (u32 length, u16 channel + u64)
@pytest.mark.parametrize("field, value", [
    (24, 1 << 40), (24, (1 << 63) - 1), (24, 0), (24, 20),          # chunk_length
    (16, (1 << 64) - 1), (16, 1 << 62),                               # chunk_start_offset
    (36 + 2, 100), (36 + 2, (1 << 63) - 1),                           # a message index offset
])
def test_a_forged_summary_is_walked_or_refused_never_a_traceback(logs, tmp_path, capsys,
                                                                  field, value):
    from rig.cli import main
    bad = _patched_summary(logs["cdr"], tmp_path / "forged.mcap", field, value)
    whole = open_log(logs["cdr"]).read("/rig/sensors")
    for args in (["--json"], ["--csv", "sensors", "-o", str(tmp_path / "s.csv")],
                 ["--plot", "sensors.load_pressure_bar", "-o", str(tmp_path / "p.png")]):
        code = main(["inspect", str(bad)] + args)
        err = capsys.readouterr().err
        assert code in (0, 2) and "Traceback" not in err, (args, err)
        assert all(line.startswith("rig: ") for line in err.strip().splitlines()), err
    log = open_log(bad)
    got = log.read("/rig/sensors")
    # the forged chunk's messages may be lost (reported), the others are read as they are
    assert set(got.t_ns.tolist()) <= set(whole.t_ns.tolist())
    assert len(got) == len(whole) or log.damage


def test_the_summary_checks_every_chunk_even_of_topics_it_does_not_read(logs, tmp_path):
    """A damaged chunk is reported by `rig inspect` whichever topics it is asked for: its
    CRC is checked though only the sensors' counts are wanted."""
    from rig.logs.inspect import summarize
    path = logs["cdr"]
    chunks = open_log(path)._parts[0][0].chunks
    bad = chunks[2]
    data = bytearray(Path(path).read_bytes())
    mid = bad.chunk_start_offset + bad.chunk_length // 2
    data[mid] ^= 0xFF
    p = tmp_path / "flipped.mcap"
    p.write_bytes(bytes(data))
    s = summarize(open_log(p), topics=["sensors"])
    assert [d["offset"] for d in s["damage"]] == [bad.chunk_start_offset]
    assert s["finished"] is False
    with open(path, "rb") as fh:
        from mcap.reader import make_reader
        cid = next(c.id for c in make_reader(fh).get_summary().channels.values()
                   if c.topic == "/rig/sensors")
        lost = sum(1 for m in _chunk_messages(fh, bad) if m.channel_id == cid)
    assert lost and s["topics"][0]["count"] == open_log(path).topics["/rig/sensors"].count - lost


def test_the_log_carries_its_configuration_files_as_they_were_read(logs):
    """The attachments are the files' bytes: each one's SHA-256 is the one rig.provenance
    recorded when the setup read it."""
    import hashlib

    from mcap.reader import make_reader
    path = logs["cdr"]
    with open(path, "rb") as fh:
        attached = {a.name: a for a in make_reader(fh).iter_attachments()}
    digests = json.loads(read_log(path).metadata["rig.provenance"]["config_sha256"])
    assert set(attached) == set(digests) and any(n.endswith(".dbc") for n in attached)
    for name, a in attached.items():
        assert hashlib.sha256(a.data).hexdigest() == digests[name], name
        assert a.data == (ROOT / name).read_bytes()
    assert {a["name"] for a in open_log(path).attachments} == set(attached)


def test_the_archive_s_types_come_from_the_log_s_schemas(logs, tmp_path):
    """The frames' struct comes from /can/rx's JSON schema, not from its first values (a
    fault field empty so far), and a field of no declared type is JSON text."""
    pa = pytest.importorskip("pyarrow")
    import pyarrow.parquet as pq

    from rig.logs.export import export
    export(logs["json"], tmp_path / "run.parquet")
    items = pq.read_schema(tmp_path / "run.parquet" / "can_rx.parquet").field("items").type
    assert items == pa.list_(pa.struct([("id", pa.int64()), ("data", pa.string()),
                                        ("accepted", pa.bool_()), ("fault", pa.string())]))
    stamp = pq.read_schema(tmp_path / "run.parquet" / "log.parquet").field("timestamp").type
    assert stamp == pa.struct([("sec", pa.int64()), ("nsec", pa.int64())])
