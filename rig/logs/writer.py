"""MCAP log writer, kept off the loop's hot path in a process of its own.

The loop hands each record over as (channel index, log time in ns, values); between cycles
(`poll`) the cycle's records are made JSON in one call (a few microseconds), and a full
batch (those cycles' JSON joined, behind a tag and its length: `frame`) goes through a pipe to
the writer process, at most
WRITE_PER_CALL bytes a call, so that no cycle pays for a whole batch. The writer writes MCAP
chunks (zstd) and flushes the open chunk at least every `flush_interval_s` of wall time, so
that a killed run loses little (what was in the pipe and the open chunk). It runs at normal
scheduling and off the loop's CPU whatever the loop's real-time settings (rig.loop.realtime).
Compression and the MCAP records therefore run on another core and never stall the loop.
If the parent dies, the writer sees the pipe close and finishes the file.

Every channel has a schema (PlotJuggler skips channels without one). In the JSON encoding
(the default) payloads are JSON objects with the field names of the channel and SI units
in the names. In the CDR encoding (`[log] encoding = "cdr"`, for long runs) every numeric
channel is a flat ROS 2 message (`ros2msg` schema: `float64 NAME` / `int64 NAME` a line,
the same names), its payload the 4-byte CDR header and the values packed little-endian in
one struct.pack: Foxglove, PlotJuggler and the ROS 2 tools decode it natively; the events
and CAN frames (text and lists) stay JSON.
"""
import atexit
import collections
import fcntl
import json
import os
import pickle
import re
import signal
import struct
import subprocess
import sys
import time
from dataclasses import astuple, dataclass
from pathlib import Path
from typing import Any

import orjson

from rig.loop.realtime import place_helper

_json_dumps, _JSON_OPTION = orjson.dumps, orjson.OPT_SERIALIZE_NUMPY
SCHEMA_ENCODING = "jsonschema"
MESSAGE_ENCODING = "json"
ENCODINGS = ("json", "cdr")
CDR_LE = b"\x00\x01\x00\x00"      # CDR encapsulation header: plain CDR, little-endian
ROS2_TYPES = {"number": ("float64", "d"), "integer": ("int64", "q")}


