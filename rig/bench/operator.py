"""The operator's side of the bench: requests (enable, disable, reset, status), the control
channel that carries them to a running daemon, and the daemon's status line.

States as an operator knows them (rig.loop.safety.Supervisor): init -> armed (every sensor frame
seen and plausible; commands still safe) -> running only when an operator asks (`rig ctl
enable`, or `rig run --enable` where `[operator] auto_enable` allows it, once at start);
safe on any fault, latched; `reset` only when the cause has cleared, back to init and so
to armed, never straight to running.

The control channel is a Unix stream socket `rig.sock` in the run's log folder, mode 0660
(the daemon's user and group), in a folder the daemon owns and nobody else may write. Any
number of clients at once (a pool of MAX_CLIENTS workers, at most PER_PEER of one user's;
a stalled or silent one costs the others nothing), one request per connection: a
JSON-RPC 2.0 call (`{"jsonrpc": "2.0", "id": 7, "method": "enable", "params": {"ttl_s":
2.0, "until_monotonic_s": ...}}`, as `rig ctl` sends it: its own deadline on the
machine's monotonic clock, which both ends of a Unix socket share) or one plain word, one
line back (strict JSON). Every request has a time to live:
the loop serves it within it, or it is answered "not executed" and never executed after,
and `rig ctl` waits longer than the ttl, so that it hears which. Every connection's peer
(SO_PEERCRED: uid, user, pid) is named in the reply and in the request's event; with
`[operator] group`, enable and reset are for root, the daemon's own user and that group's
members (disable and status for anyone who may connect: a request that makes the rig safer
is never refused for who asks). The socket's thread only parses and queues; the loop's
thread answers each request between two cycles (`OperatorRequests.serve`), so that no
request touches the loop's state while a cycle runs. `rig ctl` refuses a socket whose mode
is not 0660, one owned by another user than root, its own or the daemon's it is told of
(`--daemon-user`), and one in a folder others may write.
"""
import collections
import grp
import json
import math
import os
import pwd
import queue
import socket
import stat
import struct
import sys
import threading
import time
from pathlib import Path

from rig.errors import RigInputError
from rig.loop.realtime import release_helper_thread
from rig.strict_json import dumps as strict_dumps

WORDS = ("enable", "disable", "reset", "status")
SOCKET_NAME = "rig.sock"
SOCKET_MODE = 0o660
MAX_REQUEST_BYTES = 512          # a JSON-RPC call of a word, an id and its ttl fits
READ_TIMEOUT_S = 1.0             # a client has this long to send its line, whole
MAX_CLIENTS = 8                  # connections served at once; more are told so, at once
PER_PEER = 6                     # of one user's: the last two are always another user's
WORKER_STACK_BYTES = 256 * 1024  # a worker's stack (a request's work is shallow)
# A request the loop has not served this long after it came is never executed: a loop that
# stalls (a VM's pause, a dying process) catches up with nothing stale. 2 s is long beside
# a cycle (1 ms) and short beside an operator's patience; a client may ask for less.
DEFAULT_TTL_S = 2.0
TTL_RANGE_S = (0.05, 10.0)
CLIENT_MARGIN_S = 1.5            # rig ctl waits ttl + this: it hears "not executed"
COMMANDING = ("enable", "reset")  # what [operator] group restricts


def not_executed_reply(request):
    return {"ok": False, "request": request.word, "id": request.id, "by": request.by,
            "error": f"not executed: the loop did not serve it within its time to live "
                     f"({request.ttl_s:.3g} s)", "not_executed": True}


class Request:
    """One operator request, its time to live and, once answered, its reply (a dict).

    It is served once or not at all: the loop takes it (`take`) or whoever gives up on it
    expires it (`expire`), whichever comes first, under one lock."""
    __slots__ = ("word", "by", "id", "ttl_s", "deadline_s", "reply", "state", "_done",
                 "_lock")

    def __init__(self, word, by="operator", request_id=None, ttl_s=math.inf,
                 deadline_s=math.inf):
        self.word = word
        self.by = by
        self.id = request_id
        self.ttl_s = ttl_s
        self.deadline_s = deadline_s
        self.reply = None
        self.state = "pending"
        self._done = threading.Event()
        self._lock = threading.Lock()

    def _move(self, to):
        with self._lock:
            if self.state != "pending":
                return False
            self.state = to
            return True

    def take(self):
        """The loop serves it: True unless it has expired."""
        return self._move("taken")

    def expire(self):
        """Nobody may serve it any more: True unless the loop has taken it."""
        return self._move("expired")

    def answer(self, reply):
        self.reply = reply
        self._done.set()

    def wait(self, timeout_s):
        return self._done.wait(timeout_s)


