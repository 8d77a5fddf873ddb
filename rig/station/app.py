"""The station's web application (Starlette): the login, the bench, test and history pages,
the JSON actions behind their buttons and the WebSocket that keeps every page live.

Every page and action needs a session: a random token in an HttpOnly, SameSite=Strict
cookie, kept on the server (a logout or a restart ends it), opened by a login (the users
file) or, where the station file trusts the lab's proxy, by its user header. Every request
that changes something is a POST of JSON with the session's CSRF token in X-CSRF-Token and,
where the browser sends one, an Origin of this very server; the WebSocket checks the Origin
too. Pages carry a Content-Security-Policy of their own origin only: the bench PC may be
offline, and nothing is fetched from elsewhere.
"""
import asyncio
import hmac
import json
import logging
import math
import secrets
import time
from dataclasses import dataclass, field
from pathlib import Path

from starlette.applications import Starlette
from starlette.concurrency import run_in_threadpool
from starlette.responses import FileResponse, JSONResponse, RedirectResponse, Response
from starlette.routing import Mount, Route, WebSocketRoute
from starlette.staticfiles import StaticFiles
from starlette.websockets import WebSocket, WebSocketDisconnect

from rig.bench.plan import now_utc
from rig.errors import RigInputError, one_line
from rig.results.store import jsonable
from rig.station.users import may
from rig.strict_json import clean, dumps

STATIC = Path(__file__).with_name("static")       # scripts, styles, the vendored chart
PAGES = Path(__file__).with_name("pages")         # the pages: served only with a session
COOKIE = "rig_station"
PUSH_PERIOD_S = 0.25             # a page's refresh: 4 Hz, above the daemon's 5 Hz poll's half
MAX_BODY = 16 * 1024             # a JSON action is a few hundred bytes
MAX_SESSIONS = 1000              # past these, the expired sessions are forgotten
LOG = logging.getLogger("rig.station")
CSP = ("default-src 'self'; script-src 'self'; style-src 'self'; img-src 'self' data:; "
       "connect-src 'self'; frame-ancestors 'none'; base-uri 'none'; form-action 'self'")
# the report is the run's own self-contained page (its styles and figures inline): it runs
# no script, and is framed by nothing
REPORT_CSP = ("default-src 'none'; style-src 'unsafe-inline'; img-src data:; "
              "frame-ancestors 'none'; sandbox")


@dataclass
class Session:
    user: str
    csrf: str
    expires_s: float
    via: str                     # "password" or "proxy"


@dataclass
class StationState:
    """What the application serves: the station's file (rig.config.station.Station), its
    users (rig.station.users.Users), a BenchWatch per bench, and the runs."""
    config: object
    users: object
    watches: dict
    name: str
    clock: object = time.monotonic
    runs: dict = field(default_factory=dict)       # bench name: its last TestRun
    sessions: dict = field(default_factory=dict)
    pages: int = 0                                 # WebSockets open now
    start_run: object = None                       # (bench, plan, dut, user, dry_run, rework)


def _headers(csp=CSP):
    return {"Content-Security-Policy": csp, "X-Content-Type-Options": "nosniff",
            "Referrer-Policy": "no-referrer", "Cache-Control": "no-store",
            "X-Frame-Options": "DENY"}


def _json(data, status=200):
    return JSONResponse(data, status_code=status, headers=_headers())


def _refuse(status, why):
    return _json({"ok": False, "error": why}, status)


