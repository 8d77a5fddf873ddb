"""`rig export LOG.mcap OUT`: a rig log in the formats bench tools read, chosen by OUT's
suffix.

- `.blf` (CANalyzer/CANoe), `.asc` (Vector ASCII), `.log` (candump -l), `.trc` (PCAN):
  every CAN frame of the log, both directions (received: /can/rx, sent: /can/tx), with its
  logged time, through python-can's writers. A frame's id format (11/29 bit) and FD flag
  come from the DBC the run used (kept in the log's metadata). TRC cannot carry CAN FD:
  a log with FD frames is refused before anything is written.
- `.mf4` (ASAM MDF 4.10, asammdf): the raw frames as MDF4 bus logging (CAN_DataFrame, the
  layout python-can's MF4 reader and asammdf's bus decoding expect) with the DBC attached,
  which asammdf (and CANape) decode to one channel per DBC signal; and every numeric
  channel the rig logged (sensors, commands, controller internals, loop timing, the plant's
  truth) as a channel group per topic, its channels named TOPIC.FIELD
  (`sensors.torsion_bar_torque_nm`) with the SI unit their names say. The run's metadata
  where MDF tools show it: the header's author (the operator), project (the article) and
  subject (the unit under test), the file history (the rig's run with its software and
  version, then the export), and the full record (rig.run, rig.versions, rig.provenance)
  and configuration as attachments.
- `.csv`: chosen topics (--topic, repeatable), joined on log time.
- `.parquet`: every topic, lossless, as a Parquet dataset (a folder of one file a topic;
  rig.logs.parquet), for analysts' tools: pandas, polars, DuckDB.

Times: a log that records its wall-clock start (`rig.run` start_utc beside the log time
at that moment) is exported with real dates: each frame at start_utc + (t -
log_time_at_start_s), so that ASC's trigger block, BLF's and TRC's start and MF4's header
say when the run happened. An older log without them keeps its own times (a replay's from
0 s), and the formats with an absolute start date then say 1970.

Every frame export is read back before it takes OUT's name: the count it reports is the
count in the file, or the export is refused and OUT left as it was (rig.outputs).
"""
import json
import math
import xml.etree.ElementTree as ET
from datetime import UTC, datetime
from hashlib import md5
from pathlib import Path

from rig.canbus.codec import FD_LENGTHS
from rig.errors import RigInputError
from rig.logs.channels import date_offset_ns
from rig.logs.fields import si_unit
from rig.logs.inspect import typed_provenance
from rig.logs.reader import read_log
from rig.outputs import OutputFile, check_output_path, progress_bar, xml_text

FRAME_SUFFIXES = (".blf", ".asc", ".log", ".trc")
SUFFIXES = FRAME_SUFFIXES + (".mf4", ".csv", ".parquet")
FRAME_TOPICS = ("/can/rx", "/can/tx")
UNIX_TIME_FROM_S = 631152000.0     # 1990-01-01: earlier times are not dates (BLF's own rule)


def _dbc(log):
    import cantools
    text = log.metadata.get("rig.config", {}).get("dbc")
    if not text:
        raise RigInputError(log.path, "the log has no DBC in its metadata (rig.config); "
                                      "it was not written by the rig")
    try:
        return text, cantools.database.load_string(text, database_format="dbc", strict=False)
    except Exception as exc:        # cantools raises several kinds for a bad database
        raise RigInputError(log.path, f"the DBC in the log's metadata does not load: {exc}") \
            from None


def value_tables(log):
    """{logged field: {integer: text}} for the fields the DBC gives a value table (VAL_):
    the rig's state and mode. Empty for a log without a loadable DBC."""
    text = log.metadata.get("rig.config", {}).get("dbc")
    if not text:
        return {}
    try:
        import cantools
        db = cantools.database.load_string(text, database_format="dbc", strict=False)
    except Exception:         # a log's DBC that does not load names no states
        return {}
    out = {}
    for m in db.messages:
        for s in m.signals:
            if s.choices and not s.unit:
                out.setdefault(s.name, {int(k): str(v) for k, v in s.choices.items()})
    return out


