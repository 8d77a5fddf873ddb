"""The results store (rig.results): every `rig test` run as rows, on SQLite and on a real
PostgreSQL server this module starts (tools/throwaway_postgres.py), never a mock.

The runs are one real `rig test --sim` and records made from it here: a new UUID, unit,
station, time and values each, their outcomes and verdicts worked out by this file from the
plan's limits (not by the rig's code), the run's files hard-linked so that their hashes hold.
Yield and capability are checked against figures computed here with numpy.
"""
import copy
import datetime
import hashlib
import json
import math
import os
import shutil
import subprocess
import sys
import uuid
from concurrent.futures import ThreadPoolExecutor

import numpy as np
import pytest

from rig.errors import RigInputError
from tests.conftest import ROOT
from tools.throwaway_postgres import ThrowawayPostgres, postgres_bin

PLAN = ROOT / "config" / "closed_centre_ehps" / "plans" / "conformity.toml"
P2 = "load_pressure_at_torque_bar_2nm_rising"
P3 = "load_pressure_at_torque_bar_3nm_rising"


def rig(*argv, env=None, timeout=300):
    return subprocess.run([sys.executable, "-m", "rig.cli", *map(str, argv)], cwd=ROOT,
                          capture_output=True, text=True, timeout=timeout,
                          env=None if env is None else {**os.environ, **env})


@pytest.fixture(scope="module")
def pg():
    if postgres_bin() is None:
        if os.environ.get("CI"):
            pytest.fail("PostgreSQL is not installed: .ci/run installs Debian's postgresql")
        pytest.skip("PostgreSQL is not installed (apt-get install postgresql)")
    with ThrowawayPostgres() as server:
        yield server


@pytest.fixture(params=["sqlite", "postgresql"])
def url(request, tmp_path):
    """A new, empty store of each engine."""
    if request.param == "sqlite":
        return f"sqlite:///{tmp_path / 'results.sqlite'}"
    return request.getfixturevalue("pg").url("t" + uuid.uuid4().hex[:12])


@pytest.fixture(scope="module")
def real_run(tmp_path_factory):
    """One real run of the shipped conformity plan on the simulated plant, a rework note
    given, into a SQLite store of its own."""
    base = tmp_path_factory.mktemp("real")
    store = base / "station.sqlite"
    r = rig("test", PLAN, "--dut", "SN-0001", "--station", "hil-1", "--sim", "--no-progress",
            "--out", base / "run", "--results", store, "--rework", "valve spool replaced")
    assert r.returncode == 0, r.stderr
    return base / "run", store, r


def store_of(url):
    from rig.results.store import ResultsStore
    return ResultsStore.open(str(url), "test")


# -- records made from the real one ------------------------------------------------------

def in_limits(value, limit):
    """A limit from the plan's own numbers (not the rig's code)."""
    if "equals" in limit:
        return value == limit["equals"]
    if "ref" in limit:
        return abs(value - limit["ref"]) <= limit["tol"]
    return limit.get("min", -math.inf) <= value <= limit.get("max", math.inf)


def make_run(real, dest, dut, station, start, values=None, limits=None, rework=None,
             verdict=None):
    """A run's folder: the real record with a new UUID, unit, station and start; values
    {measurement: value} and limits {measurement: limit dict} replaced and every outcome
    worked out again; verdict "error" marks the first step invalid (a loop that skipped)."""
    rec = json.loads((real / "record.json").read_text())
    rec = copy.deepcopy(rec)
    rec["run_id"] = str(uuid.uuid4())
    rec["dut"], rec["station"], rec["rework"] = dut, station, rework
    shift = start - datetime.datetime.fromisoformat(rec["start_utc"]).replace(tzinfo=None)
    for st in rec["steps"]:                   # the steps' times move with the run's
        for k in ("start_utc", "end_utc"):
            if st[k]:
                t = datetime.datetime.fromisoformat(st[k]).replace(tzinfo=None) + shift
                st[k] = t.isoformat(timespec="milliseconds") + "+00:00"
    rec["start_utc"] = start.isoformat(timespec="milliseconds") + "+00:00"
    rec["end_utc"] = (datetime.datetime.fromisoformat(rec["end_utc"]).replace(tzinfo=None)
                      + shift).isoformat(timespec="milliseconds") + "+00:00"
    for st in rec["steps"]:
        for m in st["measures"]:
            if limits and m["name"] in limits:
                m["limit"] = limits[m["name"]]
                m["limit_text"] = f"{m['limit']['ref']:g} ± {m['limit']['tol']:g}"
            if values and m["name"] in values:
                m["value"] = values[m["name"]]
            m["outcome"] = "pass" if in_limits(m["value"], m["limit"]) else "fail"
        st["outcome"] = "fail" if any(m["outcome"] == "fail" for m in st["measures"]) \
            else "pass"
        st["reason"] = ""
    if verdict == "error":
        rec["steps"][0]["outcome"] = "error"
        rec["steps"][0]["reason"] = "invalid test: the loop skipped 9 of 2500 deadlines"
    rec["aborted"] = verdict == "aborted"         # stopped in its last step
    if rec["aborted"]:
        rec["steps"][-1]["outcome"] = "aborted"
    outcomes = [s["outcome"] for s in rec["steps"]]
    rec["verdict"] = "aborted" if rec["aborted"] else "error" if "error" in outcomes \
        else "fail" if "fail" in outcomes else "pass"
    dest.mkdir(parents=True)
    for name in rec["artifacts"]:
        os.link(real / name, dest / name)
    (dest / "record.json").write_text(json.dumps(rec, indent=1))
    return rec


DAY1 = datetime.datetime(2026, 12, 1, 8, 0)
DAY2 = datetime.datetime(2026, 12, 2, 8, 0)


# -- rig test writes its run ---------------------------------------------------------------