@dataclass(frozen=True)
class Channel:
    """One MCAP topic. Values are handed over as a tuple in the order of `fields`.

    With `item_fields`, the channel has the single field `items`: a list of tuples, each
    written as an object with those fields (all CAN frames of one cycle in one message).
    """
    topic: str
    fields: tuple          # field names, in the order of the values handed over
    types: tuple = ()      # JSON types per field; "number" where not given
    description: str = ""
    item_fields: tuple = ()
    item_types: tuple = ()

    def schema(self):
        if self.item_fields:
            props = {"items": {"type": "array", "items": {
                "type": "object",
                "properties": {f: {"type": t} for f, t in zip(self.item_fields, self.item_types)},
                "required": list(self.item_fields)}}}
        else:
            props = {f: {"type": t} for f, t in zip(self.fields, self.field_types)}
        return {
            "title": self.topic.strip("/").replace("/", "."),
            "description": self.description,
            "type": "object",
            "properties": props,
            "required": list(props),
        }

    @property
    def field_types(self):
        """The JSON type of each field: `types`, or "number" for all where not given."""
        return self.types or ("number",) * len(self.fields)

    @property
    def binary(self):
        """Whether the CDR encoding carries this channel: flat numbers and integers only."""
        return not self.item_fields and all(t in ROS2_TYPES for t in self.field_types)

    def schema_name(self, encoding="json"):
        name = self.topic.strip("/").replace("/", ".")
        if encoding == "cdr" and self.binary:
            # a ROS 2 type name (package/msg/Type), as Foxglove and the ROS 2 tools expect
            return "ehps_rig/msg/" + "".join(p.capitalize() for p in
                                             re.split(r"[^A-Za-z0-9]+", name) if p)
        return name

    def ros2msg(self):
        """The ROS 2 message definition of a binary channel: one `TYPE NAME` line a field."""
        return "".join(f"{ROS2_TYPES[t][0]} {f}\n" for f, t in zip(self.fields,
                                                                      self.field_types))

    def encodings(self, encoding="json"):
        """(schema encoding, schema bytes, message encoding) of this channel in a log of
        `encoding`."""
        if encoding == "cdr" and self.binary:
            return "ros2msg", self.ros2msg().encode(), "cdr"
        return SCHEMA_ENCODING, json.dumps(self.schema()).encode(), MESSAGE_ENCODING

    def encoder(self, encoding="json"):
        """A function values -> message bytes for this channel in a log of `encoding`: CDR
        (see the module docstring; an integer field takes the value as the int it is, a
        NumPy scalar or a float; a non-finite float is packed as it is) where the channel is
        binary, else JSON: orjson, compact, strict JSON
        (a non-finite number is written as null; NumPy scalars as numbers). Its floats are
        the shortest that read back to the same double, as Python's repr, but a small
        exponent is not padded (9e-6, not 9e-06) and numbers from 1e-5 up to 1e-4 are
        written in full (0.000036027, not 3.6027e-05): the same values to any JSON reader."""
        if encoding == "cdr" and self.binary:
            types = self.field_types
            pack = struct.Struct("<4s" + "".join(ROS2_TYPES[t][1] for t in types)).pack
            ints = [i for i, t in enumerate(types) if t == "integer"]
            if not ints:
                return lambda values: pack(CDR_LE, *values)

            def encode_cdr(values):
                values = list(values)
                for i in ints:
                    values[i] = int(values[i])
                return pack(CDR_LE, *values)
            return encode_cdr
        dumps, option = _json_dumps, _JSON_OPTION
        if self.item_fields:
            item_fields = self.item_fields

            def encode_items(values):
                return dumps({"items": [dict(zip(item_fields, it)) for it in values[0]]},
                             option=option)
            return encode_items
        fields = self.fields
        return lambda values: dumps(dict(zip(fields, values)), option=option, default=float)


class LogWriteError(Exception):
    """The writer could not write the log (a full disk, an I/O error); the message says why."""


STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)
WRITE_FAILED = 3          # the writer's exit status when the file could not be written
LIVE_FAILED = 4           # ... when the live view could not be served (nothing written)
F_SETPIPE_SZ = getattr(fcntl, "F_SETPIPE_SZ", 1031)
MAX_PENDING_BYTES = 256 << 20   # a writer this far behind is not coming back
# what one record() or poll() writes to the pipe at most: a pipe write copies, 64 KiB about
# 10 us here; the log's 0.1-1 MB/s at 1-5 kHz needs a few such writes a second
WRITE_PER_CALL = 16 << 10


def _writer_main(stream, status):
    """Writer process: read the set-up (where to write, the channels), then batches
    from `stream` until None or end of stream. A stream that ends before the set-up (a
    writer started ahead that no log took) ends it quietly.

    It ignores the stop signals: a Ctrl-C or `systemctl stop` reaches the whole process
    group (or control group), and the log must be finished by the parent's word (None) or
    when its pipe closes, never cut short by the signal meant for the daemon. A write that
    fails (full disk) ends it with WRITE_FAILED and one line on `status`; what it had
    written stays readable up to the last complete chunk.
    """
    for sig in STOP_SIGNALS:
        signal.signal(sig, signal.SIG_IGN)
    signal.pthread_sigmask(signal.SIG_UNBLOCK, STOP_SIGNALS)
    import mcap.writer  # noqa: F401  (imported while the parent is still setting up)
    try:
        setup = read_frame(stream)
    except EOFError:
        return
    try:
        _write_log(stream, setup, status)
    except OSError as exc:
        status.write(f"{exc.strerror or exc}\n")
        status.flush()
        sys.exit(WRITE_FAILED)


