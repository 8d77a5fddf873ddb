"""A log's topics as columns: streaming reads into NumPy arrays, in bounded memory.

`open_log(path)` reads what a log holds without decoding a message: its channels, their
message counts and time spans, its metadata. A finished file (one with a summary) is read
through the summary only: the chunk indexes, the statistics and the metadata indexes, a few
kilobytes whatever the log's length. A file without one (its writer was killed) or with a
damaged one is walked record by record by the damage-tolerant reader (rig.logs.reader),
which reports what it could not read. A split log's run path (rig-DATE.mcap for its files
rig-DATE-0000.mcap ...) opens as one log; a file missing from the sequence is a gap,
reported in `damage` with the time span it leaves empty, not a refusal.

`LogFile.blocks(topic, fields, start_ns, end_ns)` then yields a topic's messages in file
order as Blocks: their log times (int64 ns) and one array per field, a chunk of the file at
a time. Through the indexes only the chunks whose time span meets [start_ns, end_ns] are
read, and in them only the topic's messages (their offsets from the chunk's message
index); a CDR channel's payloads are gathered with one fancy index and viewed as a
structured dtype, never a Python object per message. JSON payloads are decoded with
orjson into the columns their schema types say. Both ends of a time range are inclusive.

Columns: an integer field is int64, a number float64 (a non-finite value, which JSON logs
write as null, is NaN in either encoding), a boolean bool, a string or anything else an
object array (None where a message lacks it). A payload that is not an object, or a CDR
message of the wrong length or header, is malformed: counted in the topic, never a row.
"""
import collections
import math
import os
import struct
import zlib
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from rig.errors import RigInputError
from rig.logs import reader as _reader

ROS2_DTYPES = {"float64": "<f8", "float32": "<f4", "int64": "<i8", "uint64": "<u8",
               "int32": "<i4", "uint32": "<u4", "int16": "<i2", "uint16": "<u2",
               "int8": "i1", "uint8": "u1", "bool": "?", "byte": "u1", "char": "u1"}
JSON_KINDS = {"integer": "int", "number": "float", "boolean": "bool", "string": "str"}
MESSAGE_HEAD = 31      # opcode u8, length u64, channel u16, sequence u32, log and publish u64
SCAN_BLOCK_ROWS = 8192
# chunks read, decompressed and CRC-checked ahead of the decode, by this many threads: the
# decompression is most of a read and zstd and zlib release the GIL; 4 chunks of ~1 MiB
READERS = min(4, os.cpu_count() or 1)
AHEAD = 4
CHUNK_HEAD = 9 + 32 + 8       # opcode, length; times, sizes, CRC, compression's length; ...
MAX_CHUNK_BYTES = 1 << 31     # as the walking reader's MAX_RECORD_BYTES


@dataclass
class Block:
    """Some consecutive messages of one topic: t_ns (int64, log time) and columns
    {field: array}, all of one length."""
    t_ns: np.ndarray
    columns: dict

    def __len__(self):
        return len(self.t_ns)


@dataclass
class Topic:
    """What a log says of one channel, before any message is decoded."""
    topic: str
    channel_id: int
    encoding: str
    fields: tuple
    kinds: tuple = ()             # "int", "float", "bool", "str" or "any", one a field
    count: int = 0
    first_ns: int | None = None
    last_ns: int | None = None
    malformed: int = 0            # found so far by the blocks read
    schemaless: bool = False
    dtype: object = field(default=None, repr=False)   # a CDR channel's structured dtype
    discovered: bool = False      # a schemaless topic's fields found by reading it
    props: dict = field(default_factory=dict, repr=False)   # a JSON schema's properties

    @property
    def decodable(self):
        return self.encoding == "json" or self.dtype is not None


def cdr_dtype(definition):
    """(fields, kinds, structured dtype with the 4-byte header as field '_cdr') of a flat
    ros2msg definition, or None where it is not one (rig.logs.reader.cdr_decoder's rule,
    with CDR's alignment of each primitive to its size from the end of the header)."""
    lines = _reader.ros2msg_lines(definition)
    if lines is None:
        return None
    names, formats, offsets, kinds = [], [], [], []
    pos = 0
    for type_, name in lines:
        fmt = np.dtype(ROS2_DTYPES[type_])
        pos += -pos % fmt.itemsize
        names.append(name)
        formats.append(fmt)
        offsets.append(4 + pos)
        kinds.append("float" if fmt.kind == "f" else "bool" if fmt.kind == "b" else "int")
        pos += fmt.itemsize
    if not names:
        return None
    dtype = np.dtype({"names": ["_cdr"] + names, "formats": ["<u4"] + formats,
                      "offsets": [0] + offsets, "itemsize": 4 + pos})
    return tuple(names), tuple(kinds), dtype


