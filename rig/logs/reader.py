"""Read any MCAP log sequentially, as far as it is readable, and say what was not.

The reader walks the file record by record itself (each record states its length), so
that one damaged chunk costs that chunk only: it is reported (where, how many bytes, why)
and reading goes on with the next record. A log whose writer was killed has no footer and
may end inside a record: everything before is read and the log is marked unfinished. A
file that is not MCAP (bad magic), or whose damage leaves nothing to read, is refused with a
RigInputError naming the file.

Logs of other tools read too: JSON channels without a schema get their fields from the
payloads; CDR channels with a flat `ros2msg` schema (a `TYPE NAME` line a field, of the
fixed-size primitives: the rig's own CDR encoding) are decoded to the same objects as JSON
ones (a non-finite value as None, as JSON logs write it); channels in other encodings
(protobuf, nested ROS messages, ...) are listed with their message counts and marked not
decodable; a payload that is not an object (or a CDR message of the wrong length or
header) is counted as malformed, not used.
"""
import stat
import struct
import zlib
from dataclasses import dataclass, field
from io import BytesIO
from pathlib import Path

import orjson
from mcap.data_stream import ReadDataStream
from mcap.exceptions import McapError
from mcap.opcode import Opcode
from mcap.records import Channel, Chunk, Footer, Message, Metadata, Schema

from rig.errors import RigInputError

MAGIC = b"\x89MCAP0\r\n"
JSON_ENCODINGS = ("json",)
CDR_HEADERS = (b"\x00\x01\x00\x00",)      # plain CDR, little-endian (what ROS 2 writes)
ROS2_PRIMITIVES = {"float64": "d", "float32": "f", "int64": "q", "uint64": "Q", "int32": "i",
                   "uint32": "I", "int16": "h", "uint16": "H", "int8": "b", "uint8": "B",
                   "bool": "?", "byte": "B", "char": "B"}
FIELD_NAME = __import__("re").compile(r"^[A-Za-z][A-Za-z0-9_]*$")


def ros2msg_lines(definition):
    """[(type, name)] of a flat ros2msg definition (text): one `TYPE NAME` line a field of
    the fixed-size primitives, comments and blank lines allowed; None where it is not one
    (a nested type, an array, a constant, a name twice)."""
    out, names = [], set()
    for line in definition.splitlines():
        line = line.split("#", 1)[0].strip()
        if not line:
            continue
        parts = line.split()
        if len(parts) != 2 or parts[0] not in ROS2_PRIMITIVES \
                or not FIELD_NAME.fullmatch(parts[1]) or parts[1] in names:
            return None
        names.add(parts[1])
        out.append((parts[0], parts[1]))
    return out or None


def cdr_decoder(definition):
    """(fields, decode) of a flat ros2msg definition (text), decode(bytes) -> {field: value}
    or None for a message of another length or header; None where the definition is not a
    flat list of primitives (comments and blank lines allowed). CDR aligns each primitive
    to its size from the end of the 4-byte header."""
    import math
    lines = ros2msg_lines(definition)
    if lines is None:
        return None
    fields, codes, pos = [], "<", 0
    for type_, name in lines:
        code = ROS2_PRIMITIVES[type_]
        size = struct.calcsize("<" + code)
        pad = -pos % size
        codes += "x" * pad + code
        pos += pad + size
        fields.append(name)
    body = struct.Struct(codes)
    n, unpack, floats = 4 + body.size, body.unpack_from, "d" in codes or "f" in codes
    names = tuple(fields)
    isfinite = math.isfinite

    def decode(data):
        if len(data) != n or data[:4] not in CDR_HEADERS:
            return None
        values = unpack(data, 4)
        if floats:
            values = [v if not isinstance(v, float) or isfinite(v) else None for v in values]
        return dict(zip(names, values))
    return names, decode
RECORD_HEADER = struct.Struct("<BQ")
KNOWN_OPCODES = {int(o) for o in Opcode}
MAX_RECORD_BYTES = 1 << 31