def fast_writer_class():
    """mcap's Writer with `add_batch`: a batch of records written as `add_message` writes
    them one by one (message record, message index entry, chunk and file statistics), at a
    fraction of the cost: one struct.pack per message and nothing else per message; the
    chunk's time range and the file's statistics are taken from the chunk's message index
    when the chunk is finished, and each message index is packed in one call. It reaches
    into the Writer's private state, so a test writes the same messages both ways and
    compares the files byte for byte."""
    from itertools import chain

    from mcap.opcode import Opcode
    from mcap.records import MessageIndex
    from mcap.writer import Writer

    head = struct.Struct("<BQHIQQ").pack

    class PackedMessageIndex(MessageIndex):
        def write(self, stream):
            stream.start_record(Opcode.MESSAGE_INDEX)
            stream.write2(self.channel_id)
            n = len(self.records)
            stream.write4(16 * n)
            stream.write(struct.pack(f"<{2 * n}Q", *chain.from_iterable(self.records)))
            stream.finish_record()

    class FastWriter(Writer):
        def add_batch(self, batch, channel_ids, encoders, sequences, publish=None):
            """batch: (channel index, log time in ns, values) records; channel_ids[i] and
            encoders[i] (values -> bytes) of channel index i; sequences[i]: the last
            sequence number used on it (advanced here). publish(i, data, t_ns), if given,
            gets every message as it is written (the live view)."""
            cb = self._Writer__chunk_builder
            limit = self._Writer__chunk_size
            indices = cb.message_indices
            buf = cb.record_writer._buffer
            tell, write = buf.tell, buf.write
            for idx, t_ns, values in batch:
                data = encoders[idx](values)
                seq = sequences[idx] + 1
                sequences[idx] = seq
                cid = channel_ids[idx]
                index = indices.get(cid)
                if index is None:
                    index = indices[cid] = PackedMessageIndex(channel_id=cid, records=[])
                index.records.append((t_ns, tell()))
                write(head(0x05, 22 + len(data), cid, seq, t_ns, t_ns))
                write(data)
                if publish is not None:
                    publish(idx, data, t_ns)
                if tell() > limit:
                    self._Writer__finalize_chunk()
                    buf = cb.record_writer._buffer       # a new buffer per chunk
                    tell, write = buf.tell, buf.write

        def _Writer__finalize_chunk(self):
            cb = self._Writer__chunk_builder
            if cb is not None and cb.message_indices and cb.num_messages == 0:
                st = self._Writer__statistics
                lo = min(min(i.records)[0] for i in cb.message_indices.values())
                hi = max(max(i.records)[0] for i in cb.message_indices.values())
                n = 0
                for cid, index in cb.message_indices.items():
                    st.channel_message_counts[cid] += len(index.records)
                    n += len(index.records)
                if st.message_count == 0 or lo < st.message_start_time:
                    st.message_start_time = lo
                if hi > st.message_end_time:
                    st.message_end_time = hi
                st.message_count += n
                cb.num_messages = n
                cb.message_start_time, cb.message_end_time = lo, hi
            Writer._Writer__finalize_chunk(self)

    return FastWriter


def _write_log(stream, setup, status):
    path = setup["path"]
    channels = [Channel(*c) for c in setup["channels"]]
    flush_interval_s = setup["flush_interval_s"]
    publish = live = None
    if setup.get("live") is not None:
        from rig.logs.live import LiveServer, LiveSpec, LiveViewError
        try:
            live = LiveServer(LiveSpec(*setup["live"]), channels,
                              encoding=setup.get("encoding", "json"))
        except LiveViewError as exc:
            status.write(f"{exc}\n")
            status.flush()
            sys.exit(LIVE_FAILED)
        publish = live.publisher()
        status.write(f"live {live.url}\n")     # the parent waits for this line
        status.flush()
    try:
        _write_records(stream, path, channels, setup, flush_interval_s, publish)
    finally:
        if live is not None:
            live.stop()


def free_bytes(folder):
    """Bytes a process of this user may still write in folder's file system."""
    st = os.statvfs(folder)
    return st.f_bavail * st.f_frsize


# the log's size per cycle, estimated from its layout for the start-up check: 6 B a numeric
# value, 20 B a CAN frame, 40 B of MCAP record and index a message. For the closed-centre
# bench log (35 values, 7 frames, 7 messages a cycle) that is 630 B, where
# benchmarks/log_encoding.py measures 361 B in JSON and 308 B in CDR after zstd: the
# estimate errs on the safe side, by less than the check's margin of an hour
BYTES_PER_VALUE, BYTES_PER_FRAME, BYTES_PER_MESSAGE = 6, 20, 40