CDR_HEADER_U32 = struct.unpack("<I", _reader.CDR_HEADERS[0])[0]


def cdr_columns(raw, dtype, fields):
    """(rows kept as a bool mask, {field: array}) of CDR payloads `raw` (uint8, one row of
    dtype.itemsize bytes each): rows whose header is not little-endian plain CDR are not
    kept; a non-finite float is NaN."""
    rec = raw.reshape(-1).view(dtype)
    ok = rec["_cdr"] == CDR_HEADER_U32
    out = {}
    for f in fields:
        col = rec[f][ok]
        if col.dtype.kind == "f":
            col = np.where(np.isfinite(col), col, np.nan).astype(np.float64)
        elif col.dtype.kind in "iu":
            col = col.astype(np.int64)
        out[f] = col
    return ok, out


def json_columns(payloads, fields, kinds):
    """{field: array} of decoded JSON payloads (dicts), by each field's kind; a value that
    is not of its kind is NaN in a number column (None in others), as the dict readers
    take a null."""
    out = {}
    for f, kind in zip(fields, kinds):
        values = [p.get(f) for p in payloads]
        if kind in ("int", "float"):
            if kind == "int" and all(type(v) is int for v in values):
                try:
                    out[f] = np.array(values, dtype=np.int64)
                    continue
                except OverflowError:
                    pass
            out[f] = np.array([v if isinstance(v, (int, float)) and not isinstance(v, bool)
                               and math.isfinite(v) else math.nan for v in values],
                              dtype=np.float64)
        elif kind == "bool" and all(type(v) is bool for v in values):
            out[f] = np.array(values, dtype=bool)
        elif kind == "any" and values and all(type(v) is int for v in values) \
                and all(-(1 << 63) <= v < (1 << 63) for v in values):
            out[f] = np.array(values, dtype=np.int64)
        elif kind == "any" and values and all(
                v is None or (isinstance(v, (int, float)) and not isinstance(v, bool))
                for v in values) and any(v is not None for v in values):
            out[f] = np.array([math.nan if v is None or not math.isfinite(v) else v
                               for v in values], dtype=np.float64)
        else:
            arr = np.empty(len(values), dtype=object)
            arr[:] = values
            out[f] = arr
    return out


def _json_kinds(schema_data, fields):
    try:
        props = _reader._loads(schema_data).get("properties", {})
    except (ValueError, AttributeError):
        return ("any",) * len(fields)
    return tuple(JSON_KINDS.get(props.get(f, {}).get("type"), "any")
                 if isinstance(props.get(f), dict) else "any" for f in fields)


