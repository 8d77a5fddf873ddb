"""Real-time set-up of the daemon process and systemd notification.

Each step is applied only where the config asks for it and the process is permitted; where
it is not, a warning says what was skipped and why. Nothing here is needed for correctness;
it narrows the loop's lateness on a bench PC.
"""
import ctypes
import ctypes.util
import gc
import os
import socket

MCL_CURRENT, MCL_FUTURE = 1, 2


def apply_realtime(rt):
    """Apply a RealtimeSection. Returns (applied, warnings) as lists of strings."""
    applied, warnings = [], []
    if rt.cpu >= 0:
        try:
            os.sched_setaffinity(0, {rt.cpu})
            applied.append(f"pinned to CPU {rt.cpu}")
        except (OSError, ValueError) as exc:
            warnings.append(f"CPU affinity {rt.cpu} not applied: {exc}")
    if rt.priority > 0:
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(rt.priority))
            applied.append(f"SCHED_FIFO priority {rt.priority}")
        except (OSError, AttributeError) as exc:
            warnings.append(f"SCHED_FIFO {rt.priority} not permitted ({exc}); running with "
                            f"normal scheduling")
    if rt.lock_memory:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True)
        if libc.mlockall(MCL_CURRENT | MCL_FUTURE) != 0:
            err = ctypes.get_errno()
            warnings.append(f"mlockall not permitted ({os.strerror(err)}); pages may fault")
        else:
            applied.append("memory locked")
    freeze_startup_objects()
    applied.append("gc frozen after start-up")
    return applied, warnings


def freeze_startup_objects():
    """Collect once, then move every object alive now out of the collector's reach: the
    set-up's large heap (numba, scipy, the configs) is never rescanned by a gen-2 collection
    inside the loop."""
    gc.collect()
    gc.freeze()


class SystemdNotifier:
    """sd_notify over $NOTIFY_SOCKET (READY=1, WATCHDOG=1, STOPPING=1, STATUS=...).
    A no-op when the process is not started by systemd."""

    def __init__(self, env=None):
        env = os.environ if env is None else env
        addr = env.get("NOTIFY_SOCKET")
        self.sock = None
        self.watchdog_usec = int(env.get("WATCHDOG_USEC", "0") or 0)
        if addr:
            if addr.startswith("@"):
                addr = "\0" + addr[1:]
            self.sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
            self.addr = addr

    @property
    def enabled(self):
        return self.sock is not None

    def notify(self, text):
        """Never blocks the loop: if the manager's queue is full the message is dropped."""
        if self.sock is not None:
            try:
                self.sock.sendto(text.encode(), socket.MSG_DONTWAIT, self.addr)
            except OSError:
                pass