def test_every_rig_test_writes_its_run_whole(real_run):
    folder, store_path, r = real_run
    rec = json.loads((folder / "record.json").read_text())
    assert str(uuid.UUID(rec["run_id"])) == rec["run_id"]
    assert rec["rework"] == "valve spool replaced"
    with store_of(f"sqlite:///{store_path}") as store:
        run = store.run(rec["run_id"])
    assert (run["dut"], run["station"], run["verdict"], run["rework"]) == \
        ("SN-0001", "hil-1", rec["verdict"], "valve spool replaced")
    assert run["plan_sha256"] == hashlib.sha256(PLAN.read_bytes()).hexdigest()
    got = {m["name"]: m["value"] if m["value"] is not None else m["value_text"]
           for s in run["steps"] for m in s["measures"]}
    want = {m["name"]: m["value"] for s in rec["steps"] for m in s["measures"]}
    assert got == want
    units = {m["name"]: m["unit"] for s in run["steps"] for m in s["measures"]}
    assert units[P2] == "bar" and units["final_state"] is None
    assert [s["outcome"] for s in run["steps"]] == [s["outcome"] for s in rec["steps"]]
    assert run["steps"][2]["cycles"] == rec["steps"][2]["loop"]["cycles"]
    # every file of the folder, with its SHA-256 as hashlib gives it here
    files = {a["path"]: a["sha256"] for a in run["artifacts"]}
    on_disk = {p.name: hashlib.sha256(p.read_bytes()).hexdigest()
               for p in folder.iterdir() if p.name != "record.json"}
    assert files == on_disk
    assert "not in the results store" not in r.stderr


def test_a_second_import_changes_nothing(real_run, url):
    folder = real_run[0]
    r = rig("results", "import", folder, "--results", url)
    assert r.returncode == 0 and "1 added" in r.stdout, r.stderr
    with store_of(url) as store:
        before = store.export_rows()
    r = rig("results", "import", folder, folder, "--results", url)
    assert r.returncode == 0 and "0 added, 2 in the store already" in r.stdout, r.stderr
    with store_of(url) as store:
        assert store.count() == 1
        assert store.export_rows() == before


def test_a_changed_record_under_a_stored_uuid_is_refused(real_run, tmp_path, url):
    rec = make_run(real_run[0], tmp_path / "a", "SN-7", "hil-1", DAY1)
    with store_of(url) as store:
        assert store.add(tmp_path / "a")
        rec["operator"] = "someone else"
        (tmp_path / "a" / "record.json").write_text(json.dumps(rec))
        with pytest.raises(RigInputError, match="different record"):
            store.add(tmp_path / "a")
        assert store.run(rec["run_id"])["operator"] == "operator"


# -- hostile input -------------------------------------------------------------------------

def _forge(rec, folder, how):
    step = rec["steps"][2]
    if how == "a pass with a failed step":
        step["measures"][0]["value"] = 99.0
        step["measures"][0]["outcome"] = "fail"
        step["outcome"] = "fail"
        rec["verdict"] = "pass"
        return "verdict 'pass' is not what its steps give"
    if how == "a measure passed outside its limit":
        step["measures"][0]["value"] = 99.0
        return "measure load_pressure_at_torque_bar_2nm_rising: outcome 'pass'"
    if how == "a log that is not the run's":
        with open(folder / step["log"], "ab") as fh:
            fh.write(b"\0")
        return "not the file the run wrote"
    if how == "a file outside the folder":
        rec["artifacts"]["../secret"] = {"sha256": "0" * 64, "bytes": 1}
        return "is not a file of the run's folder"
    if how == "a run id that is no UUID":
        rec["run_id"] = "x" * 36
        return "is not a UUID"
    if how == "a value that is not a number":
        step["measures"][0]["value"] = "NaN-please"
        return "outcome 'pass' is not what"
    if how == "a time without its zone":
        rec["start_utc"] = "2026-12-01T08:00:00"
        return "has no time zone"
    if how == "an end before its start":
        rec["end_utc"] = "2020-01-01T00:00:00+00:00"
        return "end_utc is before start_utc"
    if how == "an operator with a control character":
        rec["operator"] = "op\x1b[2J"
        return "operator"
    if how == "a step of a kind the rig has not":
        step["kind"] = "prayer"
        return "steps.2.kind"
    if how == "a failure called aborted":
        step["measures"][0]["value"] = 99.0
        step["measures"][0]["outcome"] = step["outcome"] = "fail"
        rec["verdict"] = "aborted"
        return "verdict 'aborted' is not what its steps give (fail)"
    if how == "a reason that is no text":
        step["reason"] = "fine\ud800"
        return "steps.2.reason: Input should be a valid string, unable to parse raw data"
    if how == "a time before the calendar":
        rec["start_utc"] = "0001-01-01T00:00:00+01:00"
        return "is not an ISO 8601 time within the calendar"
    if how == "a value past a double":
        step["measures"][0]["value"] = 10 ** 400
        return "steps.2.measures.0.value"
    if how == "a count past 64 bits":
        step["loop"]["cycles"] = 10 ** 30
        return "steps.2.loop.cycles"
    if how == "a file name past 255 characters":
        rec["artifacts"]["x" * 300] = {"sha256": "0" * 64, "bytes": 1}
        return "artifacts"
    if how == "a step outside the run's times":
        step["start_utc"] = "2020-01-01T00:00:00+00:00"
        return "its times are not within the run's"
    raise AssertionError(how)


FORGERIES = ["a pass with a failed step", "a measure passed outside its limit",
             "a log that is not the run's", "a file outside the folder",
             "a run id that is no UUID", "a value that is not a number",
             "a time without its zone", "an end before its start",
             "an operator with a control character", "a step of a kind the rig has not",
             "a failure called aborted", "a reason that is no text", "a time before the calendar",
             "a value past a double", "a count past 64 bits",
             "a file name past 255 characters", "a step outside the run's times"]