def _loads(data):
    """A JSON payload or schema of the log, read as hostile: orjson, which refuses nesting
    past 1024 levels and a number past a double's range (a 401-digit integer, 1e400) and
    NaN, so that nothing of the log reaches the analyses as an integer they cannot turn
    into a float, or as an infinity. Raises ValueError (orjson.JSONDecodeError is one)."""
    return orjson.loads(data)


class _Damaged(Exception):
    pass


@dataclass
class ChannelLog:
    topic: str
    fields: tuple
    encoding: str = "json"
    count: int = 0
    first_ns: int | None = None
    last_ns: int | None = None
    malformed: int = 0            # payloads that are not a JSON object
    times_ns: list = field(default_factory=list, repr=False)
    payloads: list = field(default_factory=list, repr=False)
    schemaless: bool = False
    cdr: object = field(default=None, repr=False)     # a CDR channel's decode, or None

    @property
    def decodable(self):
        return self.encoding in JSON_ENCODINGS or self.cdr is not None


@dataclass
class RigLog:
    path: Path
    finished: bool
    channels: dict            # topic -> ChannelLog
    metadata: dict            # name -> dict
    stop_reason: str = ""
    damage: list = field(default_factory=list)   # {"offset", "bytes", "problem"}

    @property
    def message_count(self):
        return sum(c.count for c in self.channels.values())

    @property
    def loop_offset_ns(self):
        """Log time less the loop's own time (rig.logs.channels.loop_time_offset_ns)."""
        from rig.logs.channels import loop_time_offset_ns
        return loop_time_offset_ns(self.metadata)

    def config(self, name):
        """The configuration document `name` (bench.toml, plant.toml, ...) of the run, from
        the log's rig.config metadata, as a dict; None where the log has none. Anything
        else there (not JSON, nested past reason, not an object: a forged or foreign log)
        is refused naming the log and the document."""
        from rig.errors import RigInputError
        text = self.metadata.get("rig.config", {}).get(name)
        if text is None:
            return None
        try:
            doc = _loads(text)
        except ValueError as exc:
            raise RigInputError(self.path, f"metadata rig.config {name}: not JSON ({exc})") \
                from None
        if not isinstance(doc, dict):
            raise RigInputError(self.path, f"metadata rig.config {name}: not a JSON object")
        return doc

    @property
    def start_ns(self):
        starts = [c.first_ns for c in self.channels.values() if c.first_ns is not None]
        return min(starts) if starts else 0

    @property
    def end_ns(self):
        ends = [c.last_ns for c in self.channels.values() if c.last_ns is not None]
        return max(ends) if ends else 0

    def topic(self, name):
        """Find a topic by full name ('/rig/sensors') or short name ('sensors')."""
        return find_topic(self.path, self.channels, name)

    def rows(self, topic):
        """Decoded payloads of a topic (only if it was loaded with decode)."""
        ch = self.topic(topic)
        return ch.times_ns, ch.payloads


def find_topic(path, channels, name):
    """A decodable channel of `channels` (topic -> channel) by full name ('/rig/sensors')
    or short name ('sensors'), or RigInputError naming the log's topics."""
    ch = None
    if name in channels:
        ch = channels[name]
    for cand in (f"/{name}", f"/rig/{name}", f"/can/{name}", f"/plant/{name}"):
        if ch is None and cand in channels:
            ch = channels[cand]
    if ch is None:
        raise RigInputError(path, f"no topic {name!r}; topics: "
                                  f"{', '.join(channels) or 'none'}")
    if not ch.decodable:
        raise RigInputError(path, f"topic {ch.topic} is in {ch.encoding!r} encoding, "
                                  f"which the rig does not decode")
    return ch


