"""The process around a command: its signals, its standard streams, the environment it
reads and the third-party libraries' log lines.
"""
import gc
import os
import signal
import sys

from rig.errors import RigInputError, one_line
from rig.loop.stop import StopRequest, raise_stopped

STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)


STOP = StopRequest()      # set by SIGINT/SIGTERM in `rig run` and `rig plant`


RESET = StopRequest()     # set by SIGUSR1 in `rig run`: a reset request


def _stop_on_signals(argv):
    """`rig run`, `rig plant` and `rig calibrate` catch the stop signals before anything
    slow starts: from here on a SIGINT or SIGTERM (once or many times, to the process or its
    group) only asks for a clean stop, which the run honours as soon as it can (the safe
    commands, a finished log). In `rig run`, SIGUSR1 is a reset request. Every other command
    is stopped by the first of them where it is (rig.loop.stop.Stopped)."""
    words = [a for a in argv if not a.startswith("-")]
    if words[:1] in (["run"], ["plant"], ["calibrate"], ["test"]):
        for sig in STOP_SIGNALS:
            signal.signal(sig, STOP.set)
    else:
        # every other command stops where it is: rig.loop.stop.Stopped aborts its outputs on the
        # way out and main() exits 128 + the signal
        for sig in STOP_SIGNALS:
            signal.signal(sig, raise_stopped)
    if words[:1] == ["run"]:
        signal.signal(signal.SIGUSR1, RESET.set)


def _quiet_stdout():
    """stdout cannot be written (full disk, closed pipe): send the rest to /dev/null so the
    interpreter's own flush at exit does not print a second error."""
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        os.close(devnull)
    except (OSError, ValueError):
        pass


def _keep_out_mdf(argv):
    """python-can imports asammdf (a third of a second) when it is imported, for its MF4
    reader and writer. Only `rig export` and an open-loop replay of a trace may need MF4:
    for every other command the rig hides asammdf from python-can (which then leaves MF4
    out, as it does where asammdf is not installed)."""
    if "asammdf" in sys.modules or "can" in sys.modules:
        return
    if argv[:1] == ["export"] or "--can-log" in argv or any(a.startswith("--can-log=")
                                                            for a in argv):
        return
    sys.modules["asammdf"] = None


def _pause_collector(argv):
    """A replay's start (imports, configuration, set-up) makes some 10^5 objects and no
    garbage, and the collector's full passes over them cost it about 60 ms of 360
    (`benchmarks/replay_speed.py`'s start-up figure); its periods run without the collector
    anyway (rig.sim.replay). So `rig replay` starts with the collector off; the replay turns
    it back on when its periods end. Not an open-loop replay of a trace (--can-log), whose
    run keeps the collector. Returns whether it was on (main puts it back)."""
    if argv[:1] != ["replay"] or not gc.isenabled() or \
            any(a == "--can-log" or a.startswith("--can-log=") for a in argv):
        return False
    gc.disable()
    return True


def _check_environment():
    """The environment the rig reads, checked like any other input."""
    mode = os.environ.get("RIG_KERNELS")
    if mode is not None:
        from rig.kernels import MODE_ENV, MODES
        if mode not in MODES:
            raise RigInputError(MODE_ENV, f"{mode!r} is not one of {', '.join(MODES)}")


def _closed_stdio():
    """A standard stream closed when the rig was started (`rig articles >&-`): Python has
    None there; what would go to it goes nowhere instead, and the exit status still says
    how the command ended."""
    for name in ("stdout", "stderr"):
        if getattr(sys, name) is None:
            setattr(sys, name, open(os.devnull, "w"))


class _ThirdPartyLines:
    """A logging handler for the libraries the rig uses (python-can, cantools, asammdf,
    the results store's psycopg and SQLAlchemy):
    what they would print raw ("Kvaser canlib is unavailable.", "TRCReader: Failed to parse
    message") becomes one line of the rig's, `rig: warning: LIBRARY: ...`."""
    import logging as _logging

    class Handler(_logging.Handler):
        def emit(self, record):
            try:
                print(one_line(f"rig: warning: {record.name.split('.')[0]}: "
                               f"{record.getMessage()}"), file=sys.stderr)
            except Exception:       # a message that cannot be formatted is not worth a crash
                pass

    @classmethod
    def install(cls):
        import logging
        # cantools warns of what the rig's own DBC checks refuse with a better line (a
        # frame id defined twice): only its errors are passed on
        # psycopg warns as it drops a connection the store has already reported lost
        for name, level in (("can", logging.WARNING), ("cantools", logging.ERROR),
                            ("asammdf", logging.WARNING), ("psycopg", logging.ERROR),
                            ("sqlalchemy", logging.ERROR)):
            lg = logging.getLogger(name)
            if not any(isinstance(h, cls.Handler) for h in lg.handlers):
                lg.addHandler(cls.Handler(level))
            lg.propagate = False