@pytest.mark.parametrize("how", FORGERIES, ids=lambda how: how.replace(" ", "_"))
def test_a_forged_folder_is_refused_and_nothing_imported(real_run, tmp_path, how):
    good = tmp_path / "good"
    make_run(real_run[0], good, "SN-8", "hil-1", DAY1)
    forged = tmp_path / "forged"
    rec = make_run(real_run[0], forged, "SN-9", "hil-1", DAY1)
    for name in rec["artifacts"]:                 # a copy of its own, to be broken
        data = (forged / name).read_bytes()
        (forged / name).unlink()
        (forged / name).write_bytes(data)
    needle = _forge(rec, forged, how)
    (forged / "record.json").write_text(json.dumps(rec))
    store = tmp_path / "s.sqlite"
    r = rig("results", "import", good, forged, "--results", store)
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert lines[0].startswith(f"rig: {forged}") and needle in lines[0], r.stderr
    assert "nothing imported" in lines[-1] and len(lines) == 2
    assert "Traceback" not in r.stderr
    assert not store.exists()


@pytest.mark.parametrize("doc, needle", [
    ("{\"record\": \"ehps-rig bench test\", \"run_id\": NaN}", "not strict JSON"),
    ("[1, 2]", "not a test run's record"),
    ("{\"record\": \"a shopping list\"}", "not a test run's record"),
    ("{\"record\": \"ehps-rig bench test\"}", "no run_id"),
    ("\xff\xfe", "not strict JSON"),
])
def test_a_record_that_is_not_one_is_refused(tmp_path, doc, needle):
    (tmp_path / "record.json").write_bytes(doc.encode("latin-1"))
    r = rig("results", "import", tmp_path, "--results", tmp_path / "s.sqlite")
    assert r.returncode == 2 and needle in r.stderr.splitlines()[0], r.stderr


@pytest.mark.parametrize("url, needle", [
    ("mysql://rig@db/ehps", "the store is a file path, sqlite:///PATH or postgresql://"),
    ("sqlite://", "an SQLite store is a file"),
    ("sqlite:///:memory:", "an SQLite store is a file"),
    ("postgresql://rig@db", "names its database"),
    ("postgresql://rig@db:99999/ehps", "port 99999 out of range"),
    ("://", "not a database URL"),
    ("sqlite:////no/such/folder/x.sqlite", "folder /no/such/folder does not exist"),
])
def test_a_malformed_store_url_is_refused_before_the_run(tmp_path, url, needle):
    r = rig("test", PLAN, "--dut", "SN-1", "--sim", "--out", tmp_path / "o", "--results", url)
    assert r.returncode == 2, r.stdout
    assert r.stderr.startswith("rig: --results: ") and needle in r.stderr, r.stderr
    assert not (tmp_path / "o").exists()


def test_a_store_of_a_newer_schema_is_refused_not_migrated_down(url):
    from sqlalchemy import create_engine, text

    from rig.results.store import parse_url
    store_of(url).close()
    engine = create_engine(parse_url(url, "test"))
    with engine.begin() as conn:
        conn.execute(text("UPDATE rig_schema SET version = 99"))
    with pytest.raises(RigInputError, match="schema is version 99, newer than this rig's 2"):
        store_of(url)
    with engine.connect() as conn:
        assert conn.execute(text("SELECT version FROM rig_schema")).scalar_one() == 99
    engine.dispose()


def test_a_database_of_other_tables_is_not_taken_for_a_store(url):
    from sqlalchemy import create_engine, text

    from rig.results.store import parse_url
    engine = create_engine(parse_url(url, "test"))
    with engine.begin() as conn:
        conn.execute(text("CREATE TABLE runs (x integer)"))
    engine.dispose()
    with pytest.raises(RigInputError, match="no rig_schema: not a results store"):
        store_of(url)


def test_a_station_file_names_the_station_and_its_store(real_run, tmp_path):
    station = tmp_path / "hil-7.toml"
    station.write_text('[station]\nname = "hil-7"\n[results]\nurl = "store/hil-7.sqlite"\n')
    (tmp_path / "store").mkdir()
    r = rig("test", PLAN, "--dut", "SN-77", "--sim", "--no-progress", "--out", tmp_path / "o",
            env={"RIG_STATION_FILE": str(station)})
    assert r.returncode == 0, r.stderr
    with store_of(tmp_path / "store" / "hil-7.sqlite") as store:
        (run,) = store.runs()
    assert (run["dut"], run["station"]) == ("SN-77", "hil-7")
    station.write_text('[station]\nname = "hil-7"\nurl = "x"\n')
    r = rig("results", "list", "--station-file", station)
    assert r.returncode == 2 and r.stderr.startswith(f"rig: {station}: unknown key 'station.url'")


# -- figures -------------------------------------------------------------------------------

def _yield_fleet(real, base):
    """Ten units on day 1 at hil-1: 1-7 pass, 8-10 fail; 8 and 9 pass a retest after rework
    on day 2 at hil-2, 10 fails it again. Unit 11's only run is an invalid test (error). Unit
    12 is first tested at hil-2 on day 2 and passes. Unit 13 (day 1, hil-1): an aborted run
    with a measure out of its limits, then a pass."""
    ref = {P2: 13.0}
    n = 0

    def run(dut, station, start, value, **kw):
        nonlocal n
        n += 1
        return make_run(real, base / f"r{n:03d}", dut, station, start, {P2: value}, **kw)
    for u in range(1, 11):
        run(f"SN-{u:02d}", "hil-1", DAY1 + datetime.timedelta(minutes=u),
            ref[P2] if u <= 7 else 20.0)
    for u in (8, 9):
        run(f"SN-{u:02d}", "hil-2", DAY2 + datetime.timedelta(minutes=u), 13.5,
            rework="spool replaced")
    run("SN-10", "hil-2", DAY2 + datetime.timedelta(minutes=10), 21.0, rework="tried again")
    run("SN-11", "hil-1", DAY1 + datetime.timedelta(minutes=30), 13.0, verdict="error")
    run("SN-12", "hil-2", DAY2 + datetime.timedelta(minutes=40), 13.0)
    # unit 13's failing run was aborted before its end, then passed a retest: a failure
    # for the first-pass yield all the same
    run("SN-13", "hil-1", DAY1 + datetime.timedelta(minutes=50), 20.0, verdict="aborted")
    run("SN-13", "hil-1", DAY1 + datetime.timedelta(minutes=55), 13.0)
    return sorted(base.iterdir())