class _Reader:
    """State of one pass over a file."""

    def __init__(self, path, decode):
        self.path = path
        self.decode = decode
        self.by_id = {}
        self.channels = {}
        self.schemas = {}
        self.metadata = {}
        self.finished = False
        self.damage = []
        self.stop_reason = ""
        self.raw = {}             # topic -> (its Channel record, its Schema record or None)

    def record(self, opcode, body):
        """One record's body (any level). Raises _Damaged for a body that does not parse."""
        stream = ReadDataStream(BytesIO(body))
        try:
            if opcode == Opcode.SCHEMA:
                rec = Schema.read(stream)
                self.schemas[rec.id] = rec
            elif opcode == Opcode.CHANNEL:
                self.channel(Channel.read(stream))
            elif opcode == Opcode.MESSAGE:
                self.message(Message.read(stream, len(body)))
            elif opcode == Opcode.CHUNK:
                self.chunk(Chunk.read(stream))
            elif opcode == Opcode.METADATA:
                rec = Metadata.read(stream)
                if rec.name not in self.metadata:
                    self.metadata[rec.name] = dict(rec.metadata)
            elif opcode == Opcode.FOOTER:
                Footer.read(stream)
                self.finished = True
        except _Damaged:
            raise
        except (McapError, struct.error, ValueError, UnicodeDecodeError, KeyError,
                IndexError, OverflowError, MemoryError) as exc:
            raise _Damaged(f"{Opcode(opcode).name.lower()} record does not parse "
                           f"({type(exc).__name__})") from None

    def channel(self, rec):
        if rec.id in self.by_id:          # repeated in the summary section
            return
        fields = ()
        sch = self.schemas.get(rec.schema_id)
        if rec.message_encoding == "cdr" and sch is not None and sch.encoding == "ros2msg":
            try:
                found = cdr_decoder(sch.data.decode())
            except UnicodeDecodeError:
                found = None
            cl = ChannelLog(rec.topic, found[0] if found else (), encoding="cdr",
                            cdr=found[1] if found else None)
            self._add_channel(rec, cl)
            return
        schemaless = sch is None or sch.encoding != "jsonschema"
        if not schemaless:
            try:
                props = _loads(sch.data).get("properties", {})
                fields = tuple(props) if isinstance(props, dict) else ()
            except (ValueError, AttributeError, UnicodeDecodeError):
                schemaless = True
        cl = ChannelLog(rec.topic, fields, encoding=rec.message_encoding, schemaless=schemaless)
        self._add_channel(rec, cl)

    def _add_channel(self, rec, cl):
        self.by_id[rec.id] = cl
        if rec.topic in self.channels:      # two channels, one topic: keep both apart
            cl.topic = f"{rec.topic}#{rec.id}"
        self.channels[cl.topic] = cl
        self.raw[cl.topic] = (rec, self.schemas.get(rec.schema_id))

    def message(self, rec):
        cl = self.by_id.get(rec.channel_id)
        if cl is None:
            return
        cl.count += 1
        if cl.first_ns is None:
            cl.first_ns = rec.log_time
        cl.last_ns = rec.log_time
        if not cl.decodable or (self.decode is not None and cl.topic not in self.decode):
            return
        if cl.cdr is not None:
            payload = cl.cdr(rec.data)
        else:
            try:
                payload = _loads(rec.data)
            except (ValueError, UnicodeDecodeError):
                payload = None
        if not isinstance(payload, dict):
            cl.malformed += 1
            return
        if cl.schemaless:
            new = [k for k in payload if k not in cl.fields]
            if new:
                cl.fields = cl.fields + tuple(new)
        cl.times_ns.append(rec.log_time)
        cl.payloads.append(payload)

    def chunk(self, rec):
        try:
            if rec.compression == "zstd":
                import zstandard
                data = zstandard.ZstdDecompressor().decompress(
                    rec.data, max_output_size=rec.uncompressed_size)
            elif rec.compression == "lz4":
                import lz4.frame
                data = lz4.frame.decompress(rec.data)
            elif rec.compression == "":
                data = rec.data
            else:
                raise _Damaged(f"chunk compression {rec.compression!r} is not supported")
        except _Damaged:
            raise
        except Exception as exc:   # zstandard.ZstdError, lz4's RuntimeError: bad bytes
            raise _Damaged(f"chunk does not decompress ({type(exc).__name__})") from None
        if len(data) != rec.uncompressed_size:
            raise _Damaged("chunk decompresses to the wrong size")
        if rec.uncompressed_crc != 0 and zlib.crc32(data) != rec.uncompressed_crc:
            raise _Damaged("chunk CRC does not match its data")
        pos = 0
        while pos < len(data):
            if pos + 9 > len(data):
                raise _Damaged("chunk ends inside a record")
            opcode, length = RECORD_HEADER.unpack_from(data, pos)
            end = pos + 9 + length
            if end > len(data):
                raise _Damaged("chunk record runs past the chunk")
            if opcode in (Opcode.SCHEMA, Opcode.CHANNEL, Opcode.MESSAGE):
                self.record(opcode, data[pos + 9:end])
            pos = end


