"""`rig export LOG.mcap OUT`: a rig log in the formats bench tools read, chosen by OUT's
suffix.

- `.blf` (CANalyzer/CANoe), `.asc` (Vector ASCII), `.log` (candump -l), `.trc` (PCAN):
  every CAN frame of the log, both directions (received: /can/rx, sent: /can/tx), with its
  logged time, through python-can's writers. A frame's id format (11/29 bit) and FD flag
  come from the DBC the run used (kept in the log's metadata).
- `.mf4` (ASAM MDF 4.10, asammdf): the decoded signals, one channel group per DBC message
  with the DBC's units and comments, and the raw frames as MDF4 bus logging
  (CAN_DataFrame, the layout python-can's MF4 reader and asammdf's bus decoding expect) with
  the DBC attached; the run's metadata in the file's comment and attachments.
- `.csv`: chosen topics (--topic, repeatable), joined on log time.

Times: the log's own (a replay starts at 0 s, a bench log on the daemon's monotonic clock).
Formats with an absolute start date (BLF, ASC, MF4) get one only where the times are Unix
times; the relative times are kept to the format's resolution either way.

The output is written under a temporary name beside OUT and takes OUT's name only when
complete (rig.outputs).
"""
from datetime import datetime, timezone
from hashlib import md5
import json
from pathlib import Path

from rig.errors import RigInputError
from rig.outputs import OutputFile, check_output_path, progress_bar
from tools.logs.mcap_log import read_log

FRAME_SUFFIXES = (".blf", ".asc", ".log", ".trc")
SUFFIXES = FRAME_SUFFIXES + (".mf4", ".csv")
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


def frames(log, db):
    """The log's CAN frames as python-can Messages in time order (a cycle's received
    frames before its sent ones), and how many items were malformed."""
    import can
    by_id = {m.frame_id: m for m in db.messages}
    out, malformed = [], 0
    for topic, is_rx in (("/can/rx", True), ("/can/tx", False)):
        if topic not in log.channels:
            continue
        ch = log.channels[topic]
        for t_ns, payload in zip(ch.times_ns, ch.payloads):
            for item in payload.get("items", ()):
                try:
                    fid, data = int(item["id"]), bytes.fromhex(item["data"])
                except (KeyError, TypeError, ValueError):
                    malformed += 1
                    continue
                m = by_id.get(fid)
                ext = m.is_extended_frame if m is not None else fid > 0x7FF
                fd = (m.is_fd if m is not None else False) or len(data) > 8
                out.append((t_ns, 0 if is_rx else 1, can.Message(
                    timestamp=t_ns * 1e-9, arbitration_id=fid, data=data, is_extended_id=ext,
                    is_fd=fd, bitrate_switch=fd, is_rx=is_rx, channel=0)))
    out.sort(key=lambda x: (x[0], x[1]))
    return [m for _, _, m in out], malformed


def _progress(iterable, total, desc, progress):
    return progress_bar(desc, total, "frame", iterable) if progress else iterable


def write_frames(msgs, path, progress=False):
    import can
    writer = can.Logger(str(path))
    try:
        for m in _progress(msgs, len(msgs), f"export {Path(path).suffix}", progress):
            writer.on_message_received(m)
    finally:
        writer.stop()


def _start_time(msgs):
    """The MDF header's start time: the first frame's Unix time where times are dates, else
    the epoch (so that start + relative time gives back the log's times exactly)."""
    t0 = msgs[0].timestamp if msgs else 0.0
    start = float(int(t0)) if t0 >= UNIX_TIME_FROM_S else 0.0
    return start, datetime.fromtimestamp(start, tz=timezone.utc)


def write_mf4(log, msgs, db, dbc_text, path, progress=False):
    import numpy as np
    from asammdf import MDF, Signal
    from asammdf.blocks.source_utils import Source
    from can.io.mf4 import STD_DTYPE
    from can.util import len2dlc

    start, start_dt = _start_time(msgs)
    mdf = MDF(version="4.10")
    mdf.header.start_time = start_dt
    run = log.metadata.get("rig.run", {})
    mdf.header.comment = json.dumps({"rig.run": run, "rig.versions":
                                     log.metadata.get("rig.versions", {})}, sort_keys=True)
    config = log.metadata.get("rig.config", {})
    mdf.attach(json.dumps(config, sort_keys=True).encode(), file_name="rig_config.json",
               comment="the run's full configuration (bench, plant, tables, scenario, DBC)",
               mime="application/json", embedded=True)

    # decoded signals: one group per DBC message, in each direction it was seen
    by_id = {}
    for m in msgs:
        by_id.setdefault(m.arbitration_id, []).append(m)
    groups = [(db.get_message_by_frame_id(fid), ms) for fid, ms in sorted(by_id.items())
              if fid in {x.frame_id for x in db.messages}]
    for message, ms in _progress(groups, len(groups), "export .mf4 signals", progress):
        t = np.array([x.timestamp for x in ms]) - start
        decoded = [message.decode(bytes(x.data), decode_choices=False, scaling=True)
                   for x in ms]
        sigs = []
        for s in message.signals:
            values = np.array([d[s.name] for d in decoded], dtype=float)
            sigs.append(Signal(samples=values, timestamps=t, name=s.name,
                               unit=s.unit or "",
                               comment=s.comment or ""))
        sender = ",".join(message.senders) or "unknown"
        mdf.append(sigs, acq_name=message.name,
                   comment=f"{message.name} (0x{message.frame_id:x}) from {sender}: "
                           f"{message.comment or ''}".strip())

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
    (empty where a topic has no message at that time)."""
    import csv
    chans = [log.topic(t) for t in topics]
    rows = {}
    for i, ch in enumerate(chans):
        for t, p in zip(ch.times_ns, ch.payloads):
            rows.setdefault(t, [None] * len(chans))[i] = p
    with open(path, "x", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["log_time_s"] + [f"{ch.topic}.{f}" for ch in chans for f in ch.fields])
        for t in sorted(rows):
            out = [f"{t * 1e-9:.9f}"]
            for ch, p in zip(chans, rows[t]):
                for f in ch.fields:
                    v = None if p is None else p.get(f)
                    out.append("" if v is None else json.dumps(v) if isinstance(v, (list, dict))
                               else v)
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
    check_output_path(out_path, "OUT")
    if suffix == ".csv":
        log = read_log(log_path, decode=None)
        topics = list(topics) or ["/rig/sensors", "/rig/commands"]
        for t in topics:
            log.topic(t)             # an unknown topic is refused before anything is written
        with OutputFile(out_path, "OUT") as out:
            write_topics_csv(log, topics, out.temp)
            out.commit()
        return {"format": "csv", "topics": topics, "rows": None, "path": str(out_path)}
    log = read_log(log_path, decode=set(FRAME_TOPICS))
    if not any(t in log.channels for t in FRAME_TOPICS):
        raise RigInputError(log.path, "the log has no CAN frames (/can/rx, /can/tx)")
    dbc_text, db = _dbc(log)
    msgs, malformed = frames(log, db)
    with OutputFile(out_path, "OUT") as out:
        if suffix == ".mf4":
            write_mf4(log, msgs, db, dbc_text, out.temp, progress)
        else:
            write_frames(msgs, out.temp, progress)
        out.commit()
    rx = sum(1 for m in msgs if m.is_rx)
    return {"format": suffix[1:], "frames": len(msgs), "received": rx, "sent": len(msgs) - rx,
            "malformed_items": malformed, "damage": len(log.damage), "path": str(out_path)}