def test_yield_counts_units_first_pass_and_after_retest(real_run, tmp_path, url):
    folders = _yield_fleet(real_run[0], tmp_path / "runs")
    r = rig("results", "import", "-q", *folders, "--results", url)
    assert r.returncode == 0, r.stderr
    r = rig("results", "yield", "--json", "--results", url)
    assert r.returncode == 0, r.stderr
    got = {(g["station"], g["day"]): g for g in json.loads(r.stdout)}
    d1, d2 = (hil1 := got[("hil-1", "2026-12-01")]), got[("hil-2", "2026-12-02")]
    assert (hil1["units"], hil1["first_pass"], hil1["final_pass"], hil1["retested"],
            hil1["not_judged"], hil1["first_run_pass"]) == (11, 7, 10, 4, 1, 7)
    assert hil1["first_pass_yield"] == pytest.approx(7 / 11)
    assert hil1["final_yield"] == pytest.approx(10 / 11)
    assert hil1["first_run_yield"] == pytest.approx(7 / 12)
    assert (d2["units"], d2["first_pass"], d2["final_pass"]) == (1, 1, 1)
    assert d1 is hil1 and len(got) == 2
    r = rig("results", "yield", "--json", "--station", "hil-2", "--results", url)
    assert [(g["station"], g["units"]) for g in json.loads(r.stdout)] == [("hil-2", 1)]
    # a retest is linked to the unit's earlier runs; the rework note is its
    r = rig("results", "list", "--dut", "SN-08", "--json", "--results", url)
    runs = json.loads(r.stdout)
    assert [(x["attempt"], x["verdict"], x["rework"]) for x in runs] == \
        [(2, "pass", "spool replaced"), (1, "fail", None)]
    r = rig("results", "show", runs[0]["run_id"][:8], "--results", url)
    assert r.returncode == 0 and "rework: spool replaced" in r.stdout
    assert "SN-08's runs:" in r.stdout and r.stdout.count("FAIL") >= 1


def test_trend_against_numpy_with_a_limit_change(real_run, tmp_path, url):
    rng = np.random.default_rng(39)
    values = 13.0 + 0.6 * rng.standard_normal(40) + np.linspace(0.0, 0.8, 40)
    base = tmp_path / "runs"
    for i, v in enumerate(values):
        lim = {"ref": 13.0, "tol": 3.0} if i < 25 else {"ref": 13.5, "tol": 2.0}
        make_run(real_run[0], base / f"r{i:03d}", f"SN-{i:03d}", "hil-1",
                 DAY1 + datetime.timedelta(minutes=i), {P2: float(v)}, {P2: lim})
    assert rig("results", "import", "-q", *sorted(base.iterdir()), "--results",
               url).returncode == 0
    png = tmp_path / "trend.png"
    r = rig("results", "trend", P2, "--json", "--png", png, "--results", url)
    assert r.returncode == 0, r.stderr
    tr = json.loads(r.stdout)
    assert tr["unit"] == "bar" and tr["n"] == 40
    assert [p["value"] for p in tr["points"]] == pytest.approx(list(values))
    assert tr["mean"] == pytest.approx(values.mean())
    assert tr["sigma"] == pytest.approx(values.std(ddof=1))
    for seg, x, lo, hi in ((tr["segments"][0], values[:25], 10.0, 16.0),
                           (tr["segments"][1], values[25:], 11.5, 15.5)):
        s, within = x.std(ddof=1), np.mean(np.abs(np.diff(x))) / 1.128
        side = min(hi - x.mean(), x.mean() - lo)
        assert (seg["lo"], seg["hi"], seg["n"]) == (lo, hi, len(x))
        assert seg["ppk"] == pytest.approx(side / (3 * s))
        assert seg["cpk"] == pytest.approx(side / (3 * within))
    assert len(tr["segments"]) == 2
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 20_000


def test_export_is_one_row_per_measurement(real_run, tmp_path, url):
    import csv
    folders = _yield_fleet(real_run[0], tmp_path / "runs")[:4]
    assert rig("results", "import", "-q", *folders, "--results", url).returncode == 0
    n_meas = sum(len(s["measures"]) for s in
                 json.loads((folders[0] / "record.json").read_text())["steps"])
    r = rig("results", "export", "--out", tmp_path / "x.csv", "--results", url)
    assert r.returncode == 0, r.stderr
    rows = list(csv.DictReader((tmp_path / "x.csv").open()))
    assert len(rows) == 4 * n_meas
    assert {r["dut"] for r in rows} == {"SN-01", "SN-02", "SN-03", "SN-04"}
    r = rig("results", "export", "--out", tmp_path / "x.json", "--dut", "SN-02", "--results",
            url)
    rows = json.loads((tmp_path / "x.json").read_text())
    assert len(rows) == n_meas and rows[0]["start_utc"].endswith("Z")
    assert {x["measurement"]: x["value"] for x in rows}[P2] == 13.0


# -- several stations, and a store that fails ----------------------------------------------

@pytest.mark.parametrize("engine", ["postgresql", "sqlite"])
def test_four_stations_importing_at_once_lose_nothing(real_run, tmp_path, engine, request):
    url = request.getfixturevalue("pg").url("four" + uuid.uuid4().hex[:8]) \
        if engine == "postgresql" else f"sqlite:///{tmp_path / 'lab.sqlite'}"
    ids, first_pass = [], 0
    for s in range(4):
        for k in range(50):
            value = 13.0 if (s * 50 + k) % 10 else 20.0    # every tenth unit fails
            first_pass += value == 13.0
            rec = make_run(real_run[0], tmp_path / f"hil-{s}" / f"r{k:02d}", f"SN-{s}-{k:02d}",
                           f"hil-{s}", DAY1 + datetime.timedelta(minutes=k), {P2: value})
            ids.append(rec["run_id"])
    # the store is new: the four race to make its schema too
    def station(s):
        return rig("results", "import", "-q",
                   *sorted((tmp_path / f"hil-{s}").iterdir()), "--results", url)
    with ThreadPoolExecutor(4) as pool:
        results = list(pool.map(station, range(4)))
    assert all(r.returncode == 0 and "50 added" in r.stdout for r in results), \
        [r.stderr for r in results]
    with store_of(url) as store:
        stored = [r["run_id"] for r in store.runs(limit=0)]
        assert sorted(stored) == sorted(ids)
        from rig.results.stats import yields
        groups = yields(store.yield_rows())
    assert sum(g["units"] for g in groups) == 200
    assert sum(g["first_pass"] for g in groups) == first_pass == 180


