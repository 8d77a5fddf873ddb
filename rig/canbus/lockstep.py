"""A python-can bus for lockstep replays: interface "lockstep".

python-can's `virtual` bus serves threads: each send takes a lock, copies the frame for each
receiver into a thread-safe queue, and every receive goes through `logging`. A lockstep
replay runs the loop and the plant node in one thread, taking turns, so none of that is
needed: here a send appends one copy per receiver to a deque, a receive pops it. Frames,
their order, their timestamps (always preserved, as `virtual` with preserve_timestamps) and
the copy semantics (no object shared between sender and receiver; a frame whose sender
keeps nothing of it, a SentFrame, goes to the first receiver uncopied) are the same, so the
loop's code path and the log are too. It registers under python-can's `can.interface` entry
point (pyproject.toml): `can.Bus(interface="lockstep", channel=...)`, and the loop sees a
BusABC like any other. Not thread-safe, and in-process only: for replays and a bench
test's simulated plant (`rig test --sim`, the plant stepped in the daemon's thread), not
benches.
"""
import collections
from typing import Any

import can

from rig.canbus.canio import SentFrame

_CHANNELS: dict[str, list[Any]] = {}


class LockstepBus(can.BusABC):
    def __init__(self, channel="lockstep", receive_own_messages=False, preserve_timestamps=True,
                 **kwargs):
        super().__init__(channel=channel, **kwargs)
        self.channel_info = f"lockstep channel {channel}"
        self._channel = channel
        self._queue = collections.deque()
        self._own = receive_own_messages
        self._peers = _CHANNELS.setdefault(channel, [])
        self._peers.append(self)
        _rewire(self._peers)

    def send(self, msg, timeout=None):
        if self._is_shutdown:
            raise can.CanOperationError("the lockstep bus is shut down")
        receivers = self._receivers
        if type(msg) is SentFrame and receivers:
            # its sender keeps nothing of it (rig.canbus.canio.SentFrame): the first
            # receiver takes the frame itself, any other a copy
            receivers[0].append(msg)
            receivers = receivers[1:]
        dup = msg.__deepcopy__      # can.Message's own copy (RigFrame's is cheaper still)
        for queue in receivers:
            queue.append(dup({}))

    def _recv_internal(self, timeout):
        if self._queue:
            return self._queue.popleft(), False
        return None, False

    def recv(self, timeout=None):
        """Never waits: in lockstep, what was sent is there."""
        if self._filters is None:
            q = self._queue
            return q.popleft() if q else None
        return super().recv(0.0)

    def shutdown(self):
        if not self._is_shutdown:
            self._peers.remove(self)
            _rewire(self._peers)
            if not self._peers:
                _CHANNELS.pop(self._channel, None)
        super().shutdown()


def _rewire(peers):
    """Each bus's receivers on its channel (the others, and itself with
    receive_own_messages), worked out when a bus joins or leaves rather than per frame."""
    for bus in peers:
        bus._receivers = tuple(p._queue for p in peers if p is not bus or bus._own)