def with_value_names(fields, tables):
    """CSV columns: each field, and beside one with a value table its text (FIELD_name)."""
    return [c for f in fields for c in ((f, f + "_name") if f in tables else (f,))]


def named_values(payload, fields, tables):
    """A row's values for with_value_names' columns."""
    out = []
    for f in fields:
        v = payload.get(f) if payload is not None else None
        out.append("" if v is None else json.dumps(v) if isinstance(v, (list, dict)) else v)
        if f in tables:
            out.append(tables[f].get(v, "") if isinstance(v, int) else "")
    return out


def date_offset_s(log):
    """Seconds to add to a log time for its Unix time, from the log's `rig.run` start_utc
    and log_time_at_start_s; None for a log that does not record them."""
    ns = date_offset_ns(log)
    return None if ns is None else ns * 1e-9


def _frame_item(item, by_id):
    """(id, data) of one logged frame item, or None where it is no CAN frame: an id that is
    not a whole number in the 29-bit range, data that is not hex of a CAN or CAN FD length,
    or a length other than its DBC frame's (a frame the DBC knows has one length)."""
    if not isinstance(item, dict):
        return None
    fid, hexdata = item.get("id"), item.get("data")
    if isinstance(fid, bool) or not isinstance(fid, int) or not 0 <= fid <= 0x1FFFFFFF:
        return None
    if not isinstance(hexdata, str) or len(hexdata) > 128:
        return None
    try:
        data = bytes.fromhex(hexdata)
    except ValueError:
        return None
    if len(data) not in FD_LENGTHS:
        return None
    m = by_id.get(fid)
    if m is not None and len(data) != m.length:
        return None
    return fid, data


def frames(log, db):
    """The log's CAN frames as a list (iter_frames), and how many items were malformed."""
    tally = [0]
    msgs = list(iter_frames(log, db, tally))
    return msgs, tally[0]


def iter_frames(log, db, tally):
    """The log's CAN frames as python-can Messages in time order (a cycle's received
    frames before its sent ones), streamed a chunk of the log at a time; tally[0] counts
    the malformed items. Times are Unix times where the log records its start
    (date_offset_ns), else the log's own."""
    import heapq

    import can

    from rig.logs.columns import as_columns
    log = as_columns(log)
    offset_ns = date_offset_ns(log) or 0
    by_id = {m.frame_id: m for m in db.messages}

    def one(topic, is_rx):
        order = 0 if is_rx else 1
        for b in log.blocks(topic, ("items",)):
            for t_ns, items in zip(b.t_ns.tolist(), b.columns["items"].tolist()):
                if items is None:
                    continue
                if not isinstance(items, list):
                    tally[0] += 1
                    continue
                for item in items:
                    frame = _frame_item(item, by_id)
                    if frame is None:
                        tally[0] += 1
                        continue
                    fid, data = frame
                    m = by_id.get(fid)
                    ext = m.is_extended_frame if m is not None else fid > 0x7FF
                    fd = (m.is_fd if m is not None else False) or len(data) > 8
                    yield t_ns, order, can.Message(
                        timestamp=(t_ns + offset_ns) * 1e-9, arbitration_id=fid, data=data,
                        is_extended_id=ext, is_fd=fd, bitrate_switch=fd, is_rx=is_rx,
                        channel=0)
    streams = [one(topic, rx) for topic, rx in (("/can/rx", True), ("/can/tx", False))
               if topic in log.topics]
    for _, _, m in heapq.merge(*streams, key=lambda x: (x[0], x[1])):
        yield m


def _progress(iterable, total, desc, progress):
    return progress_bar(desc, total, "frame", iterable) if progress else iterable


def _asc_writer(path):
    """python-can's ASC writer, with the header's milliseconds zero-padded: its own writes
    9 ms as ".9", which every ASC reader (python-can's included) takes for 900 ms."""
    import can

    class ASCWriter(can.ASCWriter):
        def _format_header_datetime(self, dt):
            return dt.strftime(self.FORMAT_DATE.format(f"{dt.microsecond // 1000:03d}"))
    return ASCWriter(str(path))