def _fail_at_measurements(action):
    """A SQLAlchemy hook that runs action() just before the run's measurements are written:
    the store fails in the middle of the run's transaction."""
    from sqlalchemy import event
    from sqlalchemy.engine import Engine

    def hook(conn, cursor, statement, parameters, context, executemany):
        if statement.lstrip().upper().startswith("INSERT INTO MEASUREMENTS"):
            action(conn)
    event.listen(Engine, "before_cursor_execute", hook)
    return lambda: event.remove(Engine, "before_cursor_execute", hook)


def _run_test_in_process(capsys, out, url):
    # python-can first: main() hides asammdf from a process that has not imported it yet
    # (rig.cli.process._keep_out_mdf), which would outlive this test in its worker
    import can  # noqa: F401

    from rig.cli.main import main
    code = main(["test", str(PLAN), "--dut", "SN-0500", "--sim", "--no-progress",
                 "--out", str(out), "--results", url])
    return code, capsys.readouterr()


def _folder_complete(out):
    from rig.results.record_in import read_run_folder
    rec, _, arts = read_run_folder(out)           # every file as the record says
    assert {a["path"] for a in arts} >= {"junit.xml", "report.html"}
    return rec


def _lost_nothing(out, err, url, named):
    """After a store failed under `rig test`: one line says so, the folder is complete, the
    store has nothing of the run, and an import adds it once."""
    import shlex
    lines = [x for x in err.splitlines() if "results store" in x]
    assert len(lines) == 1 and lines[0].startswith("rig test: not in the results store"), err
    rec = _folder_complete(out)
    with store_of(url) as store:
        assert store.count() == 0                    # the transaction rolled back whole
    # the command the line gives, as it gives it
    said = shlex.split(lines[0].split("the folder is the record: ", 1)[1])
    assert said == ["rig", "results", "import", str(out), "--results", named], said
    r = rig(*said[1:5], url)                      # (the store where it now is)
    assert r.returncode == 0 and "1 added" in r.stdout, r.stderr
    r = rig("results", "import", out, "--results", url)
    assert "0 added, 1 in the store already" in r.stdout
    with store_of(url) as store:
        assert [x["run_id"] for x in store.runs()] == [rec.run_id]
        assert len(store.export_rows()) == sum(len(s.measures) for s in rec.steps)
    return lines[0]


def test_a_server_stopped_mid_write_loses_no_run(tmp_path, capsys, pg):
    url = pg.url("mid" + uuid.uuid4().hex[:8])
    undo = _fail_at_measurements(lambda conn: pg.stop("immediate"))
    out = tmp_path / "run"
    try:
        code, cap = _run_test_in_process(capsys, out, url)
    finally:
        undo()
        pg.ensure_running()
    assert code == 0                                  # the unit's verdict: it passed
    assert "psycopg" not in cap.err and "Traceback" not in cap.err, cap.err
    line = _lost_nothing(out, cap.err, url, url)
    assert "terminat" in line or "connection" in line, line


def _needs_mount_namespace():
    if os.geteuid() != 0 or not shutil.which("unshare"):
        return "needs root and unshare for a small file system of its own"
    r = subprocess.run(["unshare", "-m", "true"], capture_output=True)
    return None if r.returncode == 0 else "unshare -m is not permitted here"


def test_a_full_disk_under_an_sqlite_store_loses_no_run(tmp_path):
    """The store on a file system of its own (tmpfs in a mount namespace of the test's)
    with room for the store, its shared-memory index and one page of its write-ahead log:
    the run's transaction fills it."""
    why = _needs_mount_namespace()
    if why:
        pytest.skip(why)
    seed, keep, mnt, out = (tmp_path / "seed.sqlite", tmp_path / "keep", tmp_path / "mnt",
                            tmp_path / "run")
    store_of(seed).close()
    keep.mkdir()
    mnt.mkdir()
    size_k = seed.stat().st_size // 1024 + 32 + 8
    script = f"""set -e
mount -t tmpfs -o size={size_k}k tmpfs "$MNT"
cp "$SEED" "$MNT/s.sqlite"
set +e
"$PY" -m rig.cli test "$PLAN" --dut SN-0501 --sim --no-progress --out "$OUT" \
    --results "$MNT/s.sqlite"
rc=$?
cp "$MNT"/s.sqlite* "$KEEP"/
exit $rc"""
    r = subprocess.run(["unshare", "-m", "--propagation", "private", "sh", "-c", script],
                       cwd=ROOT, capture_output=True, text=True, timeout=300,
                       env={**os.environ, "MNT": str(mnt), "SEED": str(seed), "OUT": str(out),
                            "KEEP": str(keep), "PY": sys.executable, "PLAN": str(PLAN)})
    assert r.returncode == 0, r.stderr                 # the unit passed
    line = _lost_nothing(out, r.stderr, f"sqlite:///{keep / 's.sqlite'}", str(mnt / "s.sqlite"))
    assert "database or disk is full" in line


def test_a_store_that_is_down_says_so_in_one_line_and_exit_4(tmp_path, pg):
    url = pg.url("down")
    pg.stop()
    try:
        r = rig("results", "list", "--results", url)
    finally:
        pg.ensure_running()
    assert r.returncode == 4
    assert r.stderr.count("\n") == 1 and r.stderr.startswith(
        "rig: cannot reach the results store postgresql://rig@/down?host=/tmp/"), r.stderr


# -- the figures alone ---------------------------------------------------------------------