class OperatorRequests:
    """The queue between whoever asks (the socket's threads, a test, a signal's flag) and
    the loop's thread, which serves it between cycles. clock: seconds of a monotonic clock
    (the requests' times to live run on it; a test injects its own)."""

    def __init__(self, clock=time.monotonic):
        self._queue = collections.deque()
        self.clock = clock

    def submit(self, word, by="operator", request_id=None, ttl_s=None):
        """Queue a request (one of WORDS); returns it, to wait for its reply. ttl_s: how
        long the loop has to serve it (None: no limit, for a caller in the loop's own
        process that waits for nothing)."""
        deadline = math.inf if ttl_s is None else self.clock() + ttl_s
        request = Request(word, by, request_id, math.inf if ttl_s is None else ttl_s,
                          deadline)
        if word not in WORDS:
            request.state = "refused"
            request.answer({"ok": False, "request": word, "id": request_id, "by": by,
                            "error": f"unknown request; one of {', '.join(WORDS)}"})
        else:
            self._queue.append(request)
        return request

    def notice(self, text):
        """Something the loop's event log must keep that is no request for it: a request
        turned away at the socket (who, why). Queued like a request, logged between two
        cycles, executed never."""
        request = Request("notice", text)
        request.state = "notice"
        self._queue.append(request)

    @property
    def pending(self):
        return bool(self._queue)

    def serve(self, loop, now_s):
        """Answer every queued request with the loop (ControlLoop.operator_request), but
        one past its time to live: that one is answered not executed, and the event log
        says so (it changed nothing)."""
        waiting = self._queue
        while waiting:
            request = waiting.popleft()
            if request.state == "notice":
                loop.event(int(round(now_s * 1e9)), "operator", request.by)
                continue
            if self.clock() > request.deadline_s:
                request.expire()
            if not request.take():
                loop.event(int(round(now_s * 1e9)), "operator",
                           f"{request.word} by {request.by}: not executed (its time to live, "
                           f"{request.ttl_s:.3g} s, ran out before the loop served it)")
                if request.reply is None:
                    request.answer(not_executed_reply(request))
                continue
            reply = loop.operator_request(request.word, now_s, by=request.by)
            request.answer({**reply, "id": request.id, "by": request.by})


# a Unix socket's path (sockaddr_un.sun_path) holds 108 bytes with its terminating NUL
SOCKET_PATH_MAX = 107


def check_socket_folder(folder, source):
    """Refuse, naming `source`, a folder whose control socket's path is longer than a Unix
    socket's address holds: before the run makes its folder or its log."""
    path = Path(folder) / SOCKET_NAME
    n = len(os.fsencode(os.path.abspath(path)))
    if n > SOCKET_PATH_MAX:
        raise RigInputError(source, f"{folder}: the control socket's path would be {n} bytes; "
                                    f"a Unix socket's holds {SOCKET_PATH_MAX} (choose a "
                                    f"shorter folder)")
    return folder


class Peer:
    """Who is at the other end of a connection: SO_PEERCRED's pid, uid and gid, the user's
    name from the password database."""
    __slots__ = ("pid", "uid", "gid", "user")

    def __init__(self, pid, uid, gid):
        self.pid, self.uid, self.gid = pid, uid, gid
        try:
            self.user = pwd.getpwuid(uid).pw_name
        except KeyError:
            self.user = f"uid{uid}"

    @classmethod
    def of(cls, conn):
        fmt = "3i"
        pid, uid, gid = struct.unpack(fmt, conn.getsockopt(socket.SOL_SOCKET,
                                                           socket.SO_PEERCRED,
                                                           struct.calcsize(fmt)))
        return cls(pid, uid, gid)

    def __str__(self):
        return f"{self.user} (uid {self.uid}, pid {self.pid})"


