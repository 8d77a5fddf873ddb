"""Real-time set-up of the daemon's loop, the placement of its helpers, and systemd
notification.

The loop's settings (`[realtime]`) belong to the loop's thread alone:

- SCHED_FIFO at `priority`, with SCHED_RESET_ON_FORK, so that no process started after it
  (the log writer, anything a library forks) inherits the policy;
- the pin to `cpu`, after which every helper (the log writer's process, the control
  socket's thread) is placed on the other CPUs the process was allowed before the pin, and
  at normal scheduling, whenever it was started (`place_helper`, `release_helper_thread`);
- mlockall, so that no page of the loop faults after start-up;
- the timer slack of the loop's thread (`timer_slack_ns`; the kernel's default is 50 us
  for a normally scheduled thread, and it does not apply to a SCHED_FIFO one);
- the gc frozen after start-up.

The busy-wait tail before each deadline (`spin_us`) is the clock's (rig.loop.clock.MonotonicClock).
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
PR_SET_TIMERSLACK = 29
RESET_ON_FORK = getattr(os, "SCHED_RESET_ON_FORK", 0x40000000)

# where helpers go once the loop is pinned: the CPUs the process was allowed before the pin,
# less the loop's (None while the loop is not pinned: helpers are left where they are)
_helper_cpus = None


def _libc():
    return ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True)


def helper_cpus():
    """The CPUs a helper of the loop may run on, or None where the loop is not pinned."""
    return _helper_cpus


def apply_realtime(rt):
    """Apply a RealtimeSection to the calling thread (the loop's). Returns (applied,
    warnings) as lists of strings."""
    global _helper_cpus
    applied, warnings = [], []
    if rt.cpu >= 0:
        before = os.sched_getaffinity(0)
        try:
            os.sched_setaffinity(0, {rt.cpu})
            others = before - {rt.cpu}
            _helper_cpus = others or None
            applied.append(f"pinned to CPU {rt.cpu}")
            if not others:
                warnings.append(f"no CPU but {rt.cpu} is allowed: the log writer shares "
                                f"the loop's CPU")
        except (OSError, ValueError) as exc:
            warnings.append(f"CPU affinity {rt.cpu} not applied: {exc}")
    if rt.priority > 0:
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO | RESET_ON_FORK,
                                  os.sched_param(rt.priority))
            applied.append(f"SCHED_FIFO priority {rt.priority} (reset on fork)")
        except (OSError, AttributeError) as exc:
            warnings.append(f"SCHED_FIFO {rt.priority} not permitted ({exc}); running with "
                            f"normal scheduling")
    if rt.lock_memory:
        if _libc().mlockall(MCL_CURRENT | MCL_FUTURE) != 0:
            err = ctypes.get_errno()
            warnings.append(f"mlockall not permitted ({os.strerror(err)}); pages may fault")
        else:
            applied.append("memory locked")
    if rt.timer_slack_ns > 0:
        if _libc().prctl(PR_SET_TIMERSLACK, ctypes.c_ulong(rt.timer_slack_ns), 0, 0, 0) != 0:
            warnings.append(f"timer slack {rt.timer_slack_ns} ns not applied "
                            f"({os.strerror(ctypes.get_errno())})")
        else:
            applied.append(f"timer slack {rt.timer_slack_ns} ns")
    if rt.spin_us > 0:
        applied.append(f"busy-wait {rt.spin_us:g} us before each deadline")
    freeze_startup_objects()
    applied.append("gc frozen after start-up")
    return applied, warnings


def place_helper(pid):
    """Put a helper process of the loop's (the log writer) where it cannot delay the loop:
    normal scheduling, whatever it inherited, and off the loop's CPU once the loop is pinned.
    Best effort: a helper that has already ended is left alone."""
    try:
        if os.sched_getscheduler(pid) != os.SCHED_OTHER:
            os.sched_setscheduler(pid, os.SCHED_OTHER, os.sched_param(0))
        if _helper_cpus is not None:
            os.sched_setaffinity(pid, _helper_cpus)
    except (ProcessLookupError, PermissionError):
        pass


def release_helper_thread():
    """Called first in a helper thread (a thread inherits its creator's policy and pin):
    normal scheduling, and off the loop's CPU once the loop is pinned."""
    place_helper(0)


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