def _brute_yields(rows, station=None, since=None, until=None):
    """Yield worked out unit by unit from the definitions (rig.results.stats' docstring)."""
    def judge(r):
        if r["verdict"] in ("pass", "fail"):
            return r["verdict"]
        return "fail" if r["verdict"] == "aborted" and r["failed_measures"] > 0 else None
    out = {}
    for dut, plan in {(r["dut"], r["plan_name"]) for r in rows}:
        mine = sorted((r for r in rows if (r["dut"], r["plan_name"]) == (dut, plan)),
                      key=lambda r: r["start_utc"])
        judged = [r for r in mine if judge(r)]
        head = (judged or mine)[0]
        if (station and head["station"] != station or since and head["start_utc"] < since
                or until and not head["start_utc"] < until):
            continue
        g = out.setdefault((plan, head["mode"], head["station"],
                            head["start_utc"].date().isoformat()), [0] * 8)
        g[6] += mine[0]["verdict"] == "pass"
        g[7] += len(mine) - len(judged)
        if judged:
            g[0] += 1
            g[1] += judge(judged[0]) == "pass"
            g[2] += judge(judged[-1]) == "pass"
            g[4] += len(judged) >= 2
            g[5] += any(r["deviation"] is not None for r in judged)
        else:
            g[3] += 1
    return out