def make_app(st):
    """The Starlette application of a StationState."""
    web = st.config.web

    def session_of(conn):
        token = conn.cookies.get(COOKIE)
        s = st.sessions.get(token) if token else None
        now = st.clock()
        if s is not None and (s.expires_s < now or st.users.role(s.user) is None):
            st.sessions.pop(token, None)           # expired, or the user was removed
            s = None
        if web.proxy_user_header and conn.client is not None \
                and conn.client.host in web.trusted_proxies:
            # behind the lab's proxy its header says who the user is, every request: a
            # session of another name (the proxy's user changed) is ended
            name = conn.headers.get(web.proxy_user_header)
            if s is not None and s.user == name:
                return s
            st.sessions.pop(token, None)
            if name and st.users.role(name) is not None:
                conn.state.new_token, s = _open_session(name, "proxy")
                return s
            return None
        return s

    def _open_session(user, via):
        now = st.clock()
        if len(st.sessions) >= MAX_SESSIONS:        # the expired ones go before a new one
            for t in [t for t, x in st.sessions.items() if x.expires_s < now]:
                del st.sessions[t]
        token = secrets.token_urlsafe(32)
        s = Session(user, secrets.token_urlsafe(32), now + 3600.0 * web.session_hours, via)
        st.sessions[token] = s
        return token, s

    def _with_cookie(resp, conn):
        token = getattr(conn.state, "new_token", None)
        if token:
            resp.set_cookie(COOKIE, token, httponly=True, samesite="strict", path="/",
                            max_age=int(3600 * web.session_hours))
        return resp

    def same_origin(conn):
        origin = conn.headers.get("origin")
        if origin is None:
            return True                        # a same-origin GET or a non-browser client
        host = conn.headers.get("host", "")
        return origin in (f"http://{host}", f"https://{host}")

    async def json_body(request):
        if request.headers.get("content-type", "").split(";")[0].strip() != \
                "application/json":
            raise _Refused(415, "a JSON body (Content-Type: application/json)")
        body = await request.body()
        if len(body) > MAX_BODY:
            raise _Refused(413, f"a body of at most {MAX_BODY} bytes")
        try:
            data = json.loads(body, parse_constant=lambda c: math.nan)
        except (ValueError, RecursionError):
            raise _Refused(400, "the body is not JSON") from None
        if not isinstance(data, dict):
            raise _Refused(400, "the body is a JSON object")
        return data

    def page(name):
        async def endpoint(request):
            s = session_of(request)
            if s is None:
                return RedirectResponse("/login", status_code=303, headers=_headers())
            return _with_cookie(FileResponse(PAGES / f"{name}.html", headers=_headers()),
                                request)
        return endpoint

    def action(right=None, needs_body=True):
        """An endpoint that needs a session, the CSRF token and, for `right`, the role."""
        def wrap(fn):
            async def endpoint(request):
                s = session_of(request)
                if s is None:
                    return _refuse(401, "log in first")
                if request.method == "POST":
                    token = request.headers.get("x-csrf-token", "")
                    if not hmac.compare_digest(token.encode(), s.csrf.encode()) \
                            or not same_origin(request):
                        LOG.info("rig station: %s: a request without this session's CSRF "
                                    "token or from another origin refused (%s)", s.user,
                                    request.url.path)
                        return _refuse(403, "refused: no valid CSRF token for this session")
                role = st.users.role(s.user)
                if right is not None and not may(role, right):
                    LOG.info("rig station: %s (%s) may not %s", s.user, role, right)
                    return _refuse(403, f"{s.user} is a {role}: may not {right}")
                try:
                    body = await json_body(request) if request.method == "POST" \
                        and needs_body else {}
                    return _with_cookie(await fn(request, s, role, body), request)
                except _Refused as r:
                    return _refuse(r.status, r.why)
                except RigInputError as exc:
                    return _refuse(400, one_line(str(exc)))
            return endpoint
        return wrap

    # -- the login -----------------------------------------------------------------------
    async def login_page(request):
        return FileResponse(PAGES / "login.html", headers=_headers())

    async def login(request):
        if not same_origin(request):
            return _refuse(403, "refused: a login from another origin")
        try:
            body = await json_body(request)
        except _Refused as r:
            return _refuse(r.status, r.why)
        name, password = body.get("user"), body.get("password")
        if not isinstance(name, str) or not isinstance(password, str) or len(name) > 64 \
                or len(password) > 1024:
            return _refuse(400, "a user and a password")
        address = request.client.host if request.client else "?"
        role, why, left = await run_in_threadpool(st.users.login, name, password, address)
        if why == "locked":
            LOG.info("rig station: login of %r from %s refused: too many wrong passwords "
                        "(%.0f s left)", one_line(name), address, left)
            return JSONResponse({"ok": False, "error": f"too many wrong passwords: try again "
                                 f"in {math.ceil(left)} s"}, status_code=429,
                                headers={**_headers(), "Retry-After": str(math.ceil(left))})
        if role is None:
            LOG.info("rig station: login of %r from %s refused: wrong user or password",
                        one_line(name), address)
            return _refuse(401, "wrong user or password")
        request.state.new_token, _ = _open_session(name, "password")
        LOG.info("rig station: %s (%s) logged in from %s", name, role, address)
        return _with_cookie(_json({"ok": True, "user": name, "role": role}), request)

    @action()
    async def logout(request, s, role, body):
        st.sessions.pop(request.cookies.get(COOKIE), None)
        resp = _json({"ok": True})
        resp.delete_cookie(COOKIE, path="/")
        return resp

    @action()
    async def me(request, s, role, body):
        return _json({"user": s.user, "role": role, "csrf": s.csrf, "station": st.name,
                      "via": s.via,
                      "rights": [r for r in ("disable", "enable", "reset", "run", "dry_run")
                                 if may(role, r)],
                      "benches": [{"name": b.bench.name, "sim": b.bench.sim,
                                   "plans": [spec for spec, _ in b.bench.plans]}
                                  for b in st.watches.values()]})

    # -- the bench ---------------------------------------------------------------------
    @action(needs_body=False)
    async def bench_request(request, s, role, body):
        word = request.path_params["word"]
        if word not in ("enable", "disable", "reset"):
            return _refuse(404, "no such request: enable, disable or reset")
        if not may(role, word):
            LOG.info("rig station: %s (%s) may not %s", s.user, role, word)
            return _refuse(403, f"{s.user} is a {role}: may not {word}")
        watch = st.watches.get(request.path_params["bench"])
        if watch is None:
            return _refuse(404, "no such bench at this station")
        reply = await run_in_threadpool(watch.send, word, s.user)
        LOG.info("rig station: %s %s %s: %s", s.user, word, watch.bench.name,
                    "done" if reply.get("ok") else one_line(reply.get("refused")
                                                            or reply.get("error", "")))
        return _json(reply)

    # -- the test ----------------------------------------------------------------------
    @action("run")
    async def test_start(request, s, role, body):
        bench, plan, dut = body.get("bench"), body.get("plan"), body.get("dut")
        dry = body.get("dry_run", False) is True
        if dry and not may(role, "dry_run"):
            return _refuse(403, f"{s.user} is a {role}: may not dry_run")
        rework = body.get("rework") or None
        if rework is not None and not isinstance(rework, str):
            return _refuse(400, "rework: a note")
        run = await run_in_threadpool(st.start_run, bench, plan, dut, s.user, dry, rework)
        return _json({"ok": True, "run": run.id})

    def _run_of(body):
        run = st.runs.get(body.get("bench"))
        if run is None:
            raise _Refused(404, "no run on that bench")
        return run

    @action("run")
    async def test_answer(request, s, role, body):
        run = _run_of(body)
        prompt, answer = body.get("prompt"), body.get("answer")
        if isinstance(prompt, bool) or not isinstance(prompt, int):
            return _refuse(400, "prompt: the prompt's number")
        why = run.answer(prompt, answer, s.user)
        LOG.info("rig station: %s answered %s to prompt %s of run %s%s", s.user, answer,
                    prompt, run.id, f": refused ({why})" if why else "")
        return _refuse(409, why) if why else _json({"ok": True})

    @action("run")
    async def test_abort(request, s, role, body):
        run = _run_of(body)
        why = run.abort(f"{s.user} pressed Abort")
        LOG.info("rig station: %s aborted run %s%s", s.user, run.id,
                    f": refused ({why})" if why else "")
        return _refuse(409, why) if why else _json({"ok": True})

    # -- history -----------------------------------------------------------------------
    def store():
        from rig.config.station import results_url
        from rig.results.store import ResultsStore
        url, source = results_url(st.config)
        return ResultsStore.open(url, source, create=False)

    @action()
    async def history(request, s, role, body):
        from rig.results.store import Filters
        q = request.query_params
        dut = q.get("dut") or None
        station = q.get("station") or None
        f = Filters(dut=dut, station=station)

        def read():
            from rig.results.stats import yields
            from rig.results.store import StoreUnavailable
            try:
                with store() as db:
                    rows = db.runs(f, limit=200)
                    ys = yields(db.yield_rows(Filters()), station=station)
                    names = db.measurement_names()
            except (StoreUnavailable, RigInputError) as exc:
                return {"runs": [], "yield": [], "measures": [], "error": one_line(str(exc))}
            here = st.config.runs_path
            for r in rows:
                # a report is served from this station's runs folder only
                folder = Path(r.pop("folder"))
                r["folder_name"] = folder.name if folder.parent == here else None
            return {"runs": rows, "yield": ys[-30:], "measures": names}
        return _json(clean(jsonable(await run_in_threadpool(read))))

    @action()
    async def trend(request, s, role, body):
        measure = request.query_params.get("measure", "")

        def read():
            from rig.results.stats import trend as trend_of
            from rig.results.store import Filters, StoreUnavailable
            try:
                with store() as db:
                    rows = db.trend_rows(measure, Filters())
            except (StoreUnavailable, RigInputError) as exc:
                return {"error": one_line(str(exc))}
            rows = [r for r in rows if r["value"] is not None]
            if not rows:
                return {"error": f"no judged value of {measure!r}"}
            tr = trend_of(rows)
            return dict(tr, measure=measure, unit=next((r["unit"] for r in rows if r["unit"]),
                                                       None))
        return _json(clean(jsonable(await run_in_threadpool(read))))

    async def report(request):
        if session_of(request) is None:
            return RedirectResponse("/login", status_code=303, headers=_headers())
        from rig.station.runs import FOLDER
        name, file = request.path_params["folder"], request.path_params["file"]
        if not FOLDER.match(name) or file not in ("report.html", "record.json", "junit.xml"):
            return _refuse(404, "no such file")
        path = st.config.runs_path / name / file
        if not path.is_file():
            return _refuse(404, "no such run at this station")
        return FileResponse(path, headers=_headers(REPORT_CSP))

    # -- live --------------------------------------------------------------------------
    def state(seen):
        """Every bench and run, each from where a page's `seen` says it is: {bench:
        last point's time} and {("run", bench): (run id, events it has)}."""
        runs = {}
        for name, run in list(st.runs.items()):
            rid, n = seen.get(("run", name), (None, 0))
            runs[name] = run.snapshot(n if rid == run.id else 0)
        return {"benches": {n: w.snapshot(seen.get(n)) for n, w in st.watches.items()},
                "runs": runs, "utc": now_utc()}

    @action()
    async def state_now(request, s, role, body):
        return _json(clean(jsonable(state({}))))

    async def live(ws: WebSocket):
        s = session_of(ws)
        if s is None or not same_origin(ws):
            await ws.close(code=1008)
            return
        await ws.accept()
        st.pages += 1
        seen: dict = {}
        try:
            while True:
                snap = state(seen)
                for n, b in snap["benches"].items():
                    if b["points"]:
                        seen[n] = b["points"][-1][0]
                for n, r in snap["runs"].items():
                    seen[("run", n)] = (r["id"], r["next"])
                await ws.send_text(dumps(jsonable(snap)))
                await asyncio.sleep(PUSH_PERIOD_S)
                if session_of(ws) is None:             # logged out, or the user removed
                    await ws.close(code=1008)
                    return
        except (WebSocketDisconnect, RuntimeError, OSError):
            pass
        finally:
            st.pages -= 1

    async def favicon(request):
        return Response(status_code=204, headers=_headers())

    async def root(request):
        return RedirectResponse("/bench" if session_of(request) else "/login", status_code=303,
                                headers=_headers())

    routes = [
        Route("/", root),
        Route("/favicon.ico", favicon),
        Route("/login", login_page),
        Route("/bench", page("bench")),
        Route("/test", page("test")),
        Route("/history", page("history")),
        Route("/api/login", login, methods=["POST"]),
        Route("/api/logout", logout, methods=["POST"]),
        Route("/api/me", me),
        Route("/api/state", state_now),
        Route("/api/benches/{bench}/{word}", bench_request, methods=["POST"]),
        Route("/api/test/start", test_start, methods=["POST"]),
        Route("/api/test/answer", test_answer, methods=["POST"]),
        Route("/api/test/abort", test_abort, methods=["POST"]),
        Route("/api/history", history),
        Route("/api/trend", trend),
        Route("/runs/{folder}/{file}", report),
        WebSocketRoute("/live", live),
        Mount("/static", StaticFiles(directory=STATIC), name="static"),
    ]
    return Starlette(routes=routes)


class _Refused(Exception):
    def __init__(self, status, why):
        super().__init__(why)
        self.status, self.why = status, why
