"""The daemon's end of the control channel: the Unix socket `rig.sock` in the run's log
folder, its folder's and its own permissions, and the pool of workers that read one
request a connection and queue it (rig.bench.operator tells the whole story).
"""
import collections
import os
import queue
import socket
import stat
import threading
import time
from pathlib import Path

from rig.bench.requests import (
    CLIENT_MARGIN_S,
    COMMANDING,
    MAX_REQUEST_BYTES,
    Peer,
    may_command,
    not_executed_reply,
    parse_request,
)
from rig.errors import RigInputError
from rig.loop.realtime import release_helper_thread
from rig.strict_json import dumps as strict_dumps

SOCKET_NAME = "rig.sock"
SOCKET_MODE = 0o660
READ_TIMEOUT_S = 1.0             # a client has this long to send its line, whole
MAX_CLIENTS = 8                  # connections served at once; more are told so, at once
PER_PEER = 6                     # of one user's: the last two are always another user's
WORKER_STACK_BYTES = 256 * 1024  # a worker's stack (a request's work is shallow)
# a Unix socket's path (sockaddr_un.sun_path) holds 108 bytes with its terminating NUL
SOCKET_PATH_MAX = 107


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
            word, request_id, ttl_s, until_s, for_ = parse_request(line)
        except (OSError, ValueError) as exc:
            return {"ok": False, "by": str(peer), "error": str(exc) or type(exc).__name__}
        # a station's request names its web user beside the station's own process: the
        # peer is who may command (its credentials), `for` whom it did (the event says both)
        by = str(peer) if for_ is None else f"{peer} for {for_}"
        if until_s is not None:
            # the client's own deadline, on the machine's monotonic clock (a Unix socket's
            # two ends share it): a request read after its client gave up (a daemon that
            # was stopped, swapped out, starved) is never served
            left = until_s - time.monotonic()
            if left <= 0:
                self.requests.notice(f"{word} by {by}: not executed (read {-left:.3g} s "
                                     f"after its client's time to live ran out)")
                return {"ok": False, "request": word, "id": request_id, "by": by,
                        "not_executed": True,
                        "error": "not executed: its time to live had run out before the "
                                 "daemon read it"}
            ttl_s = min(ttl_s, left)
        if word in COMMANDING and not may_command(peer, self.group):
            why = (f"{peer.user} may not {word} the rig (not root, the daemon's user or in "
                   f"group {self.group})")
            self.requests.notice(f"{word} by {by}: refused: {why}")
            return {"ok": False, "request": word, "id": request_id, "by": by,
                    "refused": why}
        request = self.requests.submit(word, by, request_id, ttl_s)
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
