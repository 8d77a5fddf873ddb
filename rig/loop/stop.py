"""A stop request that signal handlers may set.

Python runs a signal handler between two bytecodes of the main thread, also inside another
handler; a handler that takes a lock (threading.Event.set does) deadlocks when a second
signal lands while the first handler holds it, as an impatient second Ctrl-C or systemd's
repeated SIGTERM does. This flag takes none: setting it is one attribute store.
"""


class StopRequest:
    __slots__ = ("requested", "signals")

    def __init__(self):
        self.requested = False
        self.signals = 0

    def set(self, *_):
        """Ask for a stop (also usable as a signal handler)."""
        self.signals += 1
        self.requested = True

    def is_set(self):
        return self.requested


class Stopped(BaseException):
    """A stop signal (SIGINT, SIGTERM) to a command that is not a loop (`rig replay`,
    `export`, `sweep`, `inspect`, ...): raised where the main thread is, so that every output
    being written is aborted on the way out (its partial file removed, its lock released)
    and the command exits 128 + the signal's number, with one line and no traceback. A
    BaseException, as KeyboardInterrupt is, so that no `except Exception` swallows it."""

    def __init__(self, signum):
        super().__init__(signum)
        self.signum = signum


def raise_stopped(signum, _frame):
    """The handler: the first stop signal raises Stopped; any later one is ignored, so that
    the clean-up it started runs to its end."""
    import signal
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, signal.SIG_IGN)
    raise Stopped(signum)