def may_command(peer, group, daemon_uid=None):
    """Whether a peer may enable or reset: root, the daemon's own user, and, where the
    bench names an operator group, its members (by the process's group or the group
    database's list); everyone who can connect where it names none."""
    if group is None:
        return True
    if peer.uid in (0, os.getuid() if daemon_uid is None else daemon_uid):
        return True
    try:
        g = grp.getgrnam(group)
    except KeyError:
        return False
    return peer.gid == g.gr_gid or peer.user in g.gr_mem


def check_control_folder(folder):
    """The folder of the control socket: the daemon's user owns it, and nobody else but
    its group may write it (in a world-writable folder another user could put a socket of
    their own where rig ctl looks)."""
    st = os.stat(folder)
    if st.st_uid != os.getuid():
        raise RigInputError(folder, f"the control socket's folder is owned by uid "
                                    f"{st.st_uid}, not the daemon's user (uid {os.getuid()})")
    if st.st_mode & stat.S_IWOTH:
        raise RigInputError(folder, "the control socket's folder is writable by everyone: "
                                    "choose a folder of the daemon's own")


class ControlServer:
    """The control socket of a running daemon: accepts connections in a thread of its own,
    each served in a thread of its own (at most MAX_CLIENTS at once): reads one request,
    queues it with its time to live and its peer, and writes back the loop's answer (or
    "not executed") as one JSON line.

    group: the bench's `[operator] group`, who may enable and reset (None: anyone who can
    connect); clock: the requests' monotonic clock (OperatorRequests')."""

    def __init__(self, folder, requests, group=None):
        self.path = Path(folder) / SOCKET_NAME
        self.requests = requests
        self.group = group
        check_socket_folder(folder, self.path)
        check_control_folder(folder)
        if self.path.exists() or self.path.is_symlink():
            if not stat.S_ISSOCK(os.lstat(self.path).st_mode):
                raise RigInputError(self.path, "exists and is not a socket: not replaced")
            if _answers(self.path):
                raise RigInputError(self.path, "another daemon is running in this folder")
            self.path.unlink()              # a socket left by a daemon that died
        self._sock = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        old_umask = os.umask(0o117)         # created 0660, never wider, not even briefly
        try:
            self._sock.bind(str(self.path))
        finally:
            os.umask(old_umask)
        os.chmod(self.path, SOCKET_MODE)
        self._sock.listen(16)
        self._sock.settimeout(0.2)
        self._closed = False
        # a fixed pool of workers, made once with small stacks (a thread's default 8 MB
        # stack is locked and touched where the daemon locks its memory); the accept thread
        # hands them connections, at most PER_PEER of one user's at a time
        self._work = queue.Queue(maxsize=MAX_CLIENTS)
        self._per_uid = collections.Counter()
        self._lock = threading.Lock()
        old_stack = threading.stack_size(WORKER_STACK_BYTES)
        try:
            self._workers = [threading.Thread(target=self._worker, name="rig-control-client",
                                              daemon=True) for _ in range(MAX_CLIENTS)]
            self._thread = threading.Thread(target=self._accept, name="rig-control",
                                            daemon=True)
            for w in self._workers + [self._thread]:
                w.start()
        finally:
            threading.stack_size(old_stack)

    def _accept(self):
        release_helper_thread()       # not at the loop's priority, nor on its CPU
        while not self._closed:
            try:
                conn, _ = self._sock.accept()
            except TimeoutError:
                continue
            except OSError:
                return
            try:
                peer = Peer.of(conn)
            except OSError:
                self._send(conn, {"ok": False, "error": "the connection has no peer "
                                                        "credentials"})
                conn.close()
                continue
            why = ""
            with self._lock:
                if self._per_uid[peer.uid] >= PER_PEER:
                    why = (f"busy: {peer.user} has {PER_PEER} connections open already "
                           f"(each has {READ_TIMEOUT_S:g} s for its request)")
                else:
                    try:
                        self._work.put_nowait((conn, peer))
                        self._per_uid[peer.uid] += 1
                    except queue.Full:
                        why = f"busy: {MAX_CLIENTS} clients are connected; try again"
            if why:
                # the loop's event log keeps every request turned away, and who made it
                self.requests.notice(f"connection by {peer} turned away: {why}")
                self._send(conn, {"ok": False, "by": str(peer), "error": why})
                conn.close()

    def _worker(self):
        release_helper_thread()
        while True:
            conn, peer = self._work.get()
            try:
                with conn:
                    self._send(conn, self._handle(conn, peer))
            except Exception:                # a client's trouble never ends the channel
                pass
            finally:
                with self._lock:
                    self._per_uid[peer.uid] -= 1

    def _handle(self, conn, peer):
        try:
            line = _read_line(conn, time.monotonic() + READ_TIMEOUT_S)
            word, request_id, ttl_s, until_s = parse_request(line)
        except (OSError, ValueError) as exc:
            return {"ok": False, "by": str(peer), "error": str(exc) or type(exc).__name__}
        if until_s is not None:
            # the client's own deadline, on the machine's monotonic clock (a Unix socket's
            # two ends share it): a request read after its client gave up (a daemon that
            # was stopped, swapped out, starved) is never served
            left = until_s - time.monotonic()
            if left <= 0:
                self.requests.notice(f"{word} by {peer}: not executed (read {-left:.3g} s "
                                     f"after its client's time to live ran out)")
                return {"ok": False, "request": word, "id": request_id, "by": str(peer),
                        "not_executed": True,
                        "error": "not executed: its time to live had run out before the "
                                 "daemon read it"}
            ttl_s = min(ttl_s, left)
        if word in COMMANDING and not may_command(peer, self.group):
            why = (f"{peer.user} may not {word} the rig (not root, the daemon's user or in "
                   f"group {self.group})")
            self.requests.notice(f"{word} by {peer}: refused: {why}")
            return {"ok": False, "request": word, "id": request_id, "by": str(peer),
                    "refused": why}
        request = self.requests.submit(word, str(peer), request_id, ttl_s)
        if request.wait(ttl_s):
            return {**request.reply, "utc": _utc_now()}
        if request.expire():
            return not_executed_reply(request)
        # the loop took it within its ttl and is answering: wait for the answer; without
        # one in time the outcome is unknown, never "not executed"
        if request.wait(CLIENT_MARGIN_S / 2):
            return {**request.reply, "utc": _utc_now()}
        return {"ok": False, "request": word, "id": request_id, "by": str(peer),
                "error": "taken by the loop within its time to live, but not answered in "
                         "time: the outcome is unknown (ask rig ctl status)"}

    @staticmethod
    def _send(conn, reply):
        try:
            conn.sendall(strict_dumps(reply).encode() + b"\n")
        except OSError:
            pass                  # the client left; nothing to tell it

    def close(self):
        self._closed = True
        try:
            self._sock.close()
        finally:
            try:
                self.path.unlink()
            except OSError:
                pass
        self._thread.join(timeout=1.0)


