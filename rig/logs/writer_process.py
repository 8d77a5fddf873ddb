"""The log writer's process: the MCAP file (or the files of a split log), its chunks,
flushes and summary, the disk-space stop and the live view beside it. Started by the loop's
side (rig.logs.writer) on its own module path, fed on stdin.
"""
import gc
import os
import signal
import struct
import sys
import time
from pathlib import Path

from rig.logs.channel import Channel
from rig.logs.handoff import read_frame

STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)
# the chunks' zstd level. mcap's writer uses zstd's default, 3; on the rig's chunks level 1
# takes 40 % less time and gives smaller files in JSON (15 % smaller on the closed-centre
# replay, 14 % on the wheel loader's) and the same size in CDR (+0.3 %): the records repeat
# whole field names and frame layouts, which level 1's matcher finds as well
# (benchmarks/log_encoding.py, "chunk compression")
ZSTD_LEVEL = 1
WRITE_FAILED = 3          # the writer's exit status when the file could not be written
LIVE_FAILED = 4           # ... when the live view could not be served (nothing written)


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

    from rig.logs.channels import versions
    # the run's versions (run_metadata), looked up as the parent sets up, on the parent's
    # module path (rig.logs.writer._spawn_writer)
    found = versions()
    try:
        setup = read_frame(stream)
    except EOFError:
        return
    meta = setup["metadata"]
    if "rig.versions" in meta and meta["rig.versions"] is None:
        meta["rig.versions"] = found
    try:
        _write_log(stream, setup, status)
    except OSError as exc:
        status.write(f"{exc.strerror or exc}\n")
        status.flush()
        sys.exit(WRITE_FAILED)


class RecordRefused(Exception):
    """A record its channel's encoder cannot write (values more or fewer than its fields, a
    value of no number where CDR packs one): a defect of the loop's side, which ends the
    log complete up to the record before it, with one line that names the channel."""

    def __init__(self, idx, values, exc):
        super().__init__(idx, values, exc)
        self.idx, self.values, self.exc = idx, values, exc

    def describe(self, channels):
        ch = channels[self.idx]
        what = str(self.exc)
        if not ch.item_fields and len(self.values) != len(ch.fields):
            what = f"{len(self.values)} values for {len(ch.fields)} fields"
        return (f"a record of {ch.topic} it cannot write ({what}); the log is complete up "
                f"to the record before it")


def fast_writer_class():
    """mcap's Writer with `add_batch`: a batch of records written as `add_message` writes
    them one by one (message record, message index entry, chunk and file statistics), at a
    fraction of the cost: one struct.pack per message and nothing else per message; the
    chunk's time range and the file's statistics are taken from the chunk's message index
    when the chunk is finished, and each message index is packed in one call. It reaches
    into the Writer's private state, so a test writes the same messages both ways and
    compares the files byte for byte."""
    from itertools import chain

    import mcap.writer as mcap_writer
    import zstandard
    from mcap.opcode import Opcode
    from mcap.records import MessageIndex
    from mcap.writer import Writer

    class ChunkZstd:
        """What mcap's writer calls to compress a chunk, at ZSTD_LEVEL."""
        @staticmethod
        def compress(data):
            return zstandard.compress(data, level=ZSTD_LEVEL)

    head = struct.Struct("<BQHIQQ").pack
    RECORD_HEAD = struct.calcsize("<BQHIQQ")           # opcode, length, channel, seq, 2 times

    class PackedMessageIndex(MessageIndex):
        def write(self, stream):
            stream.start_record(Opcode.MESSAGE_INDEX)
            stream.write2(self.channel_id)
            n = len(self.records)
            stream.write4(16 * n)
            stream.write(struct.pack(f"<{2 * n}Q", *chain.from_iterable(self.records)))
            stream.finish_record()

    class FastWriter(Writer):
        def add_batch(self, batch, channel_ids, encoders, sequences, publish=None,
                      offset_ns=0, also=None):
            """batch: (channel index, loop time in ns, values) records; channel_ids[i] and
            encoders[i] (values -> bytes) of channel index i; sequences[i]: the last
            sequence number used on it (advanced here). Each message's log time is its
            loop time plus offset_ns (a bench's Unix time), its publish time the loop
            time itself. publish(i, data, log time), if given, gets every message as it
            is written (the live view). also = (channel index, its sequence slot,
            channel id, encode(log time, values)): each record of that channel written a
            second time on another channel (the events as foxglove.Log)."""
            also_idx, also_slot, also_cid, also_encode = also or (-1, 0, 0, None)
            cb = self._Writer__chunk_builder
            limit = self._Writer__chunk_size
            indices = cb.message_indices
            buf = cb.record_writer._buffer
            # the records go to the chunk's buffer in one write per batch (or per chunk),
            # their offsets counted here: a record is its 31-byte head and its data
            pos, parts = buf.tell(), []
            for idx, t_ns, values in batch:
                try:
                    data = encoders[idx](values)
                except (TypeError, ValueError) as exc:
                    buf.write(b"".join(parts))      # the records before it, as indexed
                    raise RecordRefused(idx, values, exc) from None
                log_ns = t_ns + offset_ns
                slot, cid = idx, channel_ids[idx]
                while True:                 # once, or twice for the `also` channel's
                    seq = sequences[slot] + 1
                    sequences[slot] = seq
                    index = indices.get(cid)
                    if index is None:
                        index = indices[cid] = PackedMessageIndex(channel_id=cid, records=[])
                    index.records.append((log_ns, pos))
                    parts.append(head(0x05, 22 + len(data), cid, seq, log_ns, t_ns))
                    parts.append(data)
                    pos += RECORD_HEAD + len(data)
                    if publish is not None:
                        publish(slot, data, log_ns)
                    if pos > limit:         # a chunk ends where mcap's add_message ends it
                        buf.write(b"".join(parts))
                        self._Writer__finalize_chunk()
                        buf = cb.record_writer._buffer       # a new buffer per chunk
                        pos, parts = buf.tell(), []
                    if slot != also_idx:
                        break
                    slot, cid, data = also_slot, also_cid, also_encode(log_ns, values)
            buf.write(b"".join(parts))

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
            # mcap's chunk at our level: its writer names the module-level zstandard
            # (one thread writes here: the swap is seen by this call alone)
            real, mcap_writer.zstandard = mcap_writer.zstandard, ChunkZstd
            try:
                Writer._Writer__finalize_chunk(self)
            finally:
                mcap_writer.zstandard = real

    return FastWriter


