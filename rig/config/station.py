"""A test station's file: who the station is, where its results go and, for `rig station`
(the operator's station in a browser), the benches it serves and who may do what.

    [station]
    name = "hil-3"                      # the station in every record (default: host name)

    [results]
    url = "postgresql://rig@results.lab/ehps"   # or sqlite:///PATH, or a path
    # (a relative SQLite path is relative to this file's folder)

    [web]                               # rig station
    host = "127.0.0.1"                  # anything but the loopback needs allow_remote
    port = 8410
    allow_remote = false
    users = "users.toml"                # rig station user add; relative to this file
    runs = "runs"                       # the test runs' folders; relative to this file
    on_browser_lost = "continue"        # or "abort": a plan no browser watches
    browser_grace_s = 30.0
    proxy_user_header = "X-Remote-User" # optional: the lab's proxy logs users in
    trusted_proxies = ["127.0.0.1"]     # ... and only a request from these may say so

    [[benches]]
    name = "cc-1"
    control_dir = "/var/log/rig"        # the daemon's log folder: its rig.sock
    plans = ["ARTICLE/PLAN", "plans/incoming.toml"]   # or paths (relative to this file)
    sim = false                         # true: plans run on the simulated plant

Found as --station-file FILE, else $RIG_STATION_FILE; without either the station is the host
and its results go to the user's own SQLite store (rig.results.store.default_url).
"""
import ipaddress
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

from pydantic import Field

from rig.config.schema import Strict
from rig.errors import RigInputError, check_text

STATION_ENV = "RIG_STATION_FILE"


class StationSection(Strict):
    name: str | None = Field(None, min_length=1, max_length=64)    # None: the host's


class ResultsSection(Strict):
    # checked by rig.results.store.parse_url, which never echoes it (it may hold a password)
    url: str


class WebSection(Strict):
    host: str = Field("127.0.0.1", min_length=1, max_length=255)
    port: int = Field(8410, ge=0, le=65535)       # 0: any free port (printed at start)
    allow_remote: bool = False
    users: str | None = Field(None, min_length=1, max_length=4096)
    runs: str = Field("runs", min_length=1, max_length=4096)
    on_browser_lost: Literal["continue", "abort"] = "continue"
    # how long a plan runs with no browser watching before on_browser_lost = "abort" aborts
    # it: a page reload or a short network gap costs seconds, not this
    browser_grace_s: float = Field(30.0, ge=1.0, le=3600.0)
    session_hours: float = Field(8.0, gt=0.0, le=24.0 * 7)    # a shift, by default
    proxy_user_header: str | None = Field(None, pattern=r"^[A-Za-z0-9-]{1,64}$")
    trusted_proxies: list[str] = Field(default_factory=list, max_length=16)


class BenchEntry(Strict):
    name: str = Field(min_length=1, max_length=40, pattern=r"^[A-Za-z0-9][A-Za-z0-9._-]*$")
    control_dir: str = Field(min_length=1, max_length=4096)
    plans: list[str] = Field(min_length=1, max_length=200)
    sim: bool = False
    daemon_user: str | None = Field(None, min_length=1, max_length=32)


class StationFile(Strict):
    station: StationSection = StationSection()
    results: ResultsSection | None = None
    web: WebSection = WebSection()
    benches: list[BenchEntry] = Field(default_factory=list, max_length=32)


LOOPBACK_HOSTS = ("127.0.0.1", "::1", "localhost")


@dataclass(frozen=True)
class Bench:
    name: str
    control_dir: Path            # where its daemon's rig.sock is
    plans: tuple                 # (spec as written, resolved path) of each plan
    sim: bool
    daemon_user: str | None


@dataclass(frozen=True)
class Station:
    path: Path | None            # the station file, or None (no station file)
    name: str | None             # None: the host's name
    results_url: str | None      # None: the default store
    results_source: str          # who named the store, for messages
    web: WebSection = field(default_factory=WebSection)
    benches: tuple = ()          # Bench, for rig station
    users_path: Path | None = None
    runs_path: Path | None = None


def read_station(path=None, source="--station-file"):
    """The station of --station-file PATH or $RIG_STATION_FILE (validated), or the
    station of no file."""
    from rig.config.files import read_toml, validate
    if path is None and os.environ.get(STATION_ENV):
        path, source = os.environ[STATION_ENV], f"${STATION_ENV}"
    if path is None:
        return Station(None, None, None, "the default store")
    path = Path(path)
    doc = read_toml(path, source if source != "--station-file" else None)
    f = validate(StationFile, doc, path, {})
    if f.station.name is not None:
        check_text(f.station.name, f"{path}: station.name", 64,
                   "1 to 64 printable characters")
    url = None
    if f.results is not None:
        url = f.results.url
        if url.startswith("sqlite:///") and not url.startswith("sqlite:////"):
            url = url[len("sqlite:///"):]          # a relative SQLite file: a path
        if "://" not in url:                       # a path: relative to the station file
            url = str((path.parent / Path(url).expanduser()).absolute())
    from rig.config.articles import resolve_plan
    here = path.parent
    benches = []
    for i, b in enumerate(f.benches):
        if any(b.name == o.name for o in benches):
            raise RigInputError(path, f"benches[{i}].name: {b.name!r} twice")
        plans = []
        for spec in b.plans:
            check_text(spec, f"{path}: benches[{i}].plans", 4096, "a plan: ARTICLE/NAME or a path")
            plan = resolve_plan(spec, f"{path}: benches[{i}].plans")
            if not plan.is_absolute() and not plan.is_file() and (here / plan).is_file():
                plan = here / plan
            if not plan.is_file():
                raise RigInputError(path, f"benches[{i}].plans: {spec!r}: no such plan file")
            plans.append((spec, plan.absolute()))
        benches.append(Bench(b.name, (here / Path(b.control_dir).expanduser()).absolute(),
                             tuple(plans), b.sim, b.daemon_user))
    web = f.web
    for proxy in web.trusted_proxies:
        try:
            ipaddress.ip_address(proxy)
        except ValueError:
            raise RigInputError(path, f"web.trusted_proxies: {proxy!r} is not an IP "
                                      f"address") from None
    if web.proxy_user_header and not web.trusted_proxies:
        raise RigInputError(path, "web.proxy_user_header: needs web.trusted_proxies (who may "
                                  "say who the user is)")
    users = (here / Path(web.users).expanduser()).absolute() if web.users else None
    return Station(path, f.station.name, url, f"{path}: results.url", web, tuple(benches),
                   users, (here / Path(web.runs).expanduser()).absolute())


def results_url(station, given=None):
    """(url, source) of the results store: --results, else the station file's, else the
    default store."""
    if given is not None:
        return given, "--results"
    if station.results_url is not None:
        return station.results_url, station.results_source
    from rig.results.store import default_url
    return default_url(), "the default store"

