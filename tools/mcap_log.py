"""Read a rig MCAP log sequentially, as far as it is complete.

A log whose writer was killed has no summary or footer and may end inside a chunk: the
non-seeking reader returns every record up to the last complete chunk and the log is marked
unfinished. A file that is not MCAP, or whose data is damaged (not merely cut short), is
refused with a RigInputError naming the file and the byte offset.
"""
from dataclasses import dataclass, field
import json
from pathlib import Path
import struct

from mcap.exceptions import EndOfFile, InvalidMagic, McapError
from mcap.records import Channel, DataEnd, Footer, Message, Metadata, Schema
from mcap.stream_reader import StreamReader

from rig.errors import RigInputError


@dataclass
class ChannelLog:
    topic: str
    fields: tuple
    count: int = 0
    first_ns: int = None
    last_ns: int = None
    times_ns: list = field(default_factory=list, repr=False)
    payloads: list = field(default_factory=list, repr=False)


@dataclass
class RigLog:
    path: Path
    finished: bool
    channels: dict            # topic -> ChannelLog
    metadata: dict            # name -> dict
    stop_reason: str = ""

    @property
    def message_count(self):
        return sum(c.count for c in self.channels.values())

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
        if name in self.channels:
            return self.channels[name]
        for cand in (f"/{name}", f"/rig/{name}", f"/can/{name}", f"/plant/{name}"):
            if cand in self.channels:
                return self.channels[cand]
        raise RigInputError(self.path, f"no topic {name!r}; topics: {', '.join(self.channels)}")

    def rows(self, topic):
        """Decoded payloads of a topic (only if it was loaded with decode)."""
        ch = self.topic(topic)
        return ch.times_ns, ch.payloads


def read_log(path, decode=None):
    """Read the log at path. decode: topics whose payloads are decoded (None: all)."""
    path = Path(path)
    if not path.is_file():
        raise RigInputError(path, "log file not found")
    if path.stat().st_size == 0:
        raise RigInputError(path, "empty file, not an MCAP log")
    by_id = {}
    channels = {}
    schemas = {}
    metadata = {}
    finished = False
    stop_reason = ""
    size = path.stat().st_size
    with path.open("rb") as fh:
        reader = StreamReader(fh, validate_crcs=True)
        try:
            for rec in reader.records:
                if isinstance(rec, Schema):
                    schemas[rec.id] = rec
                elif isinstance(rec, Channel):
                    if rec.id in by_id:          # repeated in the summary section
                        continue
                    fields = ()
                    sch = schemas.get(rec.schema_id)
                    if sch is not None:
                        try:
                            fields = tuple(json.loads(sch.data).get("properties", {}))
                        except (ValueError, AttributeError):
                            fields = ()
                    cl = ChannelLog(rec.topic, fields)
                    by_id[rec.id] = cl
                    channels[rec.topic] = cl
                elif isinstance(rec, Message):
                    cl = by_id.get(rec.channel_id)
                    if cl is None:
                        continue
                    cl.count += 1
                    if cl.first_ns is None:
                        cl.first_ns = rec.log_time
                    cl.last_ns = rec.log_time
                    if decode is None or cl.topic in decode:
                        cl.times_ns.append(rec.log_time)
                        cl.payloads.append(json.loads(rec.data))
                elif isinstance(rec, Metadata) and rec.name not in metadata:
                    metadata[rec.name] = dict(rec.metadata)
                elif isinstance(rec, (DataEnd, Footer)):
                    finished = True
        except InvalidMagic:
            if not channels:
                raise RigInputError(path, "not an MCAP file (bad magic bytes)") from None
            stop_reason = "end magic missing"
        except EndOfFile:
            stop_reason = "file ends before the writer finished it"
        except (McapError, struct.error, ValueError, UnicodeDecodeError, KeyError) as exc:
            where = fh.tell()
            if where >= size:
                # the reader ran out of bytes inside a record: cut short, not damaged
                stop_reason = "file ends inside a record (writer did not finish it)"
            else:
                raise RigInputError(path, f"corrupt MCAP data near byte {where}: "
                                          f"{type(exc).__name__}: {exc}") from None
        except Exception as exc:   # zstd decompression errors have their own types
            if type(exc).__module__.startswith(("zstandard", "lz4")):
                raise RigInputError(path, f"corrupt MCAP chunk near byte {fh.tell()}: "
                                          f"{exc}") from None
            raise
    if not channels:
        raise RigInputError(path, "no readable channels (truncated before the first chunk)")
    return RigLog(path=path, finished=finished and not stop_reason, channels=channels,
                  metadata=metadata, stop_reason=stop_reason)