def write_frames(msgs, path, progress=False):
    """Write the frames (any iterable: a stream is written as it comes) to path in its
    suffix's format; returns (frames written, of them received)."""
    import can
    writer = _asc_writer(path) if Path(path).suffix.lower() == ".asc" else can.Logger(str(path))
    n = rx = 0
    total = len(msgs) if hasattr(msgs, "__len__") else None
    try:
        for m in _progress(msgs, total, f"export {Path(path).suffix}", progress):
            writer.on_message_received(m)
            n += 1
            rx += m.is_rx
    finally:
        writer.stop()
    return n, rx


def read_back_count(path, suffix):
    """How many CAN frames a written trace holds, read back with python-can's reader for
    the format (MF4: its bus logging)."""
    import warnings

    import can
    reader = {".blf": can.BLFReader, ".asc": can.ASCReader, ".log": can.CanutilsLogReader,
              ".trc": can.TRCReader, ".mf4": can.MF4Reader}[suffix]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        r = reader(str(path))
        try:
            return sum(1 for _ in r)
        finally:
            r.stop()


def _start_time(msgs):
    """The MDF header's start time: the first frame's Unix time where times are dates, else
    the epoch (so that start + relative time gives back the log's times exactly)."""
    t0 = msgs[0].timestamp if msgs else 0.0
    start = float(int(t0)) if t0 >= UNIX_TIME_FROM_S else 0.0
    return start, datetime.fromtimestamp(start, tz=UTC)


def _history_comment(text, version, user=""):
    """An MDF4 file-history comment (FHcomment, ASAM MDF 4.1 XML) naming the rig."""
    root = ET.Element("FHcomment")
    for tag, value in (("TX", text), ("tool_id", "ehps-rig"), ("tool_vendor", "ehps-rig"),
                       ("tool_version", version), ("user_name", user)):
        if value or tag in ("TX", "tool_id", "tool_vendor", "tool_version"):
            ET.SubElement(root, tag).text = xml_text(value)
    return ET.tostring(root, encoding="unicode")


def describe_mf4(mdf, log):
    """The run's metadata in the fields MDF tools show (asammdf, CANape): the header's
    author (operator), project (article), subject (unit under test) and a one-line comment;
    the file history, the rig's run (at its start) and then this export; the full record
    (rig.run, rig.versions, rig.provenance) attached as strict JSON."""
    from asammdf.blocks.v4_blocks import FileHistory

    from rig.strict_json import dumps
    run = log.metadata.get("rig.run", {})
    prov = log.metadata.get("rig.provenance", {})
    versions = log.metadata.get("rig.versions", {})
    given = typed_provenance(prov)           # "none" where not given: None
    operator, dut, station = (given.get(k) or "" for k in ("operator", "dut", "station"))
    article = run.get("article", "")
    where = ", ".join(x for x in (f"unit {dut}" if dut else "",
                                  f"station {station}" if station else "",
                                  f"operator {operator}" if operator else "") if x)
    mdf.header.comment = xml_text(f"ehps-rig {run.get('kind', 'log')} of {article or 'a rig'}"
                                  + (f": {where}" if where else "")
                                  + (f", started {run['start_utc']}" if run.get("start_utc")
                                     else ""))
    # (after the comment: asammdf's comment setter clears the common properties)
    mdf.header.author = xml_text(operator)
    mdf.header.project = xml_text(article)
    mdf.header.subject = xml_text(dut)
    version = str(versions.get("ehps-rig", "unknown"))
    commit = "" if given.get("commit") in (None, "unknown") else given["commit"]
    software = f"{version} (commit {commit})" if commit else version
    logged = FileHistory()                   # (asammdf stamps a new block with the time now)
    try:
        logged.time_stamp = datetime.fromisoformat(run["start_utc"])
    except (KeyError, TypeError, ValueError):
        pass                                 # a log without its start keeps the export's
    logged.comment = _history_comment(f"{run.get('kind', 'log')} of {article} logged by the "
                                      f"rig, software {software}", version, operator)
    exported = FileHistory()
    exported.comment = _history_comment(f"exported from {log.path.name} by rig export",
                                        version)
    mdf.file_history[:0] = [logged, exported]
    record = {"rig.run": run, "rig.versions": versions, "rig.provenance": prov}
    mdf.attach(dumps(record).encode(), file_name="rig_run.json",
               comment="the run's record: rig.run, rig.versions, rig.provenance",
               mime="application/json", embedded=True)


