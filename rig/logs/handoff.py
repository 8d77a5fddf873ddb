"""The hand-off between the loop's process and the log writer's: a frame on the pipe is a
tag and a length before the body (a batch of records as JSON, or the pickled set-up).
"""
import pickle
import struct

import orjson

from rig.logs.channel import _JSON_OPTION, _json_dumps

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


# what one record() or poll() writes to the pipe at most: a pipe write copies, 64 KiB about
# 10 us here; the log's 0.1-1 MB/s at 1-5 kHz needs a few such writes a second
WRITE_PER_CALL = 16 << 10