def test_yields_match_a_unit_by_unit_count():
    from rig.results.stats import yields
    rng = np.random.default_rng(7)
    rows, t = [], DAY1
    for k in range(600):
        t += datetime.timedelta(minutes=float(rng.integers(1, 90)))
        rows.append({"run_id": f"{k:04d}", "dut": f"SN-{rng.integers(0, 150)}",
                     "plan_name": ["a", "b"][rng.integers(0, 2)],
                     "station": f"hil-{rng.integers(1, 4)}", "start_utc": t,
                     "mode": ["bench", "sim"][int(rng.random() < 0.1)],
                     "deviation": "a waiver" if rng.random() < 0.05 else None,
                     "verdict": rng.choice(["pass", "pass", "pass", "fail", "error",
                                            "aborted"]),
                     "failed_measures": int(rng.integers(0, 2))})
    # the bounds at units' first judged runs: a window's edges are where a unit is in or out
    firsts = sorted({min(r["start_utc"] for r in rows if (r["dut"], r["plan_name"]) == u
                         and r["verdict"] in ("pass", "fail"))
                     for u in {(r["dut"], r["plan_name"]) for r in rows
                               if r["verdict"] in ("pass", "fail")}})[::2]
    since, until = firsts[len(firsts) // 3], firsts[2 * len(firsts) // 3]
    for kw in ({}, {"station": "hil-2"}, {"since": since}, {"until": until},
               {"since": since, "until": until, "station": "hil-1"}):
        got = {(g["plan"], g["mode"], g["station"], g["day"]):
               [g["units"], g["first_pass"], g["final_pass"], g["not_judged"], g["retested"],
                g["with_deviation"], g["first_run_pass"], g["runs_not_judged"]]
               for g in yields(rows, **kw)}
        assert got == _brute_yields(rows, **kw), kw
        if not kw:                     # the data has retests and deviations to count
            assert sum(v[4] for v in got.values()) > 0 < sum(v[5] for v in got.values())
    for g in yields(rows):
        assert g["first_pass_yield"] == (g["first_pass"] / g["units"] if g["units"] else None)
        assert g["final_yield"] == (g["final_pass"] / g["units"] if g["units"] else None)
        assert g["first_run_yield"] == g["first_run_pass"] / (g["units"] + g["not_judged"])


def test_capability_one_sided_and_degenerate():
    from rig.results.stats import capability
    x = np.array([1.0, 2.0, 4.0, 3.0, 5.0])
    s, w = x.std(ddof=1), np.mean(np.abs(np.diff(x))) / 1.128
    c = capability(x, None, 8.0)
    assert c["ppk"] == pytest.approx((8.0 - 3.0) / (3 * s))
    assert c["cpk"] == pytest.approx((8.0 - 3.0) / (3 * w))
    c = capability(x, 0.5, None)
    assert c["ppk"] == pytest.approx((3.0 - 0.5) / (3 * s))
    assert capability(x, None, None)["cpk"] is None                  # no limit, no index
    assert capability([2.0, 2.0, 2.0], 1.0, 3.0)["ppk"] is None       # no spread
    assert capability([2.0], 1.0, 3.0)["sigma"] is None               # one value
    two = capability([1.5, 2.5], 1.0, 3.0)                            # two: a spread
    assert two["sigma"] == pytest.approx(np.std([1.5, 2.5], ddof=1))
    assert two["cpk"] == pytest.approx(1.0 / (3 * 1.0 / 1.128))
    assert capability(x, 3.5, 8.0)["ppk"] < 0                       # mean outside its limits


def test_trend_segments_follow_the_limits():
    from rig.results.stats import trend
    rng = np.random.default_rng(3)
    x = 5.0 + rng.standard_normal(30)
    lims = [(2.0, 8.0)] * 10 + [(3.0, 7.0)] * 12 + [(None, 7.5)] * 8
    rows = [{"run_id": str(i), "start_utc": DAY1, "dut": str(i), "value": float(v),
             "limit_lo": lo, "limit_hi": hi, "outcome": "pass"}
            for i, (v, (lo, hi)) in enumerate(zip(x, lims))]
    rows.insert(5, dict(rows[5], value=None, outcome="error"))
    tr = trend(rows)
    assert (tr["n"], tr["missing"]) == (30, 1)
    assert [(s["first"], s["last"], s["lo"], s["hi"]) for s in tr["segments"]] == \
        [(0, 9, 2.0, 8.0), (10, 21, 3.0, 7.0), (22, 29, None, 7.5)]
    for s, part, (lo, hi) in zip(tr["segments"], (x[:10], x[10:22], x[22:]),
                                 ((2.0, 8.0), (3.0, 7.0), (None, 7.5))):
        m, sd = part.mean(), part.std(ddof=1)
        side = min(hi - m, m - lo) if lo is not None else hi - m
        assert s["mean"] == pytest.approx(m) and s["ppk"] == pytest.approx(side / (3 * sd))
    assert tr["sigma"] == pytest.approx(x.std(ddof=1))



def test_a_blank_operator_is_taken_as_rig_test_takes_it(real_run, tmp_path):
    rec = make_run(real_run[0], tmp_path / "a", "SN-5", "hil-1", DAY1)
    rec["operator"] = " "
    (tmp_path / "a" / "record.json").write_text(json.dumps(rec))
    url = f"sqlite:///{tmp_path / 's.sqlite'}"
    with store_of(url) as store:
        assert store.add(tmp_path / "a")
        assert store.run(store.find(rec["run_id"][:8].upper()))["operator"] == " "


def test_an_import_is_all_folders_or_none(real_run, tmp_path, url):
    a = make_run(real_run[0], tmp_path / "a", "SN-1", "hil-1", DAY1)
    make_run(real_run[0], tmp_path / "b", "SN-2", "hil-1", DAY1)
    assert rig("results", "import", tmp_path / "a", "--results", url).returncode == 0
    a["operator"] = "changed afterwards"
    (tmp_path / "a" / "record.json").write_text(json.dumps(a))
    r = rig("results", "import", tmp_path / "b", tmp_path / "a", "--results", url)
    assert r.returncode == 2 and "different record" in r.stderr and \
        "nothing imported" in r.stderr, r.stderr
    with store_of(url) as store:
        assert [x["dut"] for x in store.runs()] == ["SN-1"]


def test_an_sqlite_reader_does_not_wait_for_a_writer(real_run, tmp_path, monkeypatch):
    import sqlite3

    import rig.results.store as store_mod
    monkeypatch.setattr(store_mod, "SQLITE_BUSY_S", 0.5)   # a wait is a failure, not a hang
    path = tmp_path / "s.sqlite"
    make_run(real_run[0], tmp_path / "a", "SN-1", "hil-1", DAY1)
    with store_of(path) as store:
        store.add(tmp_path / "a")
    writer = sqlite3.connect(path, isolation_level=None)
    writer.execute("BEGIN IMMEDIATE")                       # rig test, mid-transaction
    writer.execute("UPDATE runs SET operator = 'x'")
    try:
        with store_of(path) as store:
            assert [x["dut"] for x in store.runs()] == ["SN-1"]
            assert store.run(store.runs()[0]["run_id"])["operator"] == "operator"
    finally:
        writer.execute("ROLLBACK")
        writer.close()


def test_a_reading_command_makes_no_store(tmp_path):
    empty = tmp_path / "empty.sqlite"
    empty.write_bytes(b"")
    r = rig("results", "list", "--results", empty)
    assert r.returncode == 2 and "not a results store yet" in r.stderr, r.stderr
    assert empty.read_bytes() == b""
    not_db = tmp_path / "report.html"
    not_db.write_text("<html>" * 1000)
    r = rig("results", "list", "--results", not_db)
    assert r.returncode == 2 and "not an SQLite database" in r.stderr, r.stderr


def test_a_path_is_a_path_whatever_its_characters(real_run, tmp_path):
    odd = tmp_path / "a?b 100%41.sqlite"
    make_run(real_run[0], tmp_path / "a", "SN-1", "hil-1", DAY1)
    r = rig("results", "import", tmp_path / "a", "--results", odd)
    assert r.returncode == 0, r.stderr
    assert odd.is_file() and sorted(p.name for p in tmp_path.glob("*.sqlite")) == [odd.name]


def test_no_password_is_printed(tmp_path, pg):
    url = pg.url("pw").replace("?host=", "?password=s3cret&host=")
    pg.stop()
    try:
        r = rig("results", "list", "--results", url.replace("rig@", "rig:hunter2@"))
    finally:
        pg.ensure_running()
    assert r.returncode == 4 and "s3cret" not in r.stderr and "hunter2" not in r.stderr, \
        r.stderr
    station = tmp_path / "s.toml"
    station.write_text('[station]\nname = "x"\n[results]\n'
                       'url = "postgresql://rig:hunter2@db/ehps\\n"\n')
    r = rig("results", "list", "--station-file", station)
    assert r.returncode == 2 and "hunter2" not in r.stderr, r.stderr


def test_the_mode_keeps_simulated_runs_apart(real_run, tmp_path):
    url = f"sqlite:///{tmp_path / 's.sqlite'}"
    make_run(real_run[0], tmp_path / "a", "SN-1", "hil-1", DAY1)       # a --sim run
    assert rig("results", "import", tmp_path / "a", "--results", url).returncode == 0
    r = rig("results", "list", "--mode", "bench", "--json", "--results", url)
    assert json.loads(r.stdout) == []
    r = rig("results", "yield", "--mode", "sim", "--json", "--results", url)
    assert [(g["mode"], g["units"]) for g in json.loads(r.stdout)] == [("sim", 1)]


def test_any_text_the_rig_takes_the_store_takes(real_run, tmp_path, url):
    """A plan's and a step's names may hold any character (rig test escapes them on the
    console): the store keeps them, a NUL as U+FFFD on both engines."""
    rec = make_run(real_run[0], tmp_path / "a", "SN-1", "hil-1", DAY1)
    rec["plan"]["name"] = "plan \x02 \ufffe\x00"
    rec["steps"][2]["name"] = "step\n\x1f\x1b[2J"
    (tmp_path / "a" / "record.json").write_text(json.dumps(rec))
    with store_of(url) as store:
        assert store.add(tmp_path / "a")
        run = store.run(rec["run_id"])
    assert run["plan_name"] == "plan \x02 \ufffe\ufffd"
    assert run["steps"][2]["name"] == "step\n\x1f\x1b[2J"
    r = rig("results", "show", rec["run_id"], "--results", url)
    assert r.returncode == 0 and "\x1b" not in r.stdout and "\\x1b[2J" in r.stdout


def test_one_value_per_unit_counts_a_retested_unit_once():
    from rig.results.stats import trend
    rows = [{"run_id": str(i), "start_utc": DAY1, "dut": dut, "value": v, "limit_lo": 0.0,
             "limit_hi": 10.0, "outcome": "pass"}
            for i, (dut, v) in enumerate([("A", 1.0), ("B", 2.0), ("A", 3.0), ("C", 4.0),
                                          ("B", 5.0)])]
    assert [p["value"] for p in trend(rows)["points"]] == [1.0, 2.0, 3.0, 4.0, 5.0]
    assert [p["value"] for p in trend(rows, "first")["points"]] == [1.0, 2.0, 4.0]
    assert [p["value"] for p in trend(rows, "last")["points"]] == [3.0, 4.0, 5.0]
    assert trend(rows, "last")["mean"] == pytest.approx(4.0)


def test_a_new_user_s_slips_are_told_what_to_do(real_run, tmp_path):
    url = f"sqlite:///{tmp_path / 's.sqlite'}"
    make_run(real_run[0], tmp_path / "a", "SN-1", "hil-1", DAY1)
    assert rig("results", "import", tmp_path / "a", "--results", url).returncode == 0
    # --plan as rig test takes it, or by its name
    for plan in ("closed_centre_ehps/conformity", str(PLAN),
                 "closed-centre boost-curve conformity"):
        r = rig("results", "list", "--plan", plan, "--json", "--results", url)
        assert [x["dut"] for x in json.loads(r.stdout)] == ["SN-1"], (plan, r.stderr)
    r = rig("results", "export", "--out", tmp_path / "x.xlsx", "--results", url)
    assert r.returncode == 2 and ".csv or .json" in r.stderr and not \
        (tmp_path / "x.xlsx").exists()
    r = rig("results", "trend", "load_pressure_at_torque_bar_2nm", "--results", url)
    assert r.returncode == 2 and "did you mean load_pressure_at_torque_bar_2nm_rising" in \
        r.stderr, r.stderr
    r = rig("results", "list", "--results", tmp_path / "none.sqlite")
    assert r.returncode == 2 and "no results store there yet" in r.stderr
    junk = tmp_path / "junk.sqlite"
    junk.write_text("not a database")
    r = rig("test", PLAN, "--dut", "SN-1", "--sim", "--out", tmp_path / "o", "--results", junk)
    assert r.returncode == 2 and "not an SQLite database" in r.stderr
    assert not (tmp_path / "o").exists()                  # refused before the run
    station = tmp_path / "st.toml"
    station.write_text('[results]\nurl = "s.sqlite"\n')  # no [station]: the host's name
    r = rig("results", "list", "--json", "--station-file", station)
    assert r.returncode == 0 and len(json.loads(r.stdout)) == 1, r.stderr



# -- sweeps, and the schema's upgrade --------------------------------------------------------

SMOKE = ROOT / "config" / "sweeps" / "smoke.toml"


@pytest.fixture(scope="module")
def smoke_sweep(tmp_path_factory):
    """The shipped smoke sweep (4 short replays) into an SQLite store of its own."""
    base = tmp_path_factory.mktemp("sweep")
    r = rig("sweep", SMOKE, "--out", base / "s", "--workers", "1", "--no-progress",
            "--results", base / "st.sqlite")
    assert r.returncode == 0 and "sweep: 4 runs into the results store" in r.stdout, r.stderr
    return base / "s", base / "st.sqlite"


def test_a_sweep_s_rows_are_stored_as_it_wrote_them(smoke_sweep, url):
    folder, first = smoke_sweep
    if url.startswith("postgresql"):           # the same folder imported into a server
        r = rig("results", "import", folder, "--results", url)
        assert r.returncode == 0 and "4 of 4 runs added" in r.stdout, r.stderr
    else:
        url = f"sqlite:///{first}"
    written = {row["index"]: row for row in json.loads((folder / "results.json")
                                                         .read_text())["rows"]}
    with store_of(url) as store:
        (sweep,) = store.sweeps()
        rows = store.sweep_rows(sweep["sweep_id"])
    ident = json.loads((folder / "sweep.json").read_text())
    assert sweep["sweep_id"] == ident["sweep_id"] and sweep["runs"]["passed"] == 4
    assert [r["run_index"] for r in rows] == sorted(written)
    for r in rows:
        w = written[r["run_index"]]
        assert (r["case_id"], r["status"], json.loads(r["grid"])) == \
            (w["id"], w["status"], w["grid"])
        assert {k: v["value"] for k, v in r["measures"].items()} == w["measures"]
        assert {k: v["verdict"] for k, v in r["measures"].items()
                if v["verdict"] is not None} == w["verdicts"]
    r = rig("results", "import", folder, "--results", url)
    assert r.returncode == 0 and "0 of 4 runs added" in r.stdout, r.stderr


def test_a_sweep_whose_file_changed_is_not_imported(smoke_sweep, tmp_path):
    import shutil
    folder = tmp_path / "s"
    shutil.copytree(smoke_sweep[0], folder)
    sweep_file = tmp_path / "smoke.toml"
    sweep_file.write_text(SMOKE.read_text().replace("../", str(SMOKE.parent.parent) + "/"))
    ident = json.loads((folder / "sweep.json").read_text())
    ident["file"] = str(sweep_file)                  # its file, then changed
    (folder / "sweep.json").write_text(json.dumps(ident))
    r = rig("results", "import", folder, "--results", tmp_path / "x.sqlite")
    assert r.returncode == 2 and "changed since the sweep ran" in r.stderr, r.stderr
    assert not (tmp_path / "x.sqlite").exists()


def test_a_store_of_version_1_is_upgraded_with_its_runs_kept(real_run, tmp_path, url):
    from sqlalchemy import create_engine, inspect, text

    from rig.results.store import parse_url
    from rig.results.tables import SCHEMA_VERSION, V2_TABLES
    make_run(real_run[0], tmp_path / "a", "SN-1", "hil-1", DAY1)
    with store_of(url) as store:
        store.add(tmp_path / "a")
    engine = create_engine(parse_url(url, "test"))
    with engine.begin() as conn:                     # the store as version 1 made it
        for t in reversed(V2_TABLES):
            t.drop(conn)
        conn.execute(text("UPDATE rig_schema SET version = 1"))
    with store_of(url) as store:
        assert [r["dut"] for r in store.runs()] == ["SN-1"]
        assert store.sweeps() == []
    with engine.connect() as conn:
        assert conn.execute(text("SELECT version FROM rig_schema")).scalar_one() == \
            SCHEMA_VERSION == 2
        assert {t.name for t in V2_TABLES} <= set(inspect(conn).get_table_names())
    engine.dispose()
