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