class LogFile:
    """One log (a file, or a split log's run) opened for columnar reads; see the module.
    path, finished, stop_reason, damage, metadata, topics {topic: Topic}, indexed (read
    through its summary rather than walked)."""

    def __init__(self, path, finished, stop_reason, metadata, topics, parts, gaps=None):
        self.path = Path(path)
        self._finished = finished
        self.stop_reason = stop_reason
        self.metadata = metadata
        self.topics = topics
        self._parts = parts          # [(_File, {topic: Topic of that file})]
        self._gaps = gaps            # a split run's missing files (None: one file)

    @property
    def damage(self):
        """What could not be read: each file's damage as its reads find it (a split run's
        naming its file) after the run's gaps."""
        if self._gaps is None:
            return self._parts[0][0].damage
        return self._gaps + [{**d, "file": f.path.name} for f, _ in self._parts
                             for d in f.damage]

    @property
    def finished(self):
        """Whether the writer finished every file and nothing was found damaged (so far:
        a chunk is checked when a read reaches it)."""
        return self._finished and not self.damage

    @property
    def indexed(self):
        return all(f.summary is not None for f, _ in self._parts)

    loop_offset_ns = _reader.RigLog.loop_offset_ns

    @property
    def attachments(self):
        """[{name, media_type, bytes}] of the attachments the summaries index (the run's
        configuration files); a file without a summary lists none."""
        out = []
        for part, _ in self._parts:
            for a in (part.summary.attachment_indexes if part.summary is not None else ()):
                entry = {"name": a.name, "media_type": a.media_type, "bytes": a.data_size}
                if entry not in out:
                    out.append(entry)
        return out

    @property
    def channels(self):
        """The topics, by the dict reader's name for them."""
        return self.topics

    # what the dict reader's log says of itself, of the same channels
    message_count = _reader.RigLog.message_count
    start_ns = _reader.RigLog.start_ns
    end_ns = _reader.RigLog.end_ns
    config = _reader.RigLog.config

    def topic(self, name):
        """A topic by full name ('/rig/sensors') or short name ('sensors'), decodable, or
        RigInputError naming the topics there are. A topic without a schema (another
        tool's JSON) has the fields its payloads hold: found by reading it once."""
        t = _reader.find_topic(self.path, self.topics, name)
        if t.schemaless and not t.discovered:
            t.discovered = True
            for _ in self._blocks(t, (), None, None):
                pass
            for _, topics in self._parts:         # a split run's files: what each found
                mine = topics.get(t.topic)
                if mine is not None and mine is not t:
                    new = [f for f in mine.fields if f not in t.fields]
                    t.fields += tuple(new)
                    t.kinds += ("any",) * len(new)
        return t

    def verify(self):
        """Check every chunk of the log's indexed files that no read has checked yet (their
        CRC), so that `damage` and the counts speak of the whole file; a walked file was
        checked as it was walked."""
        for part, _ in self._parts:
            if part.summary is not None:
                part.verify()

    def blocks(self, topic, fields=None, start_ns=None, end_ns=None):
        """The topic's messages (see the module) as Blocks, in file order; fields: those
        wanted (None: all)."""
        return self._blocks(self.topic(topic), fields, start_ns, end_ns)

    def _blocks(self, t, fields, start_ns, end_ns):
        for f in fields or ():
            if f not in t.fields and not t.schemaless:
                raise RigInputError(self.path, f"topic {t.topic} has no field {f!r}; "
                                               f"fields: {', '.join(t.fields)}")
        for part, topics in self._parts:
            mine = topics.get(t.topic)
            if mine is None:
                continue
            for block in part.blocks(mine, fields, start_ns, end_ns):
                if len(block):
                    yield block
            if mine is not t:              # a split run's topic: its files' counts
                t.malformed = sum(tt.malformed for _, tts in self._parts
                                  if (tt := tts.get(t.topic)) is not None)

    def read(self, topic, fields=None, start_ns=None, end_ns=None):
        """All the blocks of a range as one Block (for what fits in memory)."""
        blocks = list(self.blocks(topic, fields, start_ns, end_ns))
        t = self.topic(topic)
        names = fields or t.fields
        if not blocks:
            dtypes = {"int": np.int64, "float": np.float64, "bool": bool}
            kinds = dict(zip(t.fields, t.kinds))
            return Block(np.zeros(0, np.int64), {f: np.zeros(0, dtypes.get(kinds.get(f), object))
                                                 for f in names})
        return Block(np.concatenate([b.t_ns for b in blocks]),
                     {f: np.concatenate([b.columns[f] for b in blocks]) for f in names})

    def count(self, topic, start_ns=None, end_ns=None):
        """Messages of a topic in [start_ns, end_ns], from the message indexes where the
        file has them (no message is read), else by reading them."""
        t = self.topic(topic)
        n = 0
        for part, topics in self._parts:
            mine = topics.get(t.topic)
            if mine is not None:
                n += part.count(mine, start_ns, end_ns)
        return n