def series(log, topic, fields):
    """(t_s from the log's start, {field: float array}) of fields of a topic, or LookupError
    naming the first one the log lacks."""
    import numpy as np
    ch = log.channels.get(topic)
    missing = [f for f in fields if ch is None or f not in ch.fields]
    if missing:
        raise LookupError(f"the log has no {topic} {missing[0]}")
    if hasattr(log, "blocks"):          # a rig.logs.columns.LogFile: the columns read
        b = log.read(topic, tuple(fields))
        return (b.t_ns - log.start_ns) * 1e-9, {f: b.columns[f].astype(float)
                                                 for f in fields}
    t = (np.array(ch.times_ns, dtype=np.int64) - log.start_ns) * 1e-9
    return t, {f: np.array([p[f] for p in ch.payloads], dtype=float) for f in fields}


def segments(path):
    """The files of a split log named by its run's path (rig-DATE.mcap for
    rig-DATE-0000.mcap, rig-DATE-0001.mcap, ...), in order; [] where there are none."""
    from rig.logs.writer_process import segment_of
    path = Path(path)
    try:
        found = sorted((seg[1], p) for p in path.parent.iterdir()
                       if (seg := segment_of(p)) is not None and seg[0] == path)
    except OSError:
        return []
    return [p for _, p in found]


def read_log(path, decode=None):
    """Read the log at path. decode: topics whose payloads are decoded (None: all).

    A split log (the bench daemon's `[log] split_every_s` / `split_bytes`) is read as one
    run by its run's path, rig-DATE.mcap for its files rig-DATE-0000.mcap ...: the files in
    order, their messages joined; a file missing from the sequence is refused, naming it."""
    path = Path(path)
    if not path.exists() and not path.is_symlink():
        parts = segments(path)
        if parts:
            return _read_run(path, parts, decode)
    return _read_file(path, decode)


def _read_run(path, parts, decode):
    """One RigLog of a split log's files: each read as any log (its damage its own, named
    by file), the channels joined in order. A file missing from the numbering is a gap,
    reported in the damage with the time it leaves empty (`gaps`), and the
    log is then not finished. Finished when every file is and none is missing."""
    from rig.logs.writer_process import segment_of
    logs = [_read_file(p, decode) for p in parts]
    indices = [segment_of(p)[1] for p in parts]
    check_segments(path, logs, indices)
    channels = {}
    for log in logs:
        for topic, c in log.channels.items():
            m = channels.get(topic)
            if m is None:
                channels[topic] = m = ChannelLog(c.topic, c.fields, c.encoding,
                                                 schemaless=c.schemaless, cdr=c.cdr)
            m.count += c.count
            m.malformed += c.malformed
            if c.first_ns is not None:
                m.first_ns = c.first_ns if m.first_ns is None else m.first_ns
                m.last_ns = c.last_ns
            m.times_ns.extend(c.times_ns)
            m.payloads.extend(c.payloads)
    missing = gaps(logs, indices)
    damage = missing + [{**d, "file": log.path.name} for log in logs for d in log.damage]
    stop, meta = run_outcome(parts, logs, missing)
    return RigLog(path=path, finished=all(log.finished for log in logs) and not damage,
                  channels=channels, metadata=meta, stop_reason=stop, damage=damage)