def _utc_now():
    import datetime
    return datetime.datetime.now(datetime.UTC).isoformat(timespec="milliseconds")


def parse_request(line):
    """(word, id, ttl_s) of a request line: a JSON-RPC 2.0 call {"jsonrpc": "2.0",
    "method": WORD, "id": ID, "params": {"ttl_s": S}} or one plain word (no id, the
    default ttl). ValueError says what is wrong."""
    try:
        text = line.decode("ascii").strip()
    except UnicodeDecodeError:
        raise ValueError(f"a request is one line of ASCII, at most {MAX_REQUEST_BYTES} "
                         f"bytes") from None
    if not text.startswith("{"):
        if not text or not text.isprintable() or " " in text:
            raise ValueError(f"a request is one word or one JSON-RPC call, one line of "
                             f"ASCII, at most {MAX_REQUEST_BYTES} bytes")
        return text, None, DEFAULT_TTL_S, None
    try:
        call = json.loads(text, parse_constant=lambda c: float("nan"))
    except (ValueError, RecursionError):
        raise ValueError("the request is not JSON") from None
    if not isinstance(call, dict) or call.get("jsonrpc") != "2.0" \
            or not isinstance(call.get("method"), str):
        raise ValueError('a call is {"jsonrpc": "2.0", "method": WORD, "id": ID, '
                         '"params": {"ttl_s": S}}')
    request_id = call.get("id")
    if request_id is not None and (isinstance(request_id, bool)
                                   or not isinstance(request_id, (int, str))):
        raise ValueError("the call's id is a number or a string")
    params = call.get("params", {})
    ttl_s = params.get("ttl_s", DEFAULT_TTL_S) if isinstance(params, dict) else None
    lo, hi = TTL_RANGE_S
    if isinstance(ttl_s, bool) or not isinstance(ttl_s, (int, float)) \
            or not lo <= ttl_s <= hi:
        raise ValueError(f"params.ttl_s is a number of seconds in [{lo:g}, {hi:g}]")
    until_s = params.get("until_monotonic_s")
    if until_s is not None and (isinstance(until_s, bool)
                                or not isinstance(until_s, (int, float))
                                or not math.isfinite(until_s)):
        raise ValueError("params.until_monotonic_s is the client's deadline, a number of "
                         "seconds of the machine's monotonic clock")
    return call["method"], request_id, float(ttl_s), until_s