class _File:
    """One MCAP file: its summary (None: walked) and where its chunks are."""

    def __init__(self, path, size):
        self.path = path
        self.size = size
        self.summary = None
        self.chunks = []
        self.checked = set()          # offsets of the chunks read (and CRC-checked) so far
        self.damage = []              # {"offset", "bytes", "problem"}, as reads find it

    # -- the indexed path ---------------------------------------------------------------
    def open_indexed(self):
        """(metadata, {topic: Topic}) from the file's summary, or None where it has none
        that the rig can trust (no footer, a summary that does not parse, no chunk
        indexes while it holds messages)."""
        from mcap.exceptions import McapError
        from mcap.reader import SeekingReader
        try:
            with self.path.open("rb") as fh:
                if not _reader._ends_with_magic(fh, self.size):
                    return None
                rd = SeekingReader(fh, validate_crcs=True)
                summary = rd.get_summary()
                if summary is None or summary.statistics is None:
                    return None
                stats = summary.statistics
                if stats.message_count and not summary.chunk_indexes:
                    return None
                metadata = {}
                for m in rd.iter_metadata():
                    metadata.setdefault(m.name, dict(m.metadata))
            self.chunks = sorted(summary.chunk_indexes, key=lambda c: c.chunk_start_offset)
            if any(not self._inside(c.chunk_start_offset, c.chunk_length)
                   or c.chunk_length < CHUNK_HEAD for c in self.chunks):
                return None       # an index that points outside the file: walk it instead
            topics = {}
            for cid in sorted(summary.channels):
                ch = summary.channels[cid]
                sch = summary.schemas.get(ch.schema_id)
                t = _topic_of(ch, sch)
                t.count = stats.channel_message_counts.get(cid, 0)
                if t.topic in topics:
                    t.topic = f"{t.topic}#{cid}"
                topics[t.topic] = t
            self._spans(topics)
        except (McapError, struct.error, ValueError, UnicodeDecodeError, KeyError,
                IndexError, OverflowError, MemoryError, EOFError, OSError, _Bad):
            self.chunks = []
            return None
        self.summary = summary
        return metadata, topics

    def _inside(self, offset, length):
        """Whether [offset, offset + length) lies inside the file."""
        return 0 <= offset and 0 <= length and offset + length <= self.size

    def _spans(self, topics):
        """Each topic's first and last log time: from the message indexes of the first and
        last chunk holding it (two small reads a topic)."""
        with self.path.open("rb") as fh:
            for t in topics.values():
                having = [c for c in self.chunks if t.channel_id in c.message_index_offsets]
                if not having or not t.count:
                    continue
                # the chunks that begin first and end last (file order need not be time's)
                a = min(having, key=lambda c: c.message_start_time)
                z = max(having, key=lambda c: c.message_end_time)
                first = self._index(fh, a, t.channel_id)
                last = first if z is a else self._index(fh, z, t.channel_id)
                if len(first) and len(last):
                    t.first_ns, t.last_ns = int(first[:, 0].min()), int(last[:, 0].max())

    def _index(self, fh, chunk, cid):
        """A chunk's message index of a channel as an (n, 2) uint64 array of (log time,
        offset in the chunk's records), in the order written."""
        offset = chunk.message_index_offsets[cid]
        if not self._inside(offset, 15):
            raise _Bad("message index offset points outside the file")
        fh.seek(offset)
        head = fh.read(15)
        if len(head) < 15:
            raise _Bad("message index runs past the end of the file")
        opcode, _length, channel, nbytes = struct.unpack("<BQHI", head)
        if opcode != 0x07 or channel != cid or nbytes % 16 \
                or not self._inside(offset + 15, nbytes):
            raise _Bad("message index record does not parse")
        data = fh.read(nbytes)
        if len(data) != nbytes:
            raise _Bad("message index runs past the end of the file")
        return np.frombuffer(data, dtype="<u8").reshape(-1, 2)

    def _records(self, fh, chunk):
        """A chunk's decompressed records, CRC checked."""
        if not self._inside(chunk.chunk_start_offset, chunk.chunk_length) \
                or chunk.chunk_length < CHUNK_HEAD:
            raise _Bad("chunk index points outside the file")
        fh.seek(chunk.chunk_start_offset)
        raw = fh.read(chunk.chunk_length)
        if len(raw) != chunk.chunk_length or raw[0] != 0x06:
            raise _Bad("chunk index points at no chunk")
        (start, end, usize, crc, clen) = struct.unpack_from("<QQQII", raw, 9)
        if usize > MAX_CHUNK_BYTES:
            raise _Bad(f"chunk says it decompresses to {usize} bytes")
        pos = 9 + 32 + clen
        if pos + 8 > len(raw):
            raise _Bad("chunk record does not parse")
        (rlen,) = struct.unpack_from("<Q", raw, pos)
        data = raw[pos + 8:pos + 8 + rlen]
        compression = raw[9 + 32:pos].decode("ascii", "replace")
        try:
            if compression == "zstd":
                import zstandard
                data = zstandard.ZstdDecompressor().decompress(data, max_output_size=usize)
            elif compression == "lz4":
                import lz4.frame
                data = lz4.frame.decompress(data)
            elif compression != "":
                raise _Bad(f"chunk compression {compression!r} is not supported")
        except _Bad:
            raise
        except Exception as exc:   # zstandard.ZstdError, lz4's RuntimeError: bad bytes
            raise _Bad(f"chunk does not decompress ({type(exc).__name__})") from None
        if len(data) != usize:
            raise _Bad("chunk decompresses to the wrong size")
        if crc != 0 and zlib.crc32(data) != crc:
            raise _Bad("chunk CRC does not match its data")
        return data

    def count(self, t, start_ns, end_ns):
        """Messages of topic t in the range, less those of chunks found damaged."""
        if self.summary is None:
            if start_ns is None and end_ns is None:
                return t.count
            return sum(len(b) for b in self.blocks(t, (), start_ns, end_ns))
        lo, hi = _range(start_ns, end_ns)
        damaged = {d["offset"] for d in self.damage}
        whole = start_ns is None and end_ns is None
        n = t.count if whole else 0
        with self.path.open("rb") as fh:
            for c in self.chunks:
                if t.channel_id not in c.message_index_offsets or c.message_end_time < lo \
                        or c.message_start_time > hi:
                    continue
                if whole and c.chunk_start_offset not in damaged:
                    continue
                try:
                    times = self._index(fh, c, t.channel_id)[:, 0]
                except _Bad:
                    continue
                inside = int(np.count_nonzero((times >= lo) & (times <= hi)))
                lost = c.chunk_start_offset in damaged
                n += -inside if whole else 0 if lost else inside
        return n

    def blocks(self, t, fields, start_ns, end_ns):
        if self.summary is None:
            yield from self._scan_blocks(t, fields, start_ns, end_ns)
            return
        lo, hi = _range(start_ns, end_ns)
        names = tuple(fields) if fields is not None else t.fields
        tally = [0]
        chosen = [c for c in self.chunks if t.channel_id in c.message_index_offsets
                  and c.message_end_time >= lo and c.message_start_time <= hi]

        def read(c):
            with self.path.open("rb") as fh:
                index = self._index(fh, c, t.channel_id)
                keep = (index[:, 0] >= lo) & (index[:, 0] <= hi)
                if not keep.any():
                    return None, None
                data = self._records(fh, c)
                self.checked.add(c.chunk_start_offset)
                return np.sort(index[keep, 1]), data

        def load(c):
            """(offsets of the topic's messages in the range, the chunk's records) or
            (None, why) for a damaged chunk; (None, None) for none in the range. Runs in
            a reader thread: reading, decompressing and the CRC release the GIL."""
            return _guarded(read, c)
        with ThreadPoolExecutor(max_workers=READERS) as pool:
            ahead = collections.deque(pool.submit(load, c) for c in chosen[:AHEAD])
            for i, c in enumerate(chosen):
                offsets, data = ahead.popleft().result()
                if i + AHEAD < len(chosen):
                    ahead.append(pool.submit(load, chosen[i + AHEAD]))
                if offsets is None:
                    if data is not None:
                        self._damaged(c, data)
                    continue
                try:
                    block = self._decode(t, names, data, offsets, tally)
                except _Bad as exc:
                    self._damaged(c, str(exc))
                    continue
                yield block
        if start_ns is None and end_ns is None:      # a whole pass: the topic's count
            t.malformed = tally[0]

    def verify(self):
        """Read and CRC-check every chunk no read has checked yet (in reader threads),
        reporting the damaged ones; nothing is decoded."""
        def read(c):
            with self.path.open("rb") as fh:
                self._records(fh, c)
            return None, None

        def check(c):
            return c, _guarded(read, c)[1]
        todo = [c for c in self.chunks if c.chunk_start_offset not in self.checked]
        with ThreadPoolExecutor(max_workers=READERS) as pool:
            for c, problem in pool.map(check, todo):
                self.checked.add(c.chunk_start_offset)
                if problem is not None:
                    self._damaged(c, problem)

    def _damaged(self, chunk, problem):
        entry = {"offset": chunk.chunk_start_offset, "bytes": chunk.chunk_length,
                 "problem": problem}
        if entry not in self.damage:
            self.damage.append(entry)

    def _decode(self, t, names, data, offsets, tally):
        """A Block of the messages at `offsets` (int) in a chunk's records `data`."""
        buf = np.frombuffer(data, dtype=np.uint8)
        offsets = offsets.astype(np.int64)
        if len(offsets) and (offsets.max() + MESSAGE_HEAD > len(buf) or offsets.min() < 0):
            raise _Bad("message index points past its chunk")
        head = buf[offsets[:, None] + np.arange(MESSAGE_HEAD)]
        opcode = head[:, 0]
        length = head[:, 1:9].copy().view("<u8")[:, 0]
        channel = head[:, 9:11].copy().view("<u2")[:, 0]
        times = head[:, 15:23].copy().view("<u8")[:, 0].astype(np.int64)
        if np.any(opcode != 0x05) or np.any(channel != t.channel_id) \
                or np.any(offsets + 9 + length.astype(np.int64) > len(buf)):
            raise _Bad("message index does not point at the channel's messages")
        size = length.astype(np.int64) - (MESSAGE_HEAD - 9)
        if t.dtype is not None:
            n = t.dtype.itemsize
            right = size == n
            tally[0] += int(np.count_nonzero(~right))
            starts = offsets[right] + MESSAGE_HEAD
            raw = buf[starts[:, None] + np.arange(n)] if len(starts) else \
                np.zeros((0, n), np.uint8)
            ok, cols = cdr_columns(np.ascontiguousarray(raw), t.dtype, names)
            tally[0] += int(np.count_nonzero(~ok))
            return Block(times[right][ok], cols)
        loads = _reader._loads
        payloads, kept = [], []
        for i, (o, s) in enumerate(zip(offsets.tolist(), size.tolist())):
            try:
                p = loads(data[o + MESSAGE_HEAD:o + MESSAGE_HEAD + s])
            except (ValueError, UnicodeDecodeError):
                p = None
            if isinstance(p, dict):
                payloads.append(p)
                kept.append(i)
            else:
                tally[0] += 1
        if t.schemaless:
            _grow_fields(t, payloads)
            names = names if names else t.fields
        return Block(times[kept], json_columns(payloads, names, _kinds_of(t, names)))

    # -- the walked path ----------------------------------------------------------------
    def open_walked(self):
        """(metadata, {topic: Topic}, reader) by walking the whole file, decoding nothing."""
        r = _reader._Reader(self.path, set())
        for _ in _reader.walk(self.path, r, self.size):
            pass
        log = _reader.finish_read(self.path, r)
        topics = {}
        for name, ch in log.channels.items():
            rec, sch = r.raw[name]
            t = _topic_of(rec, sch)
            t.topic, t.count, t.first_ns, t.last_ns = name, ch.count, ch.first_ns, ch.last_ns
            t.fields = ch.fields if t.schemaless else t.fields
            t.kinds = t.kinds or ("any",) * len(t.fields)
            topics[name] = t
        return log, topics

    def _scan_blocks(self, t, fields, start_ns, end_ns):
        lo, hi = _range(start_ns, end_ns)
        r = _reader._Reader(self.path, {t.topic})
        ch = None
        for _ in _reader.walk(self.path, r, self.size):
            ch = r.channels.get(t.topic) if ch is None else ch
            if ch is not None and len(ch.payloads) >= SCAN_BLOCK_ROWS:
                yield self._scan_block(t, ch, fields, lo, hi)
        if ch is not None and ch.payloads:
            yield self._scan_block(t, ch, fields, lo, hi)
        if ch is not None:
            t.malformed = ch.malformed

    def _scan_block(self, t, ch, fields, lo, hi):
        times = np.array(ch.times_ns, dtype=np.int64)
        keep = (times >= lo) & (times <= hi)
        payloads = [p for p, k in zip(ch.payloads, keep.tolist()) if k]
        ch.times_ns.clear()
        ch.payloads.clear()
        if t.schemaless:
            _grow_fields(t, payloads)
        names = tuple(fields) if fields is not None else t.fields
        return Block(times[keep], json_columns(payloads, names, _kinds_of(t, names)))


