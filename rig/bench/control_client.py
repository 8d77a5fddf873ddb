"""`rig ctl`'s end of the control channel: the socket checked before it is trusted, one
request sent with its deadline, the reply parsed strictly, and DaemonTimeout when the
daemon does not answer in time (rig.bench.operator tells the whole story).
"""
import json
import os
import pwd
import socket
import stat
import time
from pathlib import Path

from rig.bench.control_socket import SOCKET_MODE
from rig.bench.requests import CLIENT_MARGIN_S, DEFAULT_TTL_S, TTL_RANGE_S, WORDS
from rig.errors import DaemonTimeout, RigInputError

_request_ids = iter(range(1, 1 << 62))


def check_socket(path, daemon_user=None):
    """The control socket at path, refused in one line when it is missing, not a socket, of
    another mode than 0660 (a socket anyone may write to could enable the rig), owned by
    another user than root, the caller or `daemon_user` (another user's socket, where it
    could be put, would answer in the daemon's place), or in a folder everyone may write
    (where anyone could put one)."""
    path = Path(path)
    try:
        st = os.lstat(path)
    except FileNotFoundError:
        raise RigInputError(path, "no control socket (is `rig run` running with this log "
                                  "folder?)") from None
    if not stat.S_ISSOCK(st.st_mode):
        raise RigInputError(path, "not a socket")
    mode = stat.S_IMODE(st.st_mode)
    if mode != SOCKET_MODE:
        raise RigInputError(path, f"mode {mode:04o}, expected {SOCKET_MODE:04o}: refused (a "
                                  f"wider socket lets others drive the rig)")
    owners = {0, os.getuid()}
    if daemon_user is not None:
        try:
            owners.add(pwd.getpwnam(daemon_user).pw_uid)
        except KeyError:
            raise RigInputError("--daemon-user", f"{daemon_user!r}: no such user") from None
    if st.st_uid not in owners:
        try:
            owner = pwd.getpwuid(st.st_uid).pw_name
        except KeyError:
            owner = f"uid {st.st_uid}"
        raise RigInputError(path, f"owned by {owner}, not root, you or the daemon's user "
                                  f"(--daemon-user): refused (it may not be the daemon's)")
    folder = os.stat(path.parent)
    if folder.st_mode & stat.S_IWOTH:
        raise RigInputError(path, "its folder is writable by everyone: refused (anyone "
                                  "could have put a socket there)")
    return path


def send_request(path, word, ttl_s=DEFAULT_TTL_S, daemon_user=None, for_=None):
    """Send one request to the daemon at the socket path, as a JSON-RPC 2.0 call with an id
    and its time to live; returns its reply (a dict). for_: whom the client acts for (a
    station's web user), named in the daemon's event beside the socket's peer. The client
    waits the ttl and CLIENT_MARGIN_S more: past the ttl the daemon answers "not executed"
    itself, so a client that gives up has heard that its request was not (and will not
    be) done."""
    if word not in WORDS:
        raise RigInputError("rig ctl", f"{word!r}: not a request; one of {', '.join(WORDS)}")
    lo, hi = TTL_RANGE_S
    if not lo <= ttl_s <= hi:
        raise RigInputError("--ttl", f"{ttl_s:g} s: a time to live in [{lo:g}, {hi:g}] s")
    path = check_socket(path, daemon_user)
    request_id = f"{os.getpid()}-{next(_request_ids)}"
    now = time.monotonic()
    # the request's own deadline travels with it: a daemon that reads it only later (it was
    # stopped, or swapped out) refuses it rather than act after this client gave up
    call = {"jsonrpc": "2.0", "id": request_id, "method": word,
            "params": {"ttl_s": ttl_s, "until_monotonic_s": now + ttl_s}}
    if for_ is not None:
        call["params"]["for"] = for_
    wait_s = ttl_s + CLIENT_MARGIN_S
    deadline = now + wait_s                     # for the whole answer, however it trickles
    s = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    s.settimeout(wait_s)
    try:
        try:
            s.connect(str(path))
        except OSError as exc:
            raise RigInputError(path, f"no daemon answers ({exc.strerror or exc})") from None
        try:
            s.sendall(json.dumps(call).encode() + b"\n")
        except (BrokenPipeError, ConnectionResetError):
            pass            # turned away before it was read (busy): its answer is waiting
        data = b""
        while not data.endswith(b"\n"):
            left = deadline - time.monotonic()
            if left <= 0:
                raise TimeoutError
            s.settimeout(left)
            try:
                chunk = s.recv(4096)
            except ConnectionResetError:
                break
            if not chunk:
                break
            data += chunk
            if len(data) > MAX_REPLY_BYTES:
                raise RigInputError(path, f"the daemon's answer is longer than "
                                          f"{MAX_REPLY_BYTES} bytes: not read")
    except TimeoutError:
        raise DaemonTimeout(f"{path}: the daemon did not answer in {wait_s:g} s; the request "
                            f"({word}, id {request_id}) had {ttl_s:g} s to live: it may have "
                            f"been executed within them, never after (ask rig ctl status)") \
            from None
    finally:
        s.close()
    reply = parse_reply(data, path)
    if reply.get("id") not in (None, request_id):
        raise RigInputError(path, f"the daemon's answer is for request {reply['id']!r}, not "
                                  f"{request_id!r}")
    return reply


# what a reply may hold: the loop's answer (rig.loop.cycle.ControlLoop.operator_request) or the
# server's refusal; anything else from the socket is not the daemon's
MAX_REPLY_BYTES = 65536


REPLY_FIELDS = {"ok": bool, "request": str, "state": str, "t_s": (int, float),
                "faults": int, "overruns": int, "refused": str, "safe_reason": str,
                "error": str, "by": str, "id": (int, str), "not_executed": bool,
                "cycles": int, "faults_by_kind": dict, "bench_io": dict, "utc": str,
                "values": dict, "log": str, "calibration": dict}


def parse_reply(data, path):
    """The daemon's reply (one JSON object of REPLY_FIELDS), checked as any input: strict
    JSON (no NaN), an object, each known field of its type (a bool is not a count), the
    texts printable once the client prints them (rig.errors.one_line)."""
    def no_constant(name):
        raise ValueError(f"{name} is not JSON")
    try:
        reply = json.loads(data, parse_constant=no_constant)
    except (ValueError, RecursionError):
        raise RigInputError(path, "the daemon's answer is not JSON") from None
    if not isinstance(reply, dict) or "ok" not in reply:
        raise RigInputError(path, "the daemon's answer is not a reply (a JSON object with "
                                  "'ok')")
    for key, kind in REPLY_FIELDS.items():
        if key not in reply:
            continue
        value = reply[key]
        if value is None and key == "id":
            continue                         # the answer to a plain word has no id
        if not isinstance(value, kind) or (kind is not bool and isinstance(value, bool)):
            raise RigInputError(path, f"the daemon's answer: {key} is not "
                                      f"{getattr(kind, '__name__', 'a number')}")
    for key, kind in (("faults_by_kind", int), ("bench_io", str), ("values", (int, float)),
                      ("calibration", (str, type(None)))):
        inner = reply.get(key, {})
        if not all(isinstance(k, str) and isinstance(v, kind) and not isinstance(v, bool)
                   for k, v in inner.items()):
            raise RigInputError(path, f"the daemon's answer: {key} is not a table of "
                                      f"{getattr(kind, '__name__', 'number')}s")
    return reply
