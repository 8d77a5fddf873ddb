"""The hand-off between the loop's process and the log writer's: a frame on the pipe is a
tag and a length before the body (a batch of records as MessagePack, or the pickled set-up).
"""
import pickle
import struct

import msgspec

from rig.logs.channel import plain

_FRAME_HEAD = struct.Struct("<cI")
_ARRAY32 = struct.Struct(">BI")          # MessagePack's array head, its 32-bit form
# MessagePack (msgspec): a double goes as its 8 bytes, never formatted nor parsed (the loop's
# side packs a cycle in 0.87 of the time orjson took to write it as JSON, the writer reads a
# batch back in 0.89: benchmarks/log_writer.py); NumPy scalars as the numbers they hold, a
# Decimal or Fraction as a float, a non-finite number as itself (the log's JSON writes it
# null, CDR as it is)
_PACK = msgspec.msgpack.Encoder(enc_hook=plain, decimal_format="number")
_UNPACK = msgspec.msgpack.Decoder()
UNPACKABLE = (TypeError, OverflowError, ValueError)   # what _PACK raises for a value it cannot hold


def pack_records(records):
    """A list of records as MessagePack, without its array head: parts of a batch that
    `batch_frame` joins. Raises one of UNPACKABLE for a value MessagePack cannot hold (an
    int of over 64 bits, an object with no float value)."""
    body = _PACK.encode(records)
    n = len(records)
    return body[1 if n < 16 else 3 if n < 1 << 16 else 5:]


def batch_frame(parts, n):
    """(head, body) of the batch of the n records in `parts` (pack_records' outputs)."""
    body = _ARRAY32.pack(0xDD, n) + b"".join(parts)
    return _FRAME_HEAD.pack(b"M", len(body)), body


def frame(obj):
    """obj as the writer reads it: (head, body), the head a tag and the body's length.
    A batch of records (a list) goes as MessagePack: tuples come back as lists, every double
    bit for bit; anything else, or a batch with a value MessagePack cannot hold, pickled.
    (marshal would cost a third of pickle's time, but it writes any object with a buffer,
    a NumPy scalar among them, as bytes, silently.)"""
    if type(obj) is list:
        try:
            return batch_frame([pack_records(obj)], len(obj))
        except UNPACKABLE:
            pass
    body = pickle.dumps(obj, protocol=pickle.HIGHEST_PROTOCOL)
    return _FRAME_HEAD.pack(b"P", len(body)), body


def read_frame(stream):
    """The next object `frame` wrote to stream; EOFError at its end or in a cut frame."""
    head = stream.read(_FRAME_HEAD.size)
    if len(head) < _FRAME_HEAD.size:
        raise EOFError
    tag, n = _FRAME_HEAD.unpack(head)
    body = stream.read(n)
    if len(body) < n or tag not in (b"M", b"P"):
        raise EOFError
    return _UNPACK.decode(body) if tag == b"M" else pickle.loads(body)


# what one record() or poll() writes to the pipe at most: a pipe write copies, 64 KiB about
# 10 us here; the log's 0.1-1 MB/s at 1-5 kHz needs a few such writes a second
WRITE_PER_CALL = 16 << 10