class _Bad(Exception):
    pass


U64_MAX = (1 << 64) - 1


def _range(start_ns, end_ns):
    """[lo, hi] as MCAP's log times (unsigned 64-bit) compare them."""
    lo = 0 if start_ns is None else min(max(int(start_ns), 0), U64_MAX)
    hi = U64_MAX if end_ns is None else min(max(int(end_ns), -1), U64_MAX)
    return lo, hi


def _grow_fields(t, payloads):
    for p in payloads:
        new = [k for k in p if k not in t.fields]
        if new:
            t.fields += tuple(new)
            t.kinds += ("any",) * len(new)


def _kinds_of(t, names):
    kinds = dict(zip(t.fields, t.kinds))
    return tuple(kinds.get(f, "any") for f in names)


def _topic_of(ch, sch):
    """The Topic of an MCAP channel and its schema (None where it has none)."""
    if ch.message_encoding == "cdr" and sch is not None and sch.encoding == "ros2msg":
        try:
            found = cdr_dtype(sch.data.decode())
        except UnicodeDecodeError:
            found = None
        if found is None:
            return Topic(ch.topic, ch.id, "cdr", ())
        return Topic(ch.topic, ch.id, "cdr", found[0], kinds=found[1], dtype=found[2])
    schemaless = sch is None or sch.encoding != "jsonschema"
    fields = ()
    if not schemaless:
        try:
            props = _reader._loads(sch.data).get("properties", {})
            fields = tuple(props) if isinstance(props, dict) else ()
        except (ValueError, AttributeError, UnicodeDecodeError):
            schemaless = True
    kinds = _json_kinds(sch.data, fields) if not schemaless else ()
    return Topic(ch.topic, ch.id, ch.message_encoding, fields, kinds=kinds,
                 schemaless=schemaless, props=props if not schemaless else {})