def _read_line(conn, deadline_s):
    """One line, by the deadline (a client that trickles bytes is cut there), at most
    MAX_REQUEST_BYTES."""
    data = b""
    while b"\n" not in data:
        left = deadline_s - time.monotonic()
        if left <= 0:
            raise ValueError(f"no request line within {READ_TIMEOUT_S:g} s")
        conn.settimeout(left)
        try:
            chunk = conn.recv(MAX_REQUEST_BYTES + 1)
        except TimeoutError:
            raise ValueError(f"no request line within {READ_TIMEOUT_S:g} s") from None
        if not chunk:
            break
        data += chunk
        if len(data) > MAX_REQUEST_BYTES:
            raise ValueError(f"a request is at most {MAX_REQUEST_BYTES} bytes")
    return data.split(b"\n", 1)[0]


def _answers(path):
    """Whether a daemon listens on the socket at path."""
    s = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    try:
        s.connect(str(path))
        return True
    except OSError:
        return False
    finally:
        s.close()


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


class DaemonTimeout(Exception):
    """The daemon did not answer within the client's time: its own exit status (4), not a
    bad input's. The request's time to live was shorter, so the daemon did not act on it
    after this."""
    exit_status = 4


_request_ids = iter(range(1, 1 << 62))


def send_request(path, word, ttl_s=DEFAULT_TTL_S, daemon_user=None):
    """Send one request to the daemon at the socket path, as a JSON-RPC 2.0 call with an id
    and its time to live; returns its reply (a dict). The client waits the ttl and
    CLIENT_MARGIN_S more: past the ttl the daemon answers "not executed" itself, so a
    client that gives up has heard that its request was not (and will not be) done."""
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
                "cycles": int, "faults_by_kind": dict, "bench_io": dict, "utc": str}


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
    for key, kind in (("faults_by_kind", int), ("bench_io", str)):
        inner = reply.get(key, {})
        if not all(isinstance(k, str) and isinstance(v, kind) and not isinstance(v, bool)
                   for k, v in inner.items()):
            raise RigInputError(path, f"the daemon's answer: {key} is not a table of "
                                      f"{kind.__name__}s")
    return reply


class StatusConsole:
    """The daemon's status line: on a terminal, one line rewritten about once a second; on
    anything else (systemd's journal), a line every 10 s."""

    def __init__(self, stream=None, interval_s=None):
        self.stream = stream or sys.stderr
        try:
            self.tty = self.stream.isatty()
        except (AttributeError, ValueError):
            self.tty = False
        self.interval_s = interval_s or (1.0 if self.tty else 10.0)
        self._next = None

    def due(self, now_s):
        if self._next is None:
            self._next = now_s + self.interval_s
            return False
        if now_s < self._next:
            return False
        self._next += self.interval_s * max(1, int((now_s - self._next) / self.interval_s) + 1)
        return True

    def show(self, text):
        try:
            if self.tty:
                self.stream.write("\r\x1b[K" + text)
            else:
                self.stream.write(text + "\n")
            self.stream.flush()
        except (OSError, ValueError):
            pass                          # a console that went away stops no run

    def end(self):
        if self.tty:
            try:
                self.stream.write("\n")
                self.stream.flush()
            except (OSError, ValueError):
                pass
