"""The operator's side of the bench: requests (enable, disable, reset, status), the control
channel that carries them to a running daemon, and the daemon's status line.

States as an operator knows them (rig.safety.Supervisor): init -> armed (every sensor frame
seen and plausible; commands still safe) -> running only when an operator asks (`rig ctl
enable`, or `rig run --enable` where `[operator] auto_enable` allows it, once at start);
safe on any fault, latched; `reset` only when the cause has cleared, back to init and so
to armed, never straight to running.

The control channel is a Unix stream socket `rig.sock` in the run's log folder, mode 0660
(the daemon's user and group). One request per connection, one word, one line back (strict
JSON). The socket's thread only parses and queues; the loop's thread answers each request
between two cycles (`OperatorRequests.serve`), so that no request touches the loop's state
while a cycle runs. `rig ctl` refuses a socket whose mode is not 0660.
"""
import collections
import os
import socket
import stat
import sys
import threading
from pathlib import Path

from rig.errors import RigInputError
from rig.realtime import release_helper_thread
from rig.strict_json import dumps as strict_dumps

WORDS = ("enable", "disable", "reset", "status")
SOCKET_NAME = "rig.sock"
SOCKET_MODE = 0o660
MAX_REQUEST_BYTES = 64
REPLY_TIMEOUT_S = 5.0


class Request:
    """One operator request and, once the loop has answered it, its reply (a dict)."""
    __slots__ = ("word", "reply", "_done")

    def __init__(self, word):
        self.word = word
        self.reply = None
        self._done = threading.Event()

    def answer(self, reply):
        self.reply = reply
        self._done.set()

    def wait(self, timeout_s):
        return self._done.wait(timeout_s)


class OperatorRequests:
    """The queue between whoever asks (the socket's thread, a test, a signal's flag) and the
    loop's thread, which serves it between cycles."""

    def __init__(self):
        self._queue = collections.deque()

    def submit(self, word):
        """Queue a request (one of WORDS); returns it, to wait for its reply."""
        request = Request(word)
        if word not in WORDS:
            request.answer({"ok": False, "request": word, "error": f"unknown request; "
                            f"one of {', '.join(WORDS)}"})
        else:
            self._queue.append(request)
        return request

    @property
    def pending(self):
        return bool(self._queue)

    def serve(self, loop, now_s):
        """Answer every queued request with the loop (ControlLoop.operator_request)."""
        queue = self._queue
        while queue:
            request = queue.popleft()
            request.answer(loop.operator_request(request.word, now_s))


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


class ControlServer:
    """The control socket of a running daemon: accepts connections in a thread of its own,
    reads one word, queues it, and writes back the loop's answer as one JSON line."""

    def __init__(self, folder, requests):
        self.path = Path(folder) / SOCKET_NAME
        self.requests = requests
        check_socket_folder(folder, self.path)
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
        self._sock.listen(4)
        self._sock.settimeout(0.2)
        self._closed = False
        self._thread = threading.Thread(target=self._serve, name="rig-control", daemon=True)
        self._thread.start()

    def _serve(self):
        release_helper_thread()       # not at the loop's priority, nor on its CPU
        while not self._closed:
            try:
                conn, _ = self._sock.accept()
            except socket.timeout:
                continue
            except OSError:
                return
            with conn:
                conn.settimeout(1.0)
                try:
                    data = _read_line(conn)
                    word = data.decode("ascii").strip()
                except (OSError, UnicodeDecodeError, ValueError):
                    word = None
                if word is None:
                    reply = {"ok": False, "error": "one word of ASCII, one line, at most "
                                                   f"{MAX_REQUEST_BYTES} bytes"}
                else:
                    request = self.requests.submit(word)
                    if not request.wait(REPLY_TIMEOUT_S):
                        reply = {"ok": False, "request": word,
                                 "error": "the loop did not answer (stalled or stopping)"}
                    else:
                        reply = request.reply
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


def _read_line(conn):
    data = b""
    while b"\n" not in data:
        chunk = conn.recv(MAX_REQUEST_BYTES + 1)
        if not chunk:
            break
        data += chunk
        if len(data) > MAX_REQUEST_BYTES:
            raise ValueError("request too long")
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


def check_socket(path):
    """The control socket at path, refused in one line when it is missing, not a socket, or
    of another mode than 0660 (a socket anyone may write to could enable the rig)."""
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
    return path


def send_request(path, word, timeout_s=REPLY_TIMEOUT_S + 1.0):
    """Send one word to the daemon at the socket path; returns its reply (a dict)."""
    import json
    if word not in WORDS:
        raise RigInputError("rig ctl", f"{word!r}: not a request; one of {', '.join(WORDS)}")
    path = check_socket(path)
    s = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    s.settimeout(timeout_s)
    try:
        try:
            s.connect(str(path))
        except OSError as exc:
            raise RigInputError(path, f"no daemon answers ({exc.strerror or exc})") from None
        s.sendall(word.encode() + b"\n")
        data = b""
        while not data.endswith(b"\n"):
            chunk = s.recv(4096)
            if not chunk:
                break
            data += chunk
            if len(data) > MAX_REPLY_BYTES:
                raise RigInputError(path, f"the daemon's answer is longer than "
                                          f"{MAX_REPLY_BYTES} bytes: not read")
    except socket.timeout:
        raise RigInputError(path, "the daemon did not answer in time") from None
    finally:
        s.close()
    return parse_reply(data, path)


# what a reply may hold: the loop's answer (rig.loop.ControlLoop.operator_request) or the
# server's refusal; anything else from the socket is not the daemon's
MAX_REPLY_BYTES = 65536
REPLY_FIELDS = {"ok": bool, "request": str, "state": str, "t_s": (int, float),
                "faults": int, "overruns": int, "refused": str, "safe_reason": str,
                "error": str}


def parse_reply(data, path):
    """The daemon's reply (one JSON object of REPLY_FIELDS), checked as any input: strict
    JSON (no NaN), an object, each known field of its type (a bool is not a count), the
    texts printable once the client prints them (rig.errors.one_line)."""
    import json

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
        if not isinstance(value, kind) or (kind is not bool and isinstance(value, bool)):
            raise RigInputError(path, f"the daemon's answer: {key} is not "
                                      f"{getattr(kind, '__name__', 'a number')}")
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
