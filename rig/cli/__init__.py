"""The `rig` command line, a module a command group: sim (articles, replay, sweep,
analyze), logs (inspect, export), bench (run, test, ctl, calibrate, plant); args holds what
they share, process the process around a command, main the parser and the entry point.

Bad input (a missing or malformed file, an unknown key, a value out of range, a log that is
not MCAP) ends with one line `rig: SOURCE: problem` on stderr and exit status 2.
"""
from rig.cli.main import build_parser, entry, main

__all__ = ["build_parser", "entry", "main"]
