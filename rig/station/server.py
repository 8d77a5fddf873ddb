"""`rig station`: the station's web server in its own process, its benches watched, its
plans run as children, and the rule for a plan that no browser watches.

It talks to each daemon through its control socket, as `rig ctl` does; it never runs in the
loop's process, and a plan it starts is `rig test` in a process (and session) of its own.
"""
import errno
import logging
import socket
import sys
import threading
import time

from rig.config.station import LOOPBACK_HOSTS
from rig.errors import RigInputError, one_line
from rig.station.app import LOG, StationState, make_app
from rig.station.runs import TestRun, run_folder, test_argv
from rig.station.users import Users
from rig.station.watch import BenchWatch

TICK_S = 1.0


def check_bind(config, host, source):
    """The address to serve on: the loopback, unless the station file allows more."""
    if host not in LOOPBACK_HOSTS and not config.web.allow_remote:
        raise RigInputError(source, f"{host}: the station serves this machine only (127.0.0.1) "
                                    f"unless its file says web.allow_remote = true")
    return host


class StationServer:
    """The station of a validated station file: its watches, runs and application. clock:
    monotonic seconds (sessions, the login's rate limit, the browser-lost rule)."""

    def __init__(self, config, clock=time.monotonic, request=None):
        from rig.bench.plan import default_station
        if config.path is None:
            raise RigInputError("--station-file", "rig station needs a station file (its "
                                                  "benches, users and runs)")
        if not config.benches:
            raise RigInputError(config.path, "benches: the station serves no bench")
        if config.users_path is None and not config.web.proxy_user_header:
            raise RigInputError(config.path, "web.users: the station needs its users file "
                                             "(or the lab's proxy: web.proxy_user_header)")
        self.config = config
        name = config.name or default_station()
        kw = {} if request is None else {"request": request}
        watches = {b.name: BenchWatch(b, name, **kw) for b in config.benches}
        users = Users(config.users_path, clock)
        self.st = StationState(config, users, watches, name, clock, start_run=self.start_run)
        self.app = make_app(self.st)
        self.stop = threading.Event()
        self._lock = threading.Lock()
        self._threads = []

    # -- runs --------------------------------------------------------------------------
    def start_run(self, bench, plan, dut, user, dry_run, rework):
        """Start a plan of the bench's for a unit; the TestRun, or RigInputError why not."""
        watch = self.st.watches.get(bench) if isinstance(bench, str) else None
        if watch is None:
            raise RigInputError("bench", "no such bench at this station")
        b = watch.bench
        paths = dict(b.plans)
        if not isinstance(plan, str) or plan not in paths:
            raise RigInputError("plan", "not a plan of this bench (the station file's "
                                        "benches.plans)")
        # the serial as rig test takes it (a folder's name), refused here before anything runs
        from rig.bench.plan import check_identity
        try:
            check_identity(dut, user, self.st.name)
        except RigInputError as exc:
            raise RigInputError("serial", exc.problem) from None
        if rework is not None:
            from rig.errors import check_text
            check_text(rework, "rework", 500, "why the unit came back: 1 to 500 printable "
                                              "characters")
        sim = b.sim or dry_run
        with self._lock:
            old = self.st.runs.get(bench)
            if old is not None and old.active:
                raise RigInputError("bench", f"a plan is running on {bench}: unit {old.dut}, "
                                             f"started by {old.user}")
            if not sim and watch.daemon_answers():
                raise RigInputError("bench", f"the bench's daemon (rig run) answers on "
                                             f"{watch.socket}: a plan runs the bench itself; "
                                             f"stop the daemon first (two masters on one bus "
                                             f"would fight)")
            runs_dir = self.config.runs_path
            runs_dir.mkdir(parents=True, exist_ok=True)
            folder = run_folder(runs_dir, dut)
            argv = test_argv(paths[plan], dut, user, self.st.name, folder, sim,
                             self.config.path, rework)
            run = TestRun(b, argv, folder, user, dry_run, self.st.clock, dut=dut)
            self.st.runs[bench] = run
            if not sim:
                watch.socket_dir = folder          # the step's daemon answers there
        LOG.info("rig station: %s started %s on %s for unit %s%s (run %s)", user, plan, bench,
                 dut, " on the simulated plant" if sim else "", run.id)
        return run

    def tick(self):
        """Once a second: the browser-lost rule, and a bench given back to its daemon once
        the plan on it has ended."""
        web = self.config.web
        for name, run in list(self.st.runs.items()):
            if not run.active:
                self.st.watches[name].socket_dir = None
                continue
            if web.on_browser_lost == "abort":
                unwatched = run.watched(self.st.pages, web.browser_grace_s)
                if unwatched:
                    LOG.info("rig station: run %s: no browser has watched it for %.0f s: "
                             "aborted (web.on_browser_lost = abort)", run.id, unwatched)
                    run.abort(f"no browser watched it for {unwatched:.0f} s "
                              f"(web.on_browser_lost = abort)")
                    run.unwatched_since = None

    def _ticker(self):
        while not self.stop.wait(TICK_S):
            try:
                self.tick()
            except Exception as exc:  # noqa: BLE001 (the station goes on; the line says why)
                LOG.info("rig station: tick: %s", one_line(f"{type(exc).__name__}: {exc}"))

    def start(self):
        for w in self.st.watches.values():
            self._threads.append(threading.Thread(target=w.run, args=(self.stop,),
                                                  daemon=True, name=f"rig-watch-{w.bench.name}"))
        self._threads.append(threading.Thread(target=self._ticker, daemon=True,
                                              name="rig-station-tick"))
        for t in self._threads:
            t.start()

    def close(self):
        self.stop.set()
        for t in self._threads:
            t.join(timeout=2.0)

    # -- serving -----------------------------------------------------------------------
    def serve(self, host, port, source="--host", port_source="--port"):
        """Serve until SIGINT/SIGTERM; prints the address it listens on."""
        import uvicorn
        check_bind(self.config, host, source)
        family = socket.AF_INET6 if ":" in host else socket.AF_INET
        sock = socket.socket(family, socket.SOCK_STREAM)
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            sock.bind((host, port))
        except OSError as exc:
            raise RigInputError(port_source if exc.errno == errno.EADDRINUSE else source,
                                f"{host}:{port}: cannot listen ({exc.strerror})") from None
        sock.listen(64)
        bound = sock.getsockname()[1]
        shown = f"[{host}]" if ":" in host else host
        if host not in LOOPBACK_HOSTS:
            print(one_line(f"rig station: serving beyond this machine on {shown}:{bound} "
                           f"(web.allow_remote = true in {self.config.path}): anyone who "
                           f"reaches it may try to log in; put it behind the lab's TLS "
                           f"proxy"), file=sys.stderr, flush=True)
        self.start()
        print(f"rig station: {self.st.name}: http://{shown}:{bound}/ "
              f"({len(self.st.watches)} bench{'es' if len(self.st.watches) != 1 else ''}; "
              f"runs in {self.config.runs_path})", flush=True)
        config = uvicorn.Config(self.app, log_level="warning", access_log=False,
                                lifespan="off", ws_ping_interval=10.0, ws_ping_timeout=10.0,
                                server_header=False)
        try:
            uvicorn.Server(config).run(sockets=[sock])
        finally:
            self.close()
            sock.close()


def log_to_stderr():
    """The station's own lines (logins, requests, runs; never a password or a token) on
    stderr, one a line."""
    if not LOG.handlers:
        h = logging.StreamHandler(sys.stderr)
        h.setFormatter(logging.Formatter("%(message)s"))
        LOG.addHandler(h)
        LOG.setLevel(logging.INFO)
        LOG.propagate = False
