"""What the commands share: the argument parser that refuses in the rig's one line, the
number and address types, the config and live-view options, and how a command finds its
bench and scenario.
"""
import argparse
import math
import re
import sys
from pathlib import Path

from rig.errors import RigInputError
from rig.strict_json import dumps as strict_dumps


def print_json(obj):
    """Machine output: strict RFC 8259 JSON (a value that is not a finite number is null)."""
    sys.stdout.write(strict_dumps(obj, indent=1))
    sys.stdout.write("\n")


class RigArgumentParser(argparse.ArgumentParser):
    """argparse, but a usage error is one line `rig: OPTION: problem` and exit 2, as for
    every other bad input."""

    def error(self, message):
        m = re.match(r"argument ([^:]+): (.*)", message)
        if m:
            raise RigInputError(m.group(1).split("/")[-1], m.group(2))
        raise RigInputError("command line", message)


def number(kind, *, lo=None, hi=None, lo_open=False):
    """An argparse type: a finite float within [lo, hi] ((lo, hi] with lo_open)."""
    def parse(text):
        try:
            value = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
        if not math.isfinite(value):
            raise argparse.ArgumentTypeError(f"{text!r} is not a finite number")
        if lo is not None and (value <= lo if lo_open else value < lo):
            raise argparse.ArgumentTypeError(f"{text} must be {'>' if lo_open else '>='} {lo:g}")
        if hi is not None and value > hi:
            raise argparse.ArgumentTypeError(f"{text} must be <= {hi:g}")
        return value
    parse.__name__ = kind          # argparse names the type in its message
    return parse


SECONDS = number("seconds", lo=0.0, hi=1.0e7, lo_open=True)


def whole_number(kind, lo, hi, what=None):
    """An argparse type: a whole number in [lo, hi] (decimal digits only)."""
    def parse(text):
        try:
            value = int(text, 10)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not a {kind}") from None
        if not lo <= value <= hi:
            raise argparse.ArgumentTypeError(f"{text} is not {what or f'{lo} to {hi}'}")
        return value
    parse.__name__ = kind
    return parse


# a TCP port, 0 (any free port) to 65535; a number of local worker processes
PORT = whole_number("port number", 0, 65535, "a port (0-65535)")


WORKERS = whole_number("whole number", 1, 64)


def ADDRESS(text):
    """An argparse type: an IP address to listen on (or localhost)."""
    import ipaddress
    if text == "localhost":
        return text
    try:
        return str(ipaddress.ip_address(text))
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not an IP address") from None


def SCHEDULER(text):
    """An argparse type: a Dask scheduler's address, tcp://HOST:PORT (HOST a name or an
    address, PORT 1-65535)."""
    import re
    m = re.fullmatch(r"tcp://(\[[0-9A-Fa-f:.]+\]|[A-Za-z0-9.-]+):(\d{1,5})", text)
    if m is None or not 1 <= int(m[2]) <= 65535:
        raise argparse.ArgumentTypeError(f"{text!r} is not tcp://HOST:PORT")
    return text


def add_config_args(p):
    p.add_argument("--bench", help="bench setup TOML (default: the bench.toml of the scenario's "
                                    "article folder, else the default article's); a path or an article's name")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="override a config key, e.g. controller.prefilter=lowpass, "
                        "plant.mechanics.column_friction_nm=0, scenario.duration_s=2")


def add_live_args(p):
    p.add_argument("--live", action="store_true",
                   help="serve the run to Foxglove (WebSocket) while it runs; the URL is printed")
    p.add_argument("--live-host", default=None, metavar="ADDRESS", type=ADDRESS,
                   help="address to listen on (default: 127.0.0.1, this machine only)")
    p.add_argument("--live-port", type=PORT, default=None,
                   help="port to listen on (default: 8765; 0: any free port)")


def live_spec(args):
    from rig.logs.live import DEFAULT_HOST, DEFAULT_PORT, LiveSpec
    if not args.live:
        for opt in ("live_host", "live_port"):
            if getattr(args, opt) is not None:
                raise RigInputError("--" + opt.replace("_", "-"), "needs --live")
        return None
    return LiveSpec(args.live_host if args.live_host is not None else DEFAULT_HOST,
                    args.live_port if args.live_port is not None else DEFAULT_PORT)


def progress_wanted(args):
    """A progress bar on a terminal, unless --no-progress."""
    return not args.no_progress and sys.stderr.isatty()


def print_live_url(url):
    print(f"live view: {url} (Foxglove: open connection, Foxglove WebSocket)", flush=True)


def with_project():
    """The working directory's own articles, where it is a project folder (plant_models/,
    controllers/, config/): loadable by name beside the shipped ones."""
    from rig.config.articles import add_project
    add_project(Path.cwd())


def bench_path(spec, source="--bench"):
    """A bench file given as a path or as an article's name (its folder's bench.toml);
    None: the default article's (rig_config.DEFAULT_ARTICLE)."""
    from rig.config import default_article, default_bench
    from rig.config.articles import bench_of_name
    with_project()
    if spec is None:
        return default_bench(default_article())
    path = Path(spec)
    if not path.is_file() and path.suffix != ".toml" and len(path.parts) == 1:
        return bench_of_name(spec, spec, source)
    return path


def bench_for(args):
    """--bench if given, else the bench of the scenario's article folder, else the default
    article's."""
    from rig.config import resolve_scenario
    with_project()
    if args.bench:
        return bench_path(args.bench)
    bench = resolve_scenario(args.scenario)[0] if getattr(args, "scenario", None) else None
    return bench or bench_path(None)


def scenario_for(args, setup_bench):
    """The scenario given (a path, an article's name or ARTICLE/NAME), else the article's
    default scenario (article.default_scenario)."""
    from rig.config import default_scenario, resolve_scenario
    with_project()
    if args.scenario:
        return resolve_scenario(args.scenario, "--scenario")[1]
    return default_scenario(setup_bench)


SET_HELP = ("override a config key before validation (repeatable): can.bitrate=500000, "
            "plant.mechanics.column_friction_nm=0, scenario.duration_s=2, ...")


def format_ms(seconds):
    return f"{1e3 * seconds:.1f} ms" if seconds is not None and math.isfinite(seconds) \
        else "undefined"
