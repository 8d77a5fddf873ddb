"""The `rig` command line, a module a command group: sim (articles, replay, sweep,
analyze), logs (inspect, export), bench (run, test, ctl, calibrate, plant); args holds what
they share, process the process around a command, main the parser and the entry point.

Bad input (a missing or malformed file, an unknown key, a value out of range, a log that is
not MCAP) ends with one line `rig: SOURCE: problem` on stderr and exit status 2.
"""
import os

# pydantic looks through every installed distribution's entry points for plugins of its own
# the first time a model is built (about a hundredth of a second of every command's
# start-up); the rig has none. A lab that uses one sets PYDANTIC_DISABLE_PLUGINS itself
# (to "" for all of them).
os.environ.setdefault("PYDANTIC_DISABLE_PLUGINS", "__all__")
# NumPy's OpenBLAS starts a thread for each further core, which spins after its work on the
# cores the log writer (and on a bench, everything beside the loop) runs on; the rig's
# matrices are a few rows (the linear analyses, the controller's design), far below where
# threads pay. Set before NumPy is imported; a user's own setting stands, in any of the
# three variables OpenBLAS reads (an empty one it reads as unset: a thread a core).
if not any(os.environ.get(k) for k in ("OPENBLAS_NUM_THREADS", "GOTO_NUM_THREADS",
                                       "OMP_NUM_THREADS")):
    os.environ["OPENBLAS_NUM_THREADS"] = "1"

from rig.cli.main import build_parser, entry, main  # noqa: E402

__all__ = ["build_parser", "entry", "main"]
