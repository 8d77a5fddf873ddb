"""MCAP log writer, kept off the loop's hot path in a process of its own.

The loop hands each record over as (channel index, log time in ns, values); between cycles
(`poll`) the cycle's records are packed (MessagePack) in one call (a microsecond or two), and
a full batch (those cycles' parts joined, behind a tag and its length: `batch_frame`) goes
through a pipe to the writer process, at most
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
import signal
import subprocess
import sys
from dataclasses import astuple
from typing import Any

from rig.logs.channel import ENCODINGS
from rig.logs.handoff import UNPACKABLE, WRITE_PER_CALL, batch_frame, frame, pack_records
from rig.logs.writer_process import STOP_SIGNALS, segment_path
from rig.loop.realtime import place_helper


class LogWriteError(Exception):
    """The writer could not write the log (a full disk, an I/O error); the message says why."""


F_SETPIPE_SZ = getattr(fcntl, "F_SETPIPE_SZ", 1031)
MAX_PENDING_BYTES = 256 << 20   # a writer this far behind is not coming back
_SPARE: list[Any] = []             # a writer started ahead by start_writer(), for the next McapLog


# the writer's start: this process's module path, exactly, before anything is imported.
# `python -m` would put the working directory first, so that a folder there holding another
# checkout's rig/ or a stale ehps_rig.egg-info would give the writer other code, or the log
# other versions, than the run's; -P leaves it out and the path is set as this one's
_WRITER_START = ("import sys, json, runpy; sys.path[:] = json.loads(sys.argv[1]);"
                 " runpy.run_module('rig.logs.writer_process', run_name='__main__',"
                 " alter_sys=True)")


def _spawn_writer():
    """A writer process (rig.logs.writer_process, on this process's module path) waiting for
    its set-up on stdin. It starts with the stop signals blocked and ignores them before
    unblocking: no window in which a process-group SIGINT/SIGTERM could kill it."""
    # entries that are not text (a Path appended by a notebook) the import system skips
    path = [os.fsdecode(p) for p in sys.path if isinstance(p, (str, bytes))]
    old_mask = signal.pthread_sigmask(signal.SIG_BLOCK, STOP_SIGNALS)
    try:
        return subprocess.Popen([sys.executable, "-P", "-c", _WRITER_START, json.dumps(path)],
                                stdin=subprocess.PIPE, stdout=subprocess.PIPE)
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

    The writer is a child process (rig.logs.writer_process, started here or ahead by
    `start_writer`) fed the set-up and then batches of records on its standard input; a
    batch goes at a `poll()` when `batch_records` records are waiting or, with
    `poll(now)`, when the last hand-off is older than `flush_interval_s`.
    """

    def __init__(self, path, channels, metadata, settings=None, *, rotate=False,
                 batch_records=2000, chunk_size=1 << 20, live=None, log_time_offset_ns=0,
                 attachments=()):
        """settings: the bench's validated [log] section (rig.config.tables.LogSection;
        None: its defaults), whose encoding and flush interval every log follows; rotate:
        the bench daemon's log, also split and stopped at low disk space as the section
        says (a replay writes one file, as long as the disk takes it)."""
        if settings is None:
            from rig.config.tables import LogSection
            settings = LogSection()
        if settings.encoding not in ENCODINGS:
            raise ValueError(f"log encoding {settings.encoding!r} is not one of {ENCODINGS}")
        self.path = str(path)
        self.encoding = settings.encoding
        self.split = rotate and settings.split
        flush_interval_s = settings.flush_interval_s
        self._segment, self._done_bytes = 0, 0      # for size_bytes()
        self.channels = tuple(channels)
        self._cycle = []            # the records since the last poll
        self._parts = []            # sealed records for a batch: packed, a cycle each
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
        # the writer's part of the section, as the writer process reads it (writer_process)
        log = {"encoding": settings.encoding, "flush_interval_s": flush_interval_s,
               "split_every_s": settings.split_every_s if rotate else 0.0,
               "split_bytes": settings.split_bytes if rotate else 0,
               "stop_free_bytes": settings.stop_free_bytes if rotate else 0}
        self._send({"path": os.path.abspath(self.path),     # the writer may be older than a chdir
                    "channels": [astuple(c) for c in self.channels], "metadata": metadata,
                    "chunk_size": chunk_size, "log": log,
                    "log_time_offset_ns": int(log_time_offset_ns),
                    "attachments": [list(a) for a in attachments],
                    "live": None if live is None else (live.host, live.port)})
        # the set-up (metadata, attachments: tens of kB) whole in the pipe before the loop
        # starts, and before waiting for the live view's line: the writer reads it all first
        self._drain_all()
        os.set_blocking(self._fd, False)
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

    def record_all(self, records):
        """Append several records [(idx, t_ns, values)] in one call, as `record` each in
        turn (the loop's cycle hands its five over at its end)."""
        c = self._cycle
        c.extend(records)
        if len(c) >= self._batch_limit:
            self.flush()

    def _seal(self):
        """Pack the records since the last poll, in one call (a cycle's records cost a
        microsecond or two), and keep them for the next batch. Records MessagePack cannot
        hold go pickled, alone, after those before them."""
        cycle, self._cycle = self._cycle, []
        try:
            part = pack_records(cycle)
        except UNPACKABLE:
            self._queue_parts()
            self._send(cycle)
            return
        self._parts.append(part)
        self._waiting += len(cycle)

    def _queue_parts(self):
        """Hand the sealed records over as one batch frame (their parts joined)."""
        if self._parts:
            parts, n, self._parts, self._waiting = self._parts, self._waiting, [], 0
            self._queue(*batch_frame(parts, n))

    def poll(self, now_s=None):
        """Between cycles: seal the cycle's records; hand the waiting ones over if they fill
        a batch or (given the time now_s) the last hand-off is older than the flush
        interval; push at most WRITE_PER_CALL bytes of what waits for the pipe. Its cost is
        bounded: one packing call over one cycle's records, a join, one bounded write."""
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
