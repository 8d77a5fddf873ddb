"""`rig`: the parser of every command, and the entry point that turns what a command
raises into its one line and exit status.
"""
import argparse
import gc
import os
import signal
import sys

from rig.cli import bench, logs, results, sim, station
from rig.cli.args import RigArgumentParser
from rig.cli.process import (
    _check_environment,
    _closed_stdio,
    _keep_out_mdf,
    _pause_collector,
    _quiet_stdout,
    _stop_on_signals,
    _ThirdPartyLines,
)
from rig.errors import DaemonTimeout, RigInputError, StoreUnavailable, one_line
from rig.loop.stop import Stopped


class _VersionAction(argparse.Action):
    """`--version`: the installed version, looked up only when asked for (the package
    metadata's reader costs every other command's start-up some tens of ms)."""

    def __init__(self, option_strings, dest=argparse.SUPPRESS, default=argparse.SUPPRESS,
                 help="show the program's version number and exit"):
        super().__init__(option_strings, dest=dest, default=default, nargs=0, help=help)

    def __call__(self, parser, namespace, values, option_string=None):
        from rig.provenance import installed_version
        print(f"rig (ehps-rig) {installed_version() or 'unknown (not installed)'}")
        parser.exit()


def build_parser():
    ap = RigArgumentParser(prog="rig", description="Hydraulic power-steering test rig software")
    ap.add_argument("--version", action=_VersionAction)
    sub = ap.add_subparsers(dest="command", required=True, parser_class=RigArgumentParser)
    sim.add_parsers(sub)
    logs.add_parsers(sub)
    bench.add_parsers(sub)
    results.add_parsers(sub)
    station.add_parsers(sub)
    return ap


def main(argv=None):
    _closed_stdio()
    _ThirdPartyLines.install()
    argv = sys.argv[1:] if argv is None else list(argv)
    _keep_out_mdf(argv)
    _stop_on_signals(argv)
    collector = _pause_collector(argv)
    try:
        _check_environment()
        args = build_parser().parse_args(argv)
        code = args.func(args)
        sys.stdout.flush()
        return code
    except RigInputError as exc:
        print(f"rig: {exc}", file=sys.stderr)
        return 2
    except StoreUnavailable as exc:
        print(one_line(f"rig: cannot reach the results store {exc}"), file=sys.stderr)
        return exc.exit_status
    except DaemonTimeout as exc:
        print(one_line(f"rig: {exc}"), file=sys.stderr)
        return exc.exit_status
    except Stopped as exc:
        name = signal.Signals(exc.signum).name
        print(f"rig: stopped by {name}: what was not finished was not written (no partial "
              f"file, no lock left)", file=sys.stderr)
        return 128 + exc.signum
    except BrokenPipeError:
        _quiet_stdout()
        return 0
    except OSError as exc:
        # an output the checks could not foresee: a disk that fills, stdout on /dev/full
        where = exc.filename or "stdout"
        if where == "stdout":
            _quiet_stdout()
        print(f"rig: {where}: {exc.strerror or exc}", file=sys.stderr)
        return 2
    finally:
        if collector:
            gc.enable()


def entry():
    """The console script: main, then a prompt exit once its files are closed (the
    interpreter's teardown of numba and numpy costs a replay a quarter of a second)."""
    code = main()
    try:
        sys.stdout.flush()
        sys.stderr.flush()
    except OSError:
        pass
    os._exit(code)
