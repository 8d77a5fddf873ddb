"""A plan run from the station: `rig test ... --json-lines` as a child process of its own
(its own session: a browser, or the station's web server, that goes away stops nothing),
its events kept whole so that any page, reloaded or new, shows where it is, and the
operator's answers written to its machine channel.

The child is the same `rig test` an operator runs in a terminal: the same plan, steps,
record, report and results store; the station only drives its channel.
"""
import collections
import datetime
import json
import os
import re
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

from rig.bench.plan import now_utc
from rig.errors import one_line

CONSOLE_LINES = 200          # the child's console lines kept for the page
MAX_EVENT_BYTES = 1 << 20    # a line of the channel longer than this is not an event
FOLDER = re.compile(r"^[A-Za-z0-9][A-Za-z0-9._-]{0,120}$")


class TestRun:
    """One plan running (or run) on a bench. argv: the child's command line; folder: its
    run folder (which it makes). clock: monotonic seconds (the browser-lost rule's)."""

    def __init__(self, bench, argv, folder, user, dry_run, clock=time.monotonic, dut=""):
        self.bench = bench
        self.dut = dut
        self.folder = Path(folder)
        self.id = self.folder.name
        self.user = user
        self.dry_run = dry_run
        self.clock = clock
        self.events = []
        self.console = collections.deque(maxlen=CONSOLE_LINES)
        self.exit_status = None
        self.started = clock()
        self.unwatched_since = None
        self._lock = threading.Condition()        # the events', notified as each comes
        self._stdin_lock = threading.Lock()
        self.proc = subprocess.Popen(argv, stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                                     stderr=subprocess.PIPE, text=True, bufsize=1,
                                     start_new_session=True)
        self._threads = [threading.Thread(target=self._read_events, daemon=True,
                                          name="rig-station-events"),
                         threading.Thread(target=self._read_console, daemon=True,
                                          name="rig-station-console")]
        for t in self._threads:
            t.start()

    # -- the child's two outputs ------------------------------------------------------
    def _add(self, event):
        with self._lock:
            self.events.append(event)
            self._lock.notify_all()

    def wait_until(self, predicate, timeout_s):
        """predicate(events) once it is true of the events so far (each new event wakes the
        wait), or False after timeout_s."""
        with self._lock:
            return self._lock.wait_for(lambda: predicate(self.events), timeout_s)

    def _read_events(self):
        for line in self.proc.stdout:
            if len(line) > MAX_EVENT_BYTES:
                self.console.append("(a line of the machine channel too long to read)")
                continue
            try:
                event = json.loads(line, parse_constant=lambda c: None)
            except (ValueError, RecursionError):
                event = None
            if isinstance(event, dict) and isinstance(event.get("event"), str):
                self._add(event)
            else:
                self.console.append(one_line(line.rstrip("\n")))
        self.exit_status = self.proc.wait()
        self._add({"event": "exit", "status": self.exit_status, "t_utc": now_utc()})

    def _read_console(self):
        for line in self.proc.stderr:
            self.console.append(one_line(line.rstrip("\n")))

    # -- what a page shows -------------------------------------------------------------
    @property
    def active(self):
        return self.exit_status is None

    def open_prompt(self):
        """The prompt the plan waits on (its event), or None."""
        with self._lock:
            answered = {e.get("prompt") for e in self.events if e["event"] == "answer"}
            for e in reversed(self.events):
                if e["event"] == "prompt":
                    return None if e.get("prompt") in answered else e
        return None

    def snapshot(self, since=0):
        with self._lock:
            events = self.events[since:]
            n = len(self.events)
        return {"id": self.id, "bench": self.bench.name, "user": self.user,
                "dry_run": self.dry_run, "active": self.active, "exit_status": self.exit_status,
                "events": events, "next": n, "console": list(self.console)[-20:],
                "prompt": self.open_prompt()}

    # -- the operator's hand ----------------------------------------------------------
    def answer(self, prompt, answer, user):
        """The operator's answer to the open prompt; the reason it is refused, or None."""
        if answer not in ("done", "abort"):
            return "an answer is done or abort"
        open_ = self.open_prompt()
        if open_ is None or open_.get("prompt") != prompt:
            return "the plan is not waiting on that prompt (it was answered, or the run moved on)"
        self._add({"event": "station", "t_utc": now_utc(),
                   "text": f"{user} answered {answer} to {open_.get('step', '')!r}"})
        return self._write({"prompt": prompt, "answer": answer})

    def abort(self, why):
        """Abort the plan: its open prompt answered abort, else the child stopped as Ctrl+C
        stops it (the step's daemon puts the rig safe, the record says aborted). The reason
        it could not be, or None."""
        if not self.active:
            return "the run has ended"
        self._add({"event": "station", "t_utc": now_utc(), "text": f"abort: {why}"})
        open_ = self.open_prompt()
        if open_ is not None:
            return self._write({"prompt": open_["prompt"], "answer": "abort"})
        try:
            os.killpg(self.proc.pid, signal.SIGINT)
        except ProcessLookupError:
            return "the run has ended"
        return None

    def _write(self, answer):
        with self._stdin_lock:
            try:
                self.proc.stdin.write(json.dumps(answer) + "\n")
                self.proc.stdin.flush()
            except (OSError, ValueError):
                return "the run's channel is closed"
        return None

    def watched(self, n_pages, grace_s):
        """The browser-lost rule's clock: how long the run has had no page watching it
        (0 while one does)."""
        now = self.clock()
        if n_pages > 0 or not self.active:
            self.unwatched_since = None
            return 0.0
        if self.unwatched_since is None:
            self.unwatched_since = now
        return now - self.unwatched_since if now - self.unwatched_since >= grace_s else 0.0

    def wait(self, timeout_s=None):
        """The child's exit status once it has ended and its events are read."""
        self.proc.wait(timeout_s)
        for t in self._threads:
            t.join(timeout_s)
        return self.exit_status


def run_folder(runs_dir, dut):
    """A new run's folder name under runs_dir: UTC stamp and serial."""
    stamp = datetime.datetime.now(datetime.UTC).strftime("%Y%m%dT%H%M%S%fZ")
    safe = re.sub(r"[^A-Za-z0-9._-]+", "_", dut)[:40]
    return Path(runs_dir) / f"{stamp}-{safe}"


def test_argv(plan, dut, user, station, folder, sim, station_file=None, rework=None):
    """The child's command line: the rig of this interpreter, `rig test` on the machine
    channel."""
    argv = [sys.executable, "-m", "rig.cli", "test", str(plan), "--dut", dut, "--operator",
            user, "--station", station, "--json-lines", "--out", str(folder)]
    if sim:
        argv.append("--sim")
    if station_file is not None:
        argv += ["--station-file", str(station_file)]
    if rework:
        argv += ["--rework", rework]
    return argv