def estimated_bytes_per_cycle(channels, frames_per_cycle):
    values = sum(len(c.fields) for c in channels if not c.item_fields)
    messages = len(channels)
    return BYTES_PER_VALUE * values + BYTES_PER_FRAME * frames_per_cycle \
        + BYTES_PER_MESSAGE * messages


class DiskNearlyFull(OSError):
    """The log's file system is down to the stop margin: the writer finished its file."""


def segment_path(path, index):
    """The index-th file of a split log: STEM-0000.mcap, STEM-0001.mcap, ... beside it
    (they sort in time order)."""
    # string work, not pathlib: the status line asks for it in the loop's thread every second
    root, ext = os.path.splitext(os.fspath(path))
    return f"{root}-{index:04d}{ext}"


def segment_of(path):
    """segment_path's inverse: (the run's path, the index) of a file it names, None for any
    other name."""
    path = Path(path)
    stem, dash, digits = path.stem.rpartition("-")
    if not (dash and stem and len(digits) == 4 and digits.isascii() and digits.isdigit()):
        return None
    return path.with_name(stem + path.suffix), int(digits)


class _Segment:
    """One MCAP file of the log, open: its writer, channel ids, and when it began."""

    def __init__(self, path, channels, setup, index):
        from mcap.writer import CompressionType
        self.fh = open(path, "xb")        # never replaces a file: callers pick a new name
        self.writer = fast_writer_class()(self.fh, chunk_size=setup["chunk_size"],
                                          compression=CompressionType.ZSTD)
        self.writer.start(profile="", library="ehps-rig")
        encoding = setup.get("encoding", "json")
        self.ids = []
        for ch in channels:
            schema_encoding, schema, message_encoding = ch.encodings(encoding)
            sid = self.writer.register_schema(name=ch.schema_name(encoding),
                                              encoding=schema_encoding, data=schema)
            self.ids.append(self.writer.register_channel(
                topic=ch.topic, message_encoding=message_encoding, schema_id=sid))
        for name, data in setup["metadata"].items():
            self.writer.add_metadata(name, {k: str(v) for k, v in data.items()})
        if index is not None:
            # a split log: every file says which run it belongs to and where it lies in it
            self.writer.add_metadata("rig.segment", {"run": os.path.basename(setup["path"]),
                                                     "index": str(index)})
        self.writer.flush()
        self.first_ns = None

    def finish(self):
        """The file complete: summary, footer, on disk."""
        self.writer.finish()
        self.fh.flush()
        os.fsync(self.fh.fileno())
        self.fh.close()


def _write_records(stream, path, channels, setup, flush_interval_s, publish):
    split_ns = int(setup.get("split_every_s", 0.0) * 1e9)
    split_bytes = setup.get("split_bytes", 0)
    stop_free = setup.get("stop_free_bytes", 0)
    folder = os.path.dirname(os.path.abspath(path))
    split = bool(split_ns or split_bytes)
    index = 0
    seg = _Segment(segment_path(path, 0) if split else path, channels, setup,
                   0 if split else None)
    seq = [0] * len(channels)        # sequence numbers go on across the files of a run
    encoders = [ch.encoder(setup.get("encoding", "json")) for ch in channels]
    last_flush = time.monotonic()
    try:
        while True:
            try:
                batch = read_frame(stream)
            except EOFError:
                break          # the parent is gone: finish what we have
            if batch is None:
                break
            if not batch:
                continue
            # a new file between two batches (a batch holds whole cycles, so a cycle is
            # never split), once this one has run split_every_s of log time or holds
            # split_bytes
            if split and seg.first_ns is not None and (
                    (split_ns and batch[0][1] - seg.first_ns >= split_ns)
                    or (split_bytes and seg.fh.tell() >= split_bytes)):
                seg.finish()
                index += 1
                seg = _Segment(segment_path(path, index), channels, setup, index)
            if seg.first_ns is None:
                seg.first_ns = batch[0][1]
            seg.writer.add_batch(batch, seg.ids, encoders, seq, publish)   # the same bytes live
            now = time.monotonic()
            if now - last_flush >= flush_interval_s:
                seg.writer.flush()
                last_flush = now
                if stop_free and free_bytes(folder) <= stop_free:
                    break          # finished below, complete; the parent is told why
    except BaseException:
        seg.fh.close()             # what was written stays readable to its last chunk
        raise
    seg.finish()
    if stop_free and free_bytes(folder) <= stop_free:
        raise DiskNearlyFull(f"disk nearly full: {free_bytes(folder) >> 20} MiB free in "
                             f"{folder} (log.stop_free_bytes {stop_free >> 20} MiB); the log "
                             f"is complete up to here")