def _write_log(stream, setup, status):
    path = setup["path"]
    channels = [Channel(*c) for c in setup["channels"]]
    flush_interval_s = setup["log"]["flush_interval_s"]
    publish = live = None
    if setup["live"] is not None:
        from rig.logs.live import LiveServer, LiveSpec, LiveViewError
        try:
            from rig.logs.channels import foxglove_log_channel
            live = LiveServer(LiveSpec(*setup["live"]), channels,
                              encoding=setup["log"]["encoding"],
                              extra=[foxglove_log_channel()])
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
# benchmarks/log_encoding.py measures 329 B in JSON and 312 B in CDR after zstd: the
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
        encoding = setup["log"]["encoding"]
        self.ids = []
        for ch in channels:
            schema_encoding, schema, message_encoding = ch.encodings(encoding)
            sid = self.writer.register_schema(name=ch.schema_name(encoding),
                                              encoding=schema_encoding, data=schema)
            self.ids.append(self.writer.register_channel(
                topic=ch.topic, message_encoding=message_encoding, schema_id=sid))
        # the events again as Foxglove's log messages, for its Log panel
        from rig.logs.channels import foxglove_log_channel
        topic, name, schema_encoding, data, message_encoding = foxglove_log_channel()
        sid = self.writer.register_schema(name=name, encoding=schema_encoding, data=data)
        self.log_id = self.writer.register_channel(topic=topic,
                                                   message_encoding=message_encoding,
                                                   schema_id=sid)
        for name, data in setup["metadata"].items():
            self.writer.add_metadata(name, {k: str(v) for k, v in data.items()})
        # the configuration files and the DBC as they were read, for any MCAP tool
        for name, media_type, raw in setup.get("attachments", ()):
            self.writer.add_attachment(create_time=time.time_ns(), log_time=0, name=name,
                                       media_type=media_type, data=raw)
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
    log = setup["log"]              # the bench's [log] section, as the loop's side sent it
    split_ns = int(log["split_every_s"] * 1e9)
    split_bytes = log["split_bytes"]
    stop_free = log["stop_free_bytes"]
    folder = os.path.dirname(os.path.abspath(path))
    split = bool(split_ns or split_bytes)
    index = 0
    seg = _Segment(segment_path(path, 0) if split else path, channels, setup,
                   0 if split else None)
    seq = [0] * (len(channels) + 1)  # sequence numbers go on across the files of a run
    from rig.logs.channels import EVENTS, foxglove_log
    events = next((i for i, c in enumerate(channels) if c.topic == EVENTS.topic), -1)
    encoders = [ch.encoder(log["encoding"]) for ch in channels]
    last_flush = time.monotonic()
    # Python's collector runs every few hundred new containers, and a batch read back is
    # thousands of lists: it walked the whole process (mcap, zstandard, the live view) some
    # ten times a batch. The set-up's objects are frozen out of its sight, and it runs at
    # each flush instead, where it finds a flush interval's worth of objects at most
    # (benchmarks/log_writer.py, the writer process)
    gc.collect()
    gc.freeze()
    gc.disable()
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
            seg.writer.add_batch(batch, seg.ids, encoders, seq, publish,   # the same bytes live
                                 setup.get("log_time_offset_ns", 0),
                                 (events, len(channels), seg.log_id, foxglove_log))
            now = time.monotonic()
            if now - last_flush >= flush_interval_s:
                seg.writer.flush()
                gc.collect()
                last_flush = now
                if stop_free and free_bytes(folder) <= stop_free:
                    break          # finished below, complete; the parent is told why
    except RecordRefused as exc:
        seg.finish()
        raise OSError(exc.describe(channels)) from None
    except BaseException:
        seg.fh.close()             # what was written stays readable to its last chunk
        raise
    seg.finish()
    if stop_free and free_bytes(folder) <= stop_free:
        raise DiskNearlyFull(f"disk nearly full: {free_bytes(folder) >> 20} MiB free in "
                             f"{folder} (log.stop_free_bytes {stop_free >> 20} MiB); the log "
                             f"is complete up to here")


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
