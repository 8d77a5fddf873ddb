"""An operator's request (enable, disable, reset, status) and who made it: its JSON-RPC or
one-word form parsed, its time to live, the peer's credentials and whether they may
command, and the daemon's queue that the loop serves between two cycles
(rig.bench.operator tells the whole story).
"""
import collections
import grp
import json
import math
import os
import pwd
import socket
import struct
import threading
import time

MAX_REQUEST_BYTES = 512          # a JSON-RPC call of a word, an id and its ttl fits


WORDS = ("enable", "disable", "reset", "status")
# A request the loop has not served this long after it came is never executed: a loop that
# stalls (a VM's pause, a dying process) catches up with nothing stale. 2 s is long beside
# a cycle (1 ms) and short beside an operator's patience; a client may ask for less.
DEFAULT_TTL_S = 2.0
TTL_RANGE_S = (0.05, 10.0)
COMMANDING = ("enable", "reset")  # what [operator] group restricts


CLIENT_MARGIN_S = 1.5            # rig ctl waits ttl + this: it hears "not executed"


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
        # what a status reply says beside the loop's own (the daemon's log file and its
        # calibration in force): a dict the daemon sets once it has them
        self.status_extra = None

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
            if request.word == "status" and self.status_extra is not None:
                reply.update(self.status_extra)
            request.answer({**reply, "id": request.id, "by": request.by})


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


# who a client acts for (params.for: the station's web user at its station), named in the
# request's event beside the socket's peer; printable, short
FOR_MAX_CHARS = 120


def parse_request(line):
    """(word, id, ttl_s, until_s, for_) of a request line: a JSON-RPC 2.0 call {"jsonrpc":
    "2.0", "method": WORD, "id": ID, "params": {"ttl_s": S, "until_monotonic_s": T,
    "for": WHO}} or one plain word (no id, the default ttl, for nobody else). ValueError
    says what is wrong."""
    try:
        text = line.decode("ascii").strip()
    except UnicodeDecodeError:
        raise ValueError(f"a request is one line of ASCII, at most {MAX_REQUEST_BYTES} "
                         f"bytes") from None
    if not text.startswith("{"):
        if not text or not text.isprintable() or " " in text:
            raise ValueError(f"a request is one word or one JSON-RPC call, one line of "
                             f"ASCII, at most {MAX_REQUEST_BYTES} bytes")
        return text, None, DEFAULT_TTL_S, None, None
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
    for_ = params.get("for")
    if for_ is not None and (not isinstance(for_, str) or not 1 <= len(for_) <= FOR_MAX_CHARS
                             or not for_.isprintable()):
        raise ValueError(f"params.for is who the client acts for: 1 to {FOR_MAX_CHARS} "
                         f"printable characters")
    return call["method"], request_id, float(ttl_s), until_s, for_