def write_mf4(log, msgs, db, dbc_text, path, progress=False):
    import numpy as np
    from asammdf import MDF, Signal
    from asammdf.blocks.source_utils import Source
    from can.io.mf4 import STD_DTYPE
    from can.util import len2dlc

    start, start_dt = _start_time(msgs)
    offset = date_offset_s(log)
    tables = value_tables(log)
    mdf = MDF(version="4.10")
    mdf.header.start_time = start_dt
    describe_mf4(mdf, log)
    config = log.metadata.get("rig.config", {})
    mdf.attach(json.dumps(config, sort_keys=True).encode(), file_name="rig_config.json",
               comment="the run's full configuration (bench, plant, tables, scenario, DBC)",
               mime="application/json", embedded=True)

    # every numeric channel the rig logged, a group per topic, named TOPIC.FIELD with the
    # SI unit its name says (the DBC's signals come from the bus logging below, decoded by
    # the reader: one occurrence each)
    for topic, ch in log.channels.items():
        names = [f for f in ch.fields if f not in ("items", "kind", "detail", "state")]
        if not names or not ch.payloads:
            continue
        short = topic.rsplit("/", 1)[-1]
        t_rel = np.array(ch.times_ns, dtype=np.int64) * 1e-9 + (offset or 0.0) - start
        sigs = []
        for f in names:
            values = [p.get(f) for p in ch.payloads]
            if not all(v is None or (isinstance(v, (int, float)) and not isinstance(v, bool))
                       for v in values):
                continue                                  # not a numeric field
            conversion = None
            if f in tables:
                conversion = {**{f"val_{i}": k for i, k in enumerate(tables[f])},
                              **{f"text_{i}": v.encode() for i, v in
                                 enumerate(tables[f].values())}}
            sigs.append(Signal(samples=np.array([math.nan if v is None else v
                                                 for v in values], dtype=float),
                               timestamps=t_rel, name=f"{short}.{f}", unit=si_unit(f),
                               comment=f"{topic} {f}", conversion=conversion))
        if sigs:
            mdf.append(sigs, acq_name=short, comment=f"{topic}, the rig's log")

    # the raw frames: MDF4 bus logging with the DBC attached
    raw = np.zeros(len(msgs), dtype=STD_DTYPE)
    for i, m in enumerate(msgs):
        n = len(m.data)
        raw[i]["CAN_DataFrame.ID"] = m.arbitration_id
        raw[i]["CAN_DataFrame.IDE"] = int(m.is_extended_id)
        raw[i]["CAN_DataFrame.Dir"] = 0 if m.is_rx else 1
        raw[i]["CAN_DataFrame.DataLength"] = n
        raw[i]["CAN_DataFrame.DataBytes"][:n] = np.frombuffer(bytes(m.data), dtype=np.uint8)
        raw[i]["CAN_DataFrame.DLC"] = len2dlc(n) if m.is_fd else n
        raw[i]["CAN_DataFrame.EDL"] = int(m.is_fd)
        raw[i]["CAN_DataFrame.BRS"] = int(m.is_fd)
    dbc_bytes = dbc_text.encode("cp1252", errors="replace")
    mdf.append(Signal(name="CAN_DataFrame", samples=raw,
                      timestamps=np.array([m.timestamp for m in msgs]) - start,
                      attachment=(dbc_bytes, "rig.dbc", md5(dbc_bytes).digest()),
                      source=Source(name="CAN", path="CAN", comment="rig CAN bus",
                                    source_type=Source.SOURCE_BUS,
                                    bus_type=Source.BUS_TYPE_CAN)))
    mdf.save(str(path), overwrite=True, compression=2)
    mdf.close()


