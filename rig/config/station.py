"""A test station's file: who the station is and where its results go.

    [station]
    name = "hil-3"                      # the station in every record (default: host name)

    [results]
    url = "postgresql://rig@results.lab/ehps"   # or sqlite:///PATH, or a path
    # (a relative SQLite path is relative to this file's folder)

Found as --station-file FILE, else $RIG_STATION_FILE; without either the station is the host
and its results go to the user's own SQLite store (rig.results.store.default_url).
"""
import os
from dataclasses import dataclass
from pathlib import Path

from pydantic import Field

from rig.config.schema import Strict
from rig.errors import check_text

STATION_ENV = "RIG_STATION_FILE"


class StationSection(Strict):
    name: str | None = Field(None, min_length=1, max_length=64)    # None: the host's


class ResultsSection(Strict):
    # checked by rig.results.store.parse_url, which never echoes it (it may hold a password)
    url: str


class StationFile(Strict):
    station: StationSection = StationSection()
    results: ResultsSection | None = None


@dataclass(frozen=True)
class Station:
    path: Path | None            # the station file, or None (no station file)
    name: str | None             # None: the host's name
    results_url: str | None      # None: the default store
    results_source: str          # who named the store, for messages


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
    return Station(path, f.station.name, url, f"{path}: results.url")


def results_url(station, given=None):
    """(url, source) of the results store: --results, else the station file's, else the
    default store."""
    if given is not None:
        return given, "--results"
    if station.results_url is not None:
        return station.results_url, station.results_source
    from rig.results.store import default_url
    return default_url(), "the default store"

