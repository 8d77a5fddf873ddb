"""The operator's side of the bench: requests (enable, disable, reset, status), the control
channel that carries them to a running daemon, and the daemon's status line.

States as an operator knows them (rig.loop.safety.Supervisor): init -> armed (every sensor frame
seen and plausible; commands still safe) -> running only when an operator asks (`rig ctl
enable`, or `rig run --enable` where `[operator] auto_enable` allows it, once at start);
safe on any fault, latched; `reset` only when the cause has cleared, back to init and so
to armed, never straight to running.

The control channel is a Unix stream socket `rig.sock` in the run's log folder, mode 0660
(the daemon's user and group), in a folder the daemon owns and nobody else may write. Any
number of clients at once (a pool of MAX_CLIENTS workers, at most PER_PEER of one user's;
a stalled or silent one costs the others nothing), one request per connection: a
JSON-RPC 2.0 call (`{"jsonrpc": "2.0", "id": 7, "method": "enable", "params": {"ttl_s":
2.0, "until_monotonic_s": ...}}`, as `rig ctl` sends it: its own deadline on the
machine's monotonic clock, which both ends of a Unix socket share) or one plain word, one
line back (strict JSON). Every request has a time to live:
the loop serves it within it, or it is answered "not executed" and never executed after,
and `rig ctl` waits longer than the ttl, so that it hears which. Every connection's peer
(SO_PEERCRED: uid, user, pid) is named in the reply and in the request's event; with
`[operator] group`, enable and reset are for root, the daemon's own user and that group's
members (disable and status for anyone who may connect: a request that makes the rig safer
is never refused for who asks). The socket's thread only parses and queues; the loop's
thread answers each request between two cycles (`OperatorRequests.serve`), so that no
request touches the loop's state while a cycle runs. `rig ctl` refuses a socket whose mode
is not 0660, one owned by another user than root, its own or the daemon's it is told of
(`--daemon-user`), and one in a folder others may write.
"""
import sys


class StatusConsole:
    """The daemon's status line: on a terminal, one line rewritten about once a second; on
    anything else (systemd's journal), a line every 10 s."""

    def __init__(self, stream=None, interval_s=None):
        self.stream = stream or sys.stderr
        try:
            self.tty = self.stream.isatty()
        except (AttributeError, ValueError):
            self.tty = False
        self.interval_s = interval_s or (1.0 if self.tty else 10.0)
        self._next = None

    def due(self, now_s):
        if self._next is None:
            self._next = now_s + self.interval_s
            return False
        if now_s < self._next:
            return False
        self._next += self.interval_s * max(1, int((now_s - self._next) / self.interval_s) + 1)
        return True

    def show(self, text):
        try:
            if self.tty:
                self.stream.write("\r\x1b[K" + text)
            else:
                self.stream.write(text + "\n")
            self.stream.flush()
        except (OSError, ValueError):
            pass                          # a console that went away stops no run

    def end(self):
        if self.tty:
            try:
                self.stream.write("\n")
                self.stream.flush()
            except (OSError, ValueError):
                pass
