"""`rig station`: the operator's station in a browser; `rig station user add`: its users."""
import sys

from rig.errors import RigInputError


def cmd_station(args):
    from rig.config.station import read_station
    _need_extra()
    from rig.station.server import StationServer, log_to_stderr
    config = read_station(args.station_file)
    server = StationServer(config)
    log_to_stderr()
    host = args.host or config.web.host
    port = config.web.port if args.port is None else args.port
    server.serve(host, port, "--host" if args.host else f"{config.path}: web.host",
                 "--port" if args.port is not None else f"{config.path}: web.port")
    return 0


def cmd_user_add(args):
    _need_extra()
    from rig.station.users import add_user
    if sys.stdin.isatty():
        import getpass
        password = getpass.getpass(f"password for {args.name}: ")
        if getpass.getpass("again: ") != password:
            raise RigInputError("password", "the two did not match: nothing written")
    else:
        password = sys.stdin.readline().rstrip("\n")
        if not password:
            raise RigInputError("password", "no password on standard input (one line, 8 to "
                                            "1024 characters): nothing written")
    add_user(args.users, args.name, args.role, password)
    print(f"rig station: {args.name} ({args.role}) in {args.users}")
    return 0


def cmd_user_remove(args):
    _need_extra()
    from rig.station.users import remove_user
    remove_user(args.users, args.name)
    print(f"rig station: {args.name} removed from {args.users} (their sessions end at their "
          f"next request)")
    return 0


def cmd_user_list(args):
    _need_extra()
    from rig.station.users import read_users
    users = read_users(args.users)
    for name, u in sorted(users.items()):
        print(f"{name:<32} {u.role:<9} {'password' if u.password else 'proxy only'}")
    if not users:
        print(f"no users in {args.users}")
    return 0


def _port(text):
    import argparse
    try:
        port = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: a port number 0 to 65535") from None
    if not 0 <= port <= 65535:
        raise argparse.ArgumentTypeError(f"{port}: a port number 0 to 65535")
    return port


def _need_extra():
    try:
        import argon2  # noqa: F401
        import starlette  # noqa: F401
        import uvicorn  # noqa: F401
    except ImportError as exc:
        raise RigInputError("rig station", f"needs the station extra (pip install "
                                           f"'ehps-rig[station]'): {exc.name} is missing") \
            from None


def add_parsers(sub):
    from rig.station import ROLES
    p = sub.add_parser("station", help="the operator's station in a browser: the benches, "
                                       "plans and results of a station file")
    p.add_argument("--station-file", metavar="FILE",
                   help="the station's file: [station], [results], [web], [[benches]] "
                        "(default $RIG_STATION_FILE)")
    p.add_argument("--host", help="the address to serve on (default: the file's web.host, "
                                  "127.0.0.1; another needs web.allow_remote = true)")
    p.add_argument("--port", type=_port, help="the port (default: the file's web.port, 8410; "
                                            "0: any free one, printed)")
    p.set_defaults(func=cmd_station)
    users = p.add_subparsers(dest="station_command", parser_class=type(p))
    u = users.add_parser("user", help="the station's users file")
    uu = u.add_subparsers(dest="user_command", required=True, parser_class=type(p))
    a = uu.add_parser("add", help="add or replace a user (the password from the terminal, "
                                  "twice, or one line of standard input)")
    a.add_argument("users", metavar="USERS_FILE")
    a.add_argument("name", metavar="NAME")
    a.add_argument("--role", required=True, choices=ROLES)
    a.set_defaults(func=cmd_user_add)
    r = uu.add_parser("remove", help="remove a user (their sessions end at their next "
                                     "request)")
    r.add_argument("users", metavar="USERS_FILE")
    r.add_argument("name", metavar="NAME")
    r.set_defaults(func=cmd_user_remove)
    ls = uu.add_parser("list", help="the users and their roles (never their hashes)")
    ls.add_argument("users", metavar="USERS_FILE")
    ls.set_defaults(func=cmd_user_list)