def run_outcome(parts, logs, missing):
    """(stop reason, metadata) of a split run's files `parts`: why the last unfinished file
    stopped, or else which files are missing (`gaps`' entries); the first file's metadata
    with rig.segments (how many files, the first and last). logs: what each file says of
    itself (.path, .finished, .stop_reason, .metadata)."""
    unfinished = [log for log in logs if not log.finished]
    stop = "" if not unfinished else \
        f"{unfinished[-1].path.name}: {unfinished[-1].stop_reason or 'damaged'}"
    names = [d["missing"] for d in missing]
    if names and not stop:
        stop = f"file{'s' if len(names) > 1 or ',' in names[0] else ''} " \
               f"{', '.join(names)} of the run missing"
    meta = dict(logs[0].metadata)
    meta["rig.segments"] = {"files": str(len(logs)), "first": parts[0].name,
                            "last": parts[-1].name}
    return stop, meta


def gaps(logs, indices):
    """The damage entries of the files missing from a split log's numbering: for each run
    of missing files, the file after it, the missing numbers and the log times between
    the last message before and the first after (from_ns, to_ns) where both are known.
    logs: what each file present says of itself (.path, .channels with first/last_ns)."""
    out = []
    expected, previous = 0, None
    for log, idx in zip(logs, indices):
        if idx != expected:
            names = ", ".join(f"{i:04d}" for i in range(expected, idx))
            many = "s" if idx - expected > 1 else ""
            gap = {"file": log.path.name, "offset": 0, "bytes": 0, "missing": names,
                   "problem": f"file{many} {names} of the run missing: no messages between "
                              f"{'the end of ' + previous.path.name if previous else 'the run start'}"
                              f" and the start of {log.path.name}"}
            ends = [c.last_ns for c in previous.channels.values()
                    if c.last_ns is not None] if previous else []
            starts = [c.first_ns for c in log.channels.values() if c.first_ns is not None]
            if ends and starts:
                gap["from_ns"], gap["to_ns"] = max(ends), min(starts)
            out.append(gap)
        expected, previous = idx + 1, log
    return out


def check_segments(path, logs, indices):
    """A split log's files are one run's by what they say of themselves, not by their
    names: each file's rig.segment names this run and its own place in it, every file
    carries the first one's run (its kind, article and wall-clock start), and each file's
    messages begin where the previous one's ended."""
    first_run = logs[0].metadata.get("rig.run")
    previous_end = None
    for i, log in enumerate(logs):
        name = log.path.name
        seg = log.metadata.get("rig.segment")
        if not isinstance(seg, dict):
            raise RigInputError(log.path, f"split log {path.name}: {name} is not a segment "
                                          f"of a rig run (no rig.segment metadata)")
        if seg.get("run") != path.name or seg.get("index") != str(indices[i]):
            raise RigInputError(log.path, f"split log {path.name}: {name} says it is file "
                                          f"{seg.get('index')!r} of {seg.get('run')!r}, not "
                                          f"file {indices[i]} of {path.name}")
        run = log.metadata.get("rig.run")
        if not isinstance(run, dict) or first_run is None or any(
                run.get(k) != first_run.get(k) for k in ("kind", "article", "start_utc")):
            raise RigInputError(log.path, f"split log {path.name}: {name} is another run's "
                                          f"(its rig.run differs from {logs[0].path.name}'s)")
        times = [c.first_ns for c in log.channels.values() if c.first_ns is not None]
        if previous_end is not None and times and min(times) < previous_end:
            raise RigInputError(log.path, f"split log {path.name}: {name} begins before "
                                          f"the file before it ends: its files are out of "
                                          f"order")
        ends = [c.last_ns for c in log.channels.values() if c.last_ns is not None]
        previous_end = max(ends) if ends else previous_end


