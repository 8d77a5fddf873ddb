"""Errors caused by bad input: the CLI prints them as one line and exits with status 2."""
from os import PathLike


class RigInputError(Exception):
    """A file or value given to the rig is unusable. `source` names the file (or option)."""

    def __init__(self, source: str | PathLike[str], problem: str) -> None:
        super().__init__(one_line(f"{source}: {problem}"))
        self.source = str(source)
        self.problem = problem


class DaemonTimeout(Exception):
    """The daemon did not answer within the client's time: its own exit status (4), not a
    bad input's. The request's time to live was shorter, so the daemon did not act on it
    after this. (rig.bench.control_client raises it; it lives here so that the CLI's entry
    point catches it without importing the client and its sockets.)"""
    exit_status = 4


class StoreUnavailable(Exception):
    """The results store could not be reached or written: the run is not in it (its folder
    is the record; `rig results import` adds it later). (rig.results.store raises it; it
    lives here for the CLI's entry point, as DaemonTimeout does.)"""

    exit_status = 4

    def __init__(self, where: str, problem: str) -> None:
        super().__init__(one_line(f"{where}: {problem}"))
        self.where, self.problem = where, problem


def one_line(text: str) -> str:
    """text with its control characters escaped (a newline as \\n): a message about a file
    or key whose name holds a newline stays one line."""
    if text.isprintable():
        return text
    return "".join(c if c.isprintable() else c.encode("unicode_escape").decode("ascii")
                   for c in text)


def toml_problem(exc: BaseException) -> str:
    """What tomllib's errors other than TOMLDecodeError mean: an integer longer than
    Python converts (4300 digits: ValueError) or nesting deeper than the interpreter's
    recursion (RecursionError)."""
    if isinstance(exc, RecursionError):
        return "nested too deeply"
    return "an integer with more digits than any quantity needs (over 4300)"


def check_text(value: object, source: str, max_chars: int, what: str,
               blank_ok: bool = False) -> str:
    """A free-text input (who, where, why): a string of 1 to max_chars printable characters
    (no newline, CR, DEL or ESC: nothing a terminal, a log line or a TOML string would take
    as more), not blank unless blank_ok; else RigInputError(source, "'value': what")."""
    if not isinstance(value, str) or not (value if blank_ok else value.strip()) \
            or len(value) > max_chars or not value.isprintable():
        raise RigInputError(source, f"{value!r}: {what}")
    return value