_FRAME_HEAD = struct.Struct("<cI")


def frame(obj):
    """obj as the writer reads it: (head, body), the head a tag and the body's length.
    A batch of records goes as JSON (orjson: half pickle's cost here; its floats read back
    to the same doubles, tuples as lists, a non-finite number as null, which is how the log
    writes it anyway); anything else, or a batch with a value JSON cannot hold, pickled.
    (marshal would cost a third of pickle's time, but it writes any object with a buffer,
    a NumPy scalar among them, as bytes, silently.)"""
    if type(obj) is list:
        try:
            body, tag = _json_dumps(obj, option=_JSON_OPTION), b"J"
        except TypeError:          # orjson.JSONEncodeError is one
            body, tag = pickle.dumps(obj, protocol=pickle.HIGHEST_PROTOCOL), b"P"
    else:
        body, tag = pickle.dumps(obj, protocol=pickle.HIGHEST_PROTOCOL), b"P"
    return _FRAME_HEAD.pack(tag, len(body)), body


def read_frame(stream):
    """The next object `frame` wrote to stream; EOFError at its end or in a cut frame."""
    head = stream.read(_FRAME_HEAD.size)
    if len(head) < _FRAME_HEAD.size:
        raise EOFError
    tag, n = _FRAME_HEAD.unpack(head)
    body = stream.read(n)
    if len(body) < n or tag not in (b"J", b"P"):
        raise EOFError
    return orjson.loads(body) if tag == b"J" else pickle.loads(body)


_SPARE: list[Any] = []             # a writer started ahead by start_writer(), for the next McapLog


def _spawn_writer():
    """A writer process (`python -m rig.logs.writer`) waiting for its set-up on stdin. It starts
    with the stop signals blocked and ignores them before unblocking: no window in which a
    process-group SIGINT/SIGTERM could kill it."""
    old_mask = signal.pthread_sigmask(signal.SIG_BLOCK, STOP_SIGNALS)
    try:
        return subprocess.Popen([sys.executable, "-m", "rig.logs.writer"], stdin=subprocess.PIPE,
                                stdout=subprocess.PIPE)
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, old_mask)


def start_writer():
    """Start the next McapLog's writer process now, so that its interpreter start and
    imports (about a tenth of a second) overlap the caller's own set-up instead of
    following it. One at most; one that no log takes ends when this process does."""
    if not _SPARE:
        _SPARE.append(_spawn_writer())


@atexit.register
def _end_spare():
    while _SPARE:
        proc = _SPARE.pop()
        proc.stdin.close()          # end of stream before a set-up: it ends quietly
        proc.wait()
        proc.stdout.close()