def _guarded(read, chunk):
    """read(chunk), or (None, why) where the chunk is damaged: what a reader thread hands
    back instead of raising."""
    try:
        return read(chunk)
    except _Bad as exc:
        return None, str(exc)
    except (struct.error, ValueError, OverflowError, IndexError, MemoryError, OSError) as exc:
        return None, f"chunk does not read ({type(exc).__name__})"


def as_columns(log):
    """A LogFile for a log given either way: as opened here, or as read by
    rig.logs.reader (opened again by its path)."""
    return log if isinstance(log, LogFile) else open_log(log.path)


def open_log(path):
    """The LogFile of a log file, or of a split log by its run's path (see the module);
    RigInputError where there is nothing to read."""
    path = Path(path)
    if not path.exists() and not path.is_symlink():
        parts = _reader.segments(path)
        if parts:
            return _open_run(path, parts)
    f, log = _open_file(path)
    return LogFile(path, log["finished"], log["stop_reason"], log["metadata"],
                   log["topics"], [(f, log["topics"])])


def _open_file(path):
    f = _File(Path(path), _reader.file_size(Path(path)))
    found = f.open_indexed()
    if found is not None:
        metadata, topics = found
        return f, {"finished": True, "stop_reason": "", "metadata": metadata,
                   "topics": topics}
    log, topics = f.open_walked()
    f.damage = log.damage
    return f, {"finished": log.finished, "stop_reason": log.stop_reason,
               "metadata": log.metadata, "topics": topics}