def write_topics_csv(log, topics, path):
    """Chosen topics in one CSV joined on log time: log_time_s, then TOPIC.FIELD columns
    (empty where a topic has no message at that time). Streamed: the topics' blocks
    merged in time order, a row at a time (a message that shares its time with an earlier
    one of its topic gets a row of its own)."""
    import csv
    import heapq

    from rig.logs.columns import as_columns
    from rig.logs.fields import seconds_text
    log = as_columns(log)
    chans = [log.topic(t) for t in topics]
    tables = value_tables(log)

    def rows_of(i, ch):
        for b in log.blocks(ch.topic):
            cols = [b.columns[f].tolist() for f in ch.fields]
            for t, *values in zip(b.t_ns.tolist(), *cols):
                yield t, i, values
    with open(path, "x", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["log_time_s"] + [f"{ch.topic}.{c}" for ch in chans
                                     for c in with_value_names(ch.fields, tables)])
        row, row_t = None, None
        for t, i, values in heapq.merge(*(rows_of(i, ch) for i, ch in enumerate(chans)),
                                        key=lambda r: r[0]):
            if row is not None and (t != row_t or row[i] is not None):
                _write_joined(w, row_t, row, chans, tables, seconds_text)
                row = None
            if row is None:
                row, row_t = [None] * len(chans), t
            row[i] = dict(zip(chans[i].fields, (None if v != v else v for v in values)))
        if row is not None:
            _write_joined(w, row_t, row, chans, tables, seconds_text)


def _write_joined(w, t, row, chans, tables, seconds_text):
    out = [seconds_text(t)]
    for ch, p in zip(chans, row):
        out += named_values(p, ch.fields, tables)
    w.writerow(out)


def export(log_path, out_path, topics=(), progress=False):
    """Export log_path to out_path (format by suffix). Returns a summary dict."""
    out_path = Path(out_path)
    suffix = out_path.suffix.lower()
    if suffix not in SUFFIXES:
        raise RigInputError(out_path, f"unknown export format {suffix or '(no suffix)'!r}; "
                                      f"one of {', '.join(SUFFIXES)}")
    if topics and suffix != ".csv":
        raise RigInputError("--topic", "only for a .csv export")
    if suffix == ".parquet":
        from rig.logs.parquet import write_parquet
        return write_parquet(log_path, out_path, progress)
    check_output_path(out_path, "OUT")
    if suffix == ".csv":
        from rig.logs.columns import open_log
        log = open_log(log_path)
        topics = list(topics) or ["/rig/sensors", "/rig/commands"]
        for t in topics:
            log.topic(t)             # an unknown topic is refused before anything is written
        with OutputFile(out_path, "OUT") as out:
            write_topics_csv(log, topics, out.temp)
            out.commit()
        return {"format": "csv", "topics": topics, "rows": None, "path": str(out_path)}
    if suffix == ".mf4":          # asammdf appends whole channels: the log is read whole
        log = read_log(log_path, decode=None)
    else:                         # the traces stream, a chunk of the log at a time
        from rig.logs.columns import open_log
        log = open_log(log_path)
    if not any(t in log.channels for t in FRAME_TOPICS):
        raise RigInputError(log.path, "the log has no CAN frames (/can/rx, /can/tx)")
    dbc_text, db = _dbc(log)
    if suffix == ".trc":
        fd = sum(1 for m in iter_frames(log, db, [0]) if m.is_fd)
        if fd:
            raise RigInputError(out_path, f"TRC cannot carry CAN FD and the log has {fd} FD "
                                          f"frames: export to .blf, .asc, .log or .mf4")
    tally = [0]
    with OutputFile(out_path, "OUT") as out:
        if suffix == ".mf4":
            msgs, tally[0] = frames(log, db)
            write_mf4(log, msgs, db, dbc_text, out.temp, progress)
            count, rx = len(msgs), sum(1 for m in msgs if m.is_rx)
        else:
            count, rx = write_frames(iter_frames(log, db, tally), out.temp, progress)
        back = read_back_count(out.temp, suffix)
        if back != count:
            raise RigInputError(out_path, f"the {suffix[1:].upper()} file holds {back} of the "
                                          f"log's {count} frames: not exported")
        out.commit()
    malformed = tally[0]
    return {"format": suffix[1:], "frames": count, "received": rx, "sent": count - rx,
            "malformed_items": malformed, "damage": len(log.damage), "path": str(out_path)}