class McapLog:
    """Hand-off side of the log. `record(idx, t_ns, values)` is the whole hot-path cost.

    The writer is a child process (`python -m rig.logs.writer`, started here or ahead by
    `start_writer`) fed the set-up and then batches of records on its standard input; a
    batch goes at a `poll()` when `batch_records` records are waiting or, with
    `poll(now)`, when the last hand-off is older than `flush_interval_s`.
    """

    def __init__(self, path, channels, metadata, *, batch_records=2000, flush_interval_s=0.5,
                 chunk_size=1 << 20, live=None, encoding="json", split_every_s=0.0,
                 split_bytes=0, stop_free_bytes=0):
        if encoding not in ENCODINGS:
            raise ValueError(f"log encoding {encoding!r} is not one of {ENCODINGS}")
        self.path = str(path)
        self.encoding = encoding
        self.split = bool(split_every_s or split_bytes)
        self._segment, self._done_bytes = 0, 0      # for size_bytes()
        self.channels = tuple(channels)
        self._cycle = []            # the records since the last poll
        self._parts = []            # sealed records waiting for a batch: JSON, a cycle each
        self._waiting = 0           # how many records _parts holds
        self._batch_records = batch_records
        self._batch_limit = 4 * batch_records
        self._flush_interval_s = flush_interval_s
        self._last_send = None
        self._proc = _SPARE.pop() if _SPARE else _spawn_writer()
        place_helper(self._proc.pid)   # never at the loop's priority nor on its CPU
        self._pipe = self._proc.stdin
        self._fd = self._pipe.fileno()
        os.set_blocking(self._fd, False)
        try:   # room for about a second of records, so the queue in memory rarely grows
            fcntl.fcntl(self._fd, F_SETPIPE_SZ, 1 << 20)
        except OSError:
            pass
        self._pending = collections.deque()
        self._pending_bytes = 0
        self.failed = None          # the writer's reason, once it has failed
        self.live_url = None
        self._send({"path": os.path.abspath(self.path),     # the writer may be older than a chdir
                    "channels": [astuple(c) for c in self.channels], "metadata": metadata,
                    "flush_interval_s": flush_interval_s, "chunk_size": chunk_size,
                    "live": None if live is None else (live.host, live.port),
                    "encoding": encoding, "split_every_s": float(split_every_s),
                    "split_bytes": int(split_bytes), "stop_free_bytes": int(stop_free_bytes)})
        if live is not None:
            self._await_live()

    def _await_live(self):
        """The writer says `live URL` once its server listens, or why it could not (then
        one line naming --live-port, as for any bad input; nothing was written)."""
        from rig.errors import RigInputError
        line = self._proc.stdout.readline().decode(errors="replace").strip()
        if line.startswith("live "):
            self.live_url = line[5:]
            return
        try:
            self._pipe.close()
        except OSError:
            pass
        self._proc.wait()
        self._proc.stdout.close()
        self._proc = None
        raise RigInputError("--live-port", line or "the log writer ended before serving the "
                                               "live view")

    def size_bytes(self):
        """The log's size on disk so far, its split files summed: two stat calls (the open
        file, and whether the writer has begun the next), never a listing of the folder,
        which a day of split files makes long."""
        if not self.split:
            try:
                return os.stat(self.path).st_size
            except OSError:
                return 0
        while os.path.exists(segment_path(self.path, self._segment + 1)):
            try:
                self._done_bytes += os.stat(segment_path(self.path, self._segment)).st_size
            except OSError:
                pass
            self._segment += 1
        try:
            return self._done_bytes + os.stat(segment_path(self.path, self._segment)).st_size
        except OSError:
            return self._done_bytes

    def _send(self, obj):
        """Queue obj for the writer (see `_queue`)."""
        self._queue(*frame(obj))

    def _queue(self, head, body):
        """Queue a frame for the writer and push what the pipe takes now, never waiting: a
        writer that is busy (compressing a chunk, or starved of CPU) must not stall the
        loop. What the pipe does not take waits in memory until the next record or poll."""
        if self.failed is not None:
            return
        self._pending.append(head)
        self._pending.append(body)
        self._pending_bytes += len(head) + len(body)
        self._drain()
        if self._pending_bytes > MAX_PENDING_BYTES:
            self._fail(f"the log writer fell {self._pending_bytes >> 20} MiB behind")

    def _drain(self, limit=WRITE_PER_CALL):
        """Write at most `limit` bytes of what waits (None: all of it), never waiting for
        the pipe."""
        pending = self._pending
        budget = limit
        try:
            while pending and (budget is None or budget > 0):
                head = pending[0]
                part = head if budget is None or len(head) <= budget else \
                    memoryview(head)[:budget]
                n = os.write(self._fd, part)
                self._pending_bytes -= n
                if budget is not None:
                    budget -= n
                if n == len(head):
                    pending.popleft()
                else:       # the rest, without copying it (a batch is some 100 kB)
                    pending[0] = memoryview(head)[n:]
        except BlockingIOError:
            pass
        except OSError:             # BrokenPipeError: the writer has ended
            self._fail()

    def _drain_all(self):
        """Block until everything queued is in the pipe (at close)."""
        os.set_blocking(self._fd, True)
        self._drain(None)

    def _fail(self, why=None):
        """The writer is gone (or hopelessly behind): from now on records are dropped;
        raises LogWriteError once."""
        self._pending.clear()
        if why is not None:
            self._proc.kill()
        code = self._proc.wait()
        reason = why or self._proc.stdout.read().decode(errors="replace").strip()
        self.failed = reason or f"the log writer exited with status {code}"
        raise LogWriteError(f"cannot write the log: {self.failed}")

    def record(self, idx, t_ns, values):
        """Append a record: the loop's whole cost. The owner of time sends full batches
        between cycles (`poll`); a batch that grows to four times the size, with nobody
        polling, goes from here."""
        c = self._cycle
        c.append((idx, t_ns, values))
        if len(c) >= self._batch_limit:
            self.flush()

    def _seal(self):
        """Make the records since the last poll JSON, in one call (a cycle's records cost a
        few microseconds), and keep them for the next batch. Records JSON cannot hold go
        pickled, alone, after those before them."""
        cycle, self._cycle = self._cycle, []
        try:
            body = _json_dumps(cycle, option=_JSON_OPTION)
        except TypeError:          # orjson.JSONEncodeError is one
            self._queue_parts()
            self._send(cycle)
            return
        self._parts.append(body[1:-1])
        self._waiting += len(cycle)

    def _queue_parts(self):
        """Hand the sealed records over as one batch frame (their JSON joined)."""
        if self._parts:
            parts, self._parts, self._waiting = self._parts, [], 0
            body = b"[" + b",".join(parts) + b"]"
            self._queue(_FRAME_HEAD.pack(b"J", len(body)), body)

    def poll(self, now_s=None):
        """Between cycles: seal the cycle's records; hand the waiting ones over if they fill
        a batch or (given the time now_s) the last hand-off is older than the flush
        interval; push at most WRITE_PER_CALL bytes of what waits for the pipe. Its cost is
        bounded: one JSON call over one cycle's records, a join, one bounded write."""
        if self._cycle:
            self._seal()
        if self._waiting >= self._batch_records:
            self._queue_parts()
        elif self._pending:
            self._drain()
        if now_s is None:
            return
        if self._last_send is None:
            self._last_send = now_s
        elif now_s - self._last_send >= self._flush_interval_s:
            self._queue_parts()
            self._last_send = now_s

    def flush(self):
        """Hand every record recorded so far over to the writer."""
        if self._cycle:
            self._seal()
        self._queue_parts()

    def close(self):
        """Send what is left, finish the file and wait for the writer. Raises LogWriteError
        if it failed (and had not said so already)."""
        if self._proc is None:
            return
        proc = self._proc
        try:
            if self.failed is None:
                self.flush()
                self._send(None)
                if self.failed is None:
                    self._drain_all()
        finally:
            try:
                self._pipe.close()
            except OSError:
                pass
            code = proc.wait()
            self._proc = None
            status = proc.stdout.read().decode(errors="replace").strip()
            proc.stdout.close()
        if self.failed is None and code != 0:
            self.failed = status or f"the log writer exited with status {code}"
            raise LogWriteError(f"cannot write the log: {self.failed}")

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


if __name__ == "__main__":
    # once the log is closed (and synced), exit at once: the interpreter's teardown of
    # mcap, zstandard and the rest is time the parent would wait for
    try:
        _writer_main(sys.stdin.buffer, sys.stdout)
        code = 0
    except SystemExit as exc:
        code = exc.code if isinstance(exc.code, int) else 1
    sys.stdout.flush()
    os._exit(code)