def _open_run(path, parts):
    """A split log's files as one LogFile: each opened as any log, in order; a file missing
    from the numbering is a gap in `damage` (the files either side and the time between
    them), the rest is read."""
    from rig.logs.writer_process import segment_of
    files = [(segment_of(p)[1], *_open_file(p)) for p in parts]
    as_logs = [_AsLog(f, log) for _, f, log in files]
    indices = [idx for idx, _, _ in files]
    _reader.check_segments(path, as_logs, indices)
    gaps = _reader.gaps(as_logs, indices)
    topics = {}
    for _, _f, log in files:
        for name, t in log["topics"].items():
            m = topics.get(name)
            if m is None:
                topics[name] = m = Topic(t.topic, t.channel_id, t.encoding, t.fields,
                                         kinds=t.kinds, schemaless=t.schemaless,
                                         dtype=t.dtype)
            m.count += t.count
            if t.first_ns is not None:
                m.first_ns = t.first_ns if m.first_ns is None else m.first_ns
                m.last_ns = t.last_ns
    stop, meta = _reader.run_outcome(parts, as_logs, gaps)
    return LogFile(path, all(a.finished for a in as_logs), stop, meta, topics,
                   [(f, log["topics"]) for _, f, log in files], gaps)


@dataclass
class _AsLog:
    """What the dict reader's run functions read of a file (rig.logs.reader.RigLog's
    names): its path, whether it was finished and why not, metadata, channels' spans."""
    file: _File
    log: dict

    @property
    def path(self):
        return self.file.path

    @property
    def finished(self):
        return self.log["finished"]

    @property
    def stop_reason(self):
        return self.log["stop_reason"]

    @property
    def metadata(self):
        return self.log["metadata"]

    @property
    def channels(self):
        return self.log["topics"]