def _read_file(path, decode=None):
    path = Path(path)
    r = _Reader(path, decode)
    for _ in walk(path, r, file_size(path)):
        pass
    return finish_read(path, r)


def file_size(path):
    """The size of the log file at path, or RigInputError where it is none to read: missing,
    a folder, a FIFO or device, empty."""
    try:
        st = path.stat()
    except FileNotFoundError:
        raise RigInputError(path, "log file not found") from None
    except OSError as exc:
        raise RigInputError(path, f"cannot read: {exc.strerror}") from None
    if stat.S_ISDIR(st.st_mode):
        raise RigInputError(path, "is a directory, not an MCAP log")
    if not stat.S_ISREG(st.st_mode):
        raise RigInputError(path, "is not a regular file (a FIFO or device), not an MCAP log")
    size = st.st_size
    if size == 0:
        raise RigInputError(path, "empty file, not an MCAP log")
    return size


def finish_read(path, r):
    """The RigLog of a walk's _Reader, or RigInputError where nothing could be read."""
    if not r.channels:
        if r.damage:
            d = r.damage[0]
            raise RigInputError(path, f"corrupt MCAP data at byte {d['offset']}: "
                                      f"{d['problem']}; no channel could be read")
        raise RigInputError(path, "no readable channels (truncated before the first chunk)")
    return RigLog(path=path, finished=r.finished and not r.stop_reason and not r.damage,
                  channels=r.channels, metadata=r.metadata, stop_reason=r.stop_reason,
                  damage=r.damage)


def walk(path, r, size):
    """Walk the file at path record by record into the _Reader r, yielding after each
    top-level record (so that a streaming reader can take what r has gathered so far and
    clear it); r.stop_reason says why the walk ended early, r.damage what it skipped."""
    try:
        fh = path.open("rb")
    except OSError as exc:
        raise RigInputError(path, f"cannot read: {exc.strerror}") from None
    with fh:
        magic = fh.read(8)
        if magic != MAGIC:
            if MAGIC.startswith(magic):
                raise RigInputError(path, "file ends inside the MCAP magic: nothing written")
            raise RigInputError(path, "not an MCAP file (bad magic bytes at the start)")
        pos = 8
        while not r.finished:
            head = fh.read(9)
            if len(head) < 9:
                r.stop_reason = ("file ends before the writer finished it" if not head
                                 else "file ends inside a record (writer did not finish it)")
                break
            opcode, length = RECORD_HEADER.unpack(head)
            end = pos + 9 + length
            if opcode not in KNOWN_OPCODES and opcode < 0x80:
                r.damage.append({"offset": pos, "bytes": size - pos,
                                 "problem": f"unknown record type 0x{opcode:02x}: the rest of "
                                            f"the file cannot be followed"})
                break
            if end > size or length > MAX_RECORD_BYTES:
                tail_ok = _ends_with_magic(fh, size)
                if tail_ok:       # a finished file whose record length is wrong: damage
                    r.damage.append({"offset": pos, "bytes": size - pos,
                                     "problem": "record length runs past the end of the file; "
                                                "the rest cannot be followed"})
                else:
                    r.stop_reason = "file ends inside a record (writer did not finish it)"
                break
            fh.seek(pos + 9)
            body = fh.read(length)
            try:
                r.record(opcode, body)
            except _Damaged as exc:
                r.damage.append({"offset": pos, "bytes": 9 + length, "problem": str(exc)})
            pos = end
            yield pos
        if r.finished and fh.read(8) != MAGIC:
            r.stop_reason = "end magic missing"


def _ends_with_magic(fh, size):
    if size < 16:
        return False
    here = fh.tell()
    fh.seek(size - 8)
    tail = fh.read(8)
    fh.seek(here)
    return tail == MAGIC
