"""The results store: one interface over SQLite (a file, one station's default) and
PostgreSQL (a lab's server, several stations writing at once), through SQLAlchemy Core.

    store = ResultsStore.open(url, "--results")    # checks the URL, the schema (upgrades it)
    store.add(folder)                              # one run, one transaction; True if new
    store.runs(Filters(dut="SN-0042"))             # the queries of `rig results`

A run is keyed by its record's UUID: a second import of the same run changes nothing, and
a different record under a stored UUID is refused. A store that cannot be reached or
written raises StoreUnavailable (one line, the URL without its password); the transaction
is rolled back, so a run is in the store whole or not at all.
"""
import datetime
import os
import re
from dataclasses import dataclass
from pathlib import Path

from rig.errors import RigInputError, StoreUnavailable

# the store of a station with no station file and no --results: a file in the user's data
# folder ($XDG_DATA_HOME, ~/.local/share), beside no run folder in particular
DEFAULT_NAME = "results.sqlite"
# the key of PostgreSQL's advisory lock that makes schema upgrades one at a time ("rig")
SCHEMA_LOCK = 0x726967
# SQLite waits this long for another writer (another `rig test` on the station) to finish
SQLITE_BUSY_S = 60.0


def default_url():
    """The default store: a file path (a path, not a URL: any character may be in it)."""
    base = os.environ.get("XDG_DATA_HOME") or str(Path.home() / ".local" / "share")
    return str(Path(base) / "ehps-rig" / DEFAULT_NAME)


def parse_url(text, source):
    """A results store's URL (sqlite:///PATH, postgresql://USER@HOST/DB, or a plain file
    path for SQLite) as a SQLAlchemy URL with its driver, or RigInputError(source). The
    text itself is never echoed: it may hold a password."""
    from sqlalchemy.engine import URL, make_url
    from sqlalchemy.exc import ArgumentError
    if not isinstance(text, str) or not text.strip() or not text.isprintable() \
            or len(text) > 2000:
        raise RigInputError(source, "not a results store's URL (blank, or a control "
                                    "character in it)")
    if "://" not in text:
        return URL.create("sqlite+pysqlite", database=str(Path(text).expanduser().absolute()))
    try:
        url = make_url(text)
    except (ArgumentError, ValueError) as exc:
        raise RigInputError(source, f"not a database URL ({type(exc).__name__})") from None
    name = url.drivername
    if name in ("sqlite", "sqlite+pysqlite"):
        db = url.database
        if not db or db == ":memory:" or db.startswith("file:"):
            raise RigInputError(source, "an SQLite store is a file: sqlite:///PATH")
        if url.host or url.username or url.query:
            raise RigInputError(source, "an SQLite URL names a file and nothing else: "
                                        "sqlite:///RELATIVE/PATH or sqlite:////ABSOLUTE/PATH")
        return url.set(drivername="sqlite+pysqlite",
                       database=str(Path(db).expanduser().absolute()))
    if name in ("postgresql", "postgres", "postgresql+psycopg"):
        if not url.database:
            raise RigInputError(source, "a PostgreSQL URL names its database: "
                                        "postgresql://USER@HOST/DATABASE")
        if url.port is not None and not 0 < url.port < 65536:
            raise RigInputError(source, f"port {url.port} out of range")
        import importlib.util
        if importlib.util.find_spec("psycopg") is None:
            raise RigInputError(source, "a PostgreSQL store needs its driver: "
                                        "pip install 'ehps-rig[postgresql]'")
        return url.set(drivername="postgresql+psycopg")
    raise RigInputError(source, f"{name!r}: the store is a file path, sqlite:///PATH or "
                                f"postgresql://USER@HOST/DATABASE")


def check_url(text, source, create=True):
    """parse_url, and for SQLite its file: a file or none yet (create) or a store that is
    there, in a folder that is there (the default store's is made)."""
    url = parse_url(text, source)
    if url.drivername.startswith("sqlite"):
        path = Path(url.database)
        if not create and not path.exists():
            raise RigInputError(source, f"{path}: no results store there yet (`rig test` or "
                                        f"`rig results import` makes one)")
        if not create and path.is_file() and path.stat().st_size == 0:
            raise RigInputError(source, f"{path}: an empty file, not a results store yet "
                                        f"(`rig test` or `rig results import` makes one)")
        if not path.parent.is_dir():
            if url != parse_url(default_url(), "the default store"):
                raise RigInputError(source, f"{path}: folder {path.parent} does not exist")
            try:
                path.parent.mkdir(parents=True)
            except OSError as exc:
                raise RigInputError(source, f"{path.parent}: cannot create: "
                                            f"{exc.strerror}") from None
        if path.exists() and not path.is_file():
            raise RigInputError(source, f"{path} is not a file")
        if path.is_file() and path.stat().st_size:
            try:
                with open(path, "rb") as fh:
                    head = fh.read(16)
            except OSError as exc:
                raise RigInputError(source, f"{path}: {exc.strerror}") from None
            if head != b"SQLite format 3\0":
                raise RigInputError(source, f"{path}: not an SQLite database (not a results "
                                            f"store)")
    return url


def shown(url):
    """A store as it may be printed: an SQLite store by its file, a server's URL with no
    password (neither the URL's own nor a `password` in its query)."""
    if url.drivername.startswith("sqlite"):
        return url.database
    from sqlalchemy.engine import URL
    bare = URL.create("postgresql", username=url.username, host=url.host, port=url.port,
                      database=url.database,
                      query={k: v for k, v in url.query.items() if k.lower() != "password"})
    return bare.render_as_string(hide_password=False).replace("%2F", "/")


def _reason(exc):
    orig = getattr(exc, "orig", None) or exc
    text = str(orig).strip().splitlines()
    return text[0] if text else type(orig).__name__


def iso(t):
    """A stored (naive UTC) time as the rig writes times: ISO 8601, milliseconds, Z."""
    return None if t is None else t.isoformat(timespec="milliseconds") + "Z"


def jsonable(x):
    """Rows as JSON takes them: the stored times as ISO text (iso), in dicts and lists at
    any depth (strict JSON's rule for numbers is rig.strict_json's)."""
    if isinstance(x, dict):
        return {k: jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [jsonable(v) for v in x]
    if isinstance(x, datetime.datetime):
        return iso(x)
    return x


@dataclass(frozen=True)
class Filters:
    """Which runs a query is about; None: any. since/until: naive UTC datetimes; mode:
    bench or sim (a simulated plant's runs are no unit's)."""
    mode: str | None = None
    dut: str | None = None
    plan: str | None = None
    station: str | None = None
    verdict: str | None = None
    since: datetime.datetime | None = None
    until: datetime.datetime | None = None


class ResultsStore:
    def __init__(self, url, engine):
        self.url, self.engine = url, engine
        self.writer = engine.execution_options(rig_write=True)
        self.where = shown(url)

    # -- opening -------------------------------------------------------------------------
    @classmethod
    def open(cls, text, source="--results", create=True):
        """The store at a URL, its schema checked (and made or upgraded: create=True)."""
        from sqlalchemy import create_engine, event
        url = check_url(text, source, create)
        if url.drivername.startswith("sqlite"):
            engine = create_engine(url, connect_args={"timeout": SQLITE_BUSY_S})

            @event.listens_for(engine, "connect")
            def _connect(dbapi, record):
                # the driver's own transactions off: SQLAlchemy's BEGIN below is the one
                dbapi.isolation_level = None
                dbapi.execute("PRAGMA foreign_keys = ON")
                # WAL: readers (rig results) never wait for a writer (rig test)
                dbapi.execute("PRAGMA journal_mode = WAL")

            @event.listens_for(engine, "begin")
            def _begin(conn):
                # a writer takes the file's write lock at once, not half-way through its
                # transaction (where SQLite would fail it rather than wait); a reader
                # takes none
                write = conn.get_execution_options().get("rig_write")
                conn.exec_driver_sql("BEGIN IMMEDIATE" if write else "BEGIN")
        else:
            # a lock or a statement held longer than this by another station is a store
            # that is away, not a rig test that hangs after its run
            engine = create_engine(url, connect_args={
                "connect_timeout": 10,
                "options": "-c lock_timeout=30000 -c statement_timeout=120000"})
        store = cls(url, engine)
        store._check_schema(source, create)
        return store

    def close(self):
        self.engine.dispose()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def _guard(self):
        return _Guard(self.where)

    def _version(self, conn, source):
        """The schema version of the database on conn: 0 if it has none."""
        from sqlalchemy import inspect, select

        from rig.results.tables import schema_version
        names = set(inspect(conn).get_table_names())
        if "rig_schema" not in names:
            if names & {"runs", "steps", "measurements", "artifacts"}:
                raise RigInputError(source, f"{self.where}: has tables of the store's names "
                                            f"but no rig_schema: not a results store")
            return 0
        rows = conn.execute(select(schema_version.c.version)).all()
        if len(rows) != 1 or not isinstance(rows[0][0], int):
            raise RigInputError(source, f"{self.where}: its rig_schema table is not one "
                                        f"version number")
        return rows[0][0]

    def _check_schema(self, source, create=True):
        """Accept the schema, or make or upgrade it (create) in one transaction, one
        process at a time; a schema of a newer version is refused."""
        from sqlalchemy import insert, text

        from rig.results.tables import SCHEMA_VERSION, UPGRADES, schema_version

        def refuse_newer(version):
            if version > SCHEMA_VERSION:
                raise RigInputError(source, f"{self.where}: the store's schema is version "
                                            f"{version}, newer than this rig's "
                                            f"{SCHEMA_VERSION}: use a newer ehps-rig (a store "
                                            f"is never migrated down)")
        with self._guard(), self.engine.connect() as conn:
            version = self._version(conn, source)
        refuse_newer(version)
        if version == SCHEMA_VERSION:
            return
        if not create:
            raise RigInputError(source, f"{self.where}: not a results store yet (no "
                                        f"rig_schema): `rig test` or `rig results import` "
                                        f"makes one")
        with self._guard(), self.writer.begin() as conn:
            if conn.dialect.name == "postgresql":
                conn.execute(text("SELECT pg_advisory_xact_lock(:k)"), {"k": SCHEMA_LOCK})
            version = self._version(conn, source)         # again, under the lock
            refuse_newer(version)
            if version == SCHEMA_VERSION:
                return                                    # another process made it
            for v in range(version + 1, SCHEMA_VERSION + 1):
                UPGRADES[v](conn)
            conn.execute(schema_version.delete())
            conn.execute(insert(schema_version).values(
                version=SCHEMA_VERSION, software=_software(), changed_utc=_now()))

    # -- writing -------------------------------------------------------------------------
    def add(self, folder, source=None, hashed=None):
        """Import one run's folder (validated: rig.results.record_in; hashed: as
        read_run_folder takes it). True if it was added, False if the store had it
        already."""
        from rig.results.record_in import read_run_folder
        folder = Path(folder).absolute()
        rec, sha, arts = read_run_folder(folder, hashed)
        return self.add_records([(rec, sha, arts, folder,
                                  source or str(folder / "record.json"))])[0]

    def add_records(self, items, sweeps=None):
        """Add validated records ([(rig.results.record_in.RecordIn, record.json's SHA-256,
        artifact rows, folder, source)]) and sweeps (read_sweep_folder's) in one
        transaction: all or none. [True if added, False if the store had it] per item; a
        different record under a stored UUID refuses them all. With sweeps: (that list,
        [rows added per sweep])."""
        from sqlalchemy import insert, select

        from rig.results.record_in import run_rows
        from rig.results.tables import artifacts, measurements, runs, steps
        added, rows_added = [], []
        with self._guard(), self.writer.begin() as conn:
            for sweep in sweeps or ():
                rows_added.append(_add_sweep_rows(conn, *sweep))
            for rec, sha, artifact_rows, folder, source in items:
                run, step_rows, meas = run_rows(rec, sha, folder, _now())
                if conn.execute(_insert_new(conn, runs, run)).first() is None:
                    old = conn.execute(select(runs.c.record_sha256)
                                       .where(runs.c.run_id == rec.run_id)).scalar_one()
                    if old != sha:
                        raise RigInputError(source, f"run {rec.run_id} is in the store with "
                                                    f"a different record: this one was "
                                                    f"changed (nothing imported)")
                    added.append(False)
                    continue
                if step_rows:
                    conn.execute(insert(steps), step_rows)
                if meas:
                    conn.execute(insert(measurements), meas)
                if artifact_rows:
                    conn.execute(insert(artifacts), [dict(a, run_id=rec.run_id)
                                                     for a in artifact_rows])
                added.append(True)
        return added if sweeps is None else (added, rows_added)

    def add_sweep(self, folder, station, source=None):
        """Import a sweep's folder (rig sweep): its rows, checked against its sweep file
        as a resume checks them. The number of rows added (0: the store had them all; a
        resumed sweep imported again adds its new rows)."""
        return self.add_records([], [read_sweep_folder(folder, station)])[1][0]

    # -- reading -------------------------------------------------------------------------
    def _where(self, f):
        from rig.results.tables import runs
        c = runs.c
        out = []
        for col, v in ((c.dut, f.dut), (c.plan_name, f.plan), (c.station, f.station),
                       (c.verdict, f.verdict), (c.mode, f.mode)):
            if v is not None:
                out.append(col == v)
        if f.since is not None:
            out.append(c.start_utc >= f.since)
        if f.until is not None:
            out.append(c.start_utc < f.until)
        return out

    def runs(self, f=Filters(), limit=50):
        """The runs that match, newest first, each with its attempt at its plan (1: the
        unit's first run of that plan)."""
        from sqlalchemy import and_, func, or_, select

        from rig.results.tables import runs
        r2 = runs.alias("earlier")
        attempt = (select(func.count()).select_from(r2)
                   .where(r2.c.dut == runs.c.dut, r2.c.plan_name == runs.c.plan_name,
                          or_(r2.c.start_utc < runs.c.start_utc,
                              and_(r2.c.start_utc == runs.c.start_utc,
                                   r2.c.run_id <= runs.c.run_id)))
                   .scalar_subquery().label("attempt"))
        q = (select(runs.c.run_id, runs.c.start_utc, runs.c.end_utc, runs.c.dut,
                    runs.c.plan_name, runs.c.station, runs.c.operator, runs.c.mode,
                    runs.c.verdict, runs.c.deviation, runs.c.rework, runs.c.folder, attempt)
             .where(*self._where(f)).order_by(runs.c.start_utc.desc(), runs.c.run_id.desc()))
        if limit:
            q = q.limit(limit)
        with self._guard(), self.engine.connect() as conn:
            return [dict(r._mapping) for r in conn.execute(q)]

    def find(self, prefix, source="RUN"):
        """The one run whose UUID starts with prefix (8 characters or more)."""
        from sqlalchemy import select

        from rig.results.tables import runs
        prefix = prefix.lower() if isinstance(prefix, str) else prefix
        if not isinstance(prefix, str) or not re.fullmatch(r"[0-9a-f-]{8,36}", prefix):
            raise RigInputError(source, f"{prefix!r}: a run's UUID (hex digits and -), or "
                                        f"its first 8 or more characters")
        with self._guard(), self.engine.connect() as conn:
            ids = conn.execute(select(runs.c.run_id).where(runs.c.run_id.startswith(prefix))
                               .limit(3)).scalars().all()
        if not ids:
            raise RigInputError(source, f"{prefix}: no such run in {self.where}")
        if len(ids) > 1:
            raise RigInputError(source, f"{prefix}: more than one run starts so; give more of "
                                        f"its UUID")
        return ids[0]

    def run(self, run_id):
        """One run whole: its row, steps, measurements, files, and every run of its unit
        (its history: earlier tests, retests after rework)."""
        from sqlalchemy import select

        from rig.results.tables import artifacts, measurements, runs, steps
        with self._guard(), self.engine.connect() as conn:
            row = dict(conn.execute(select(runs).where(runs.c.run_id == run_id)).one()._mapping)
            row["steps"] = [dict(s._mapping) for s in conn.execute(
                select(steps).where(steps.c.run_id == run_id).order_by(steps.c.step))]
            ms = [dict(m._mapping) for m in conn.execute(
                select(measurements).where(measurements.c.run_id == run_id)
                .order_by(measurements.c.step, measurements.c.item))]
            for s in row["steps"]:
                s["measures"] = [m for m in ms if m["step"] == s["step"]]
            row["artifacts"] = [dict(a._mapping) for a in conn.execute(
                select(artifacts).where(artifacts.c.run_id == run_id)
                .order_by(artifacts.c.path))]
            row["history"] = [dict(h._mapping) for h in conn.execute(
                select(runs.c.run_id, runs.c.start_utc, runs.c.plan_name, runs.c.station,
                       runs.c.verdict, runs.c.rework)
                .where(runs.c.dut == row["dut"])
                .order_by(runs.c.start_utc, runs.c.run_id))]
        return row

    def yield_rows(self, f=Filters()):
        """Every run of the units and plans in question (dut, plan), oldest first: a yield
        needs each unit's whole history, whatever window its first run is in."""
        from sqlalchemy import select

        from rig.results.tables import runs
        c = runs.c
        q = select(c.run_id, c.dut, c.plan_name, c.station, c.mode, c.start_utc, c.verdict,
                   c.failed_measures, c.deviation).where(
            *self._where(Filters(dut=f.dut, plan=f.plan, mode=f.mode)))
        with self._guard(), self.engine.connect() as conn:
            return [dict(r._mapping) for r in conn.execute(q.order_by(c.start_utc, c.run_id))]

    def trend_rows(self, measure, f=Filters(), step=None):
        """Every measurement of that name in runs that match, oldest first, with its run's
        unit, time and limits."""
        from sqlalchemy import select

        from rig.results.tables import measurements, runs, steps
        m = measurements.c
        q = (select(runs.c.run_id, runs.c.start_utc, runs.c.dut, runs.c.plan_name,
                    runs.c.plan_sha256, runs.c.station, steps.c.name.label("step_name"),
                    m.value, m.value_text, m.unit, m.limit_lo, m.limit_hi, m.limit_equals,
                    m.limit_text, m.outcome)
             .select_from(measurements.join(runs, runs.c.run_id == m.run_id)
                          .join(steps, (steps.c.run_id == m.run_id) & (steps.c.step == m.step)))
             # judged values of valid steps: a step that erred (an invalid test) or was
             # cut short vouches for none of its values
             .where(m.name == measure, m.outcome.in_(("pass", "fail")),
                    steps.c.outcome.in_(("pass", "fail")), *self._where(f)))
        if step is not None:
            q = q.where(steps.c.name == step)
        with self._guard(), self.engine.connect() as conn:
            return [dict(r._mapping) for r in conn.execute(
                q.order_by(runs.c.start_utc, runs.c.run_id, m.step, m.item))]

    def export_rows(self, f=Filters()):
        """One row per measurement of the runs that match (and one per run without any),
        oldest first: what a spreadsheet or a notebook reads."""
        from sqlalchemy import select

        from rig.results.tables import measurements, runs, steps
        m = measurements.c
        j = runs.outerjoin(measurements, runs.c.run_id == m.run_id).outerjoin(
            steps, (steps.c.run_id == m.run_id) & (steps.c.step == m.step))
        q = (select(runs.c.run_id, runs.c.start_utc, runs.c.end_utc, runs.c.dut,
                    runs.c.plan_name, runs.c.plan_sha256, runs.c.station, runs.c.operator,
                    runs.c.mode, runs.c.verdict, runs.c.deviation, runs.c.rework,
                    steps.c.name.label("step"), steps.c.outcome.label("step_outcome"),
                    m.name.label("measurement"), m.value, m.value_text, m.unit, m.limit_lo,
                    m.limit_hi, m.limit_equals, m.outcome.label("measurement_outcome"))
             .select_from(j).where(*self._where(f))
             .order_by(runs.c.start_utc, runs.c.run_id, m.step, m.item))
        with self._guard(), self.engine.connect() as conn:
            return [dict(r._mapping) for r in conn.execute(q)]

    def measurement_names(self):
        """Every measurement name in the store, sorted."""
        from sqlalchemy import select

        from rig.results.tables import measurements
        with self._guard(), self.engine.connect() as conn:
            return list(conn.execute(select(measurements.c.name).distinct()
                                     .order_by(measurements.c.name)).scalars())

    def sweeps(self):
        """Every sweep in the store, newest first, with its runs counted by status."""
        from sqlalchemy import func, select

        from rig.results.tables import sweep_runs, sweeps
        q = (select(sweeps.c.sweep_id, sweeps.c.name, sweeps.c.start_utc, sweeps.c.station,
                    sweeps.c.folder, sweep_runs.c.status, func.count().label("n"))
             .select_from(sweeps.outerjoin(sweep_runs,
                                           sweep_runs.c.sweep_id == sweeps.c.sweep_id))
             .group_by(sweeps.c.sweep_id, sweeps.c.name, sweeps.c.start_utc,
                       sweeps.c.station, sweeps.c.folder, sweep_runs.c.status))
        out = {}
        with self._guard(), self.engine.connect() as conn:
            for r in conn.execute(q):
                row = out.setdefault(r.sweep_id, {
                    "sweep_id": r.sweep_id, "name": r.name, "start_utc": r.start_utc,
                    "station": r.station, "folder": r.folder,
                    "runs": {"passed": 0, "failed": 0, "error": 0}})
                if r.status is not None:
                    row["runs"][r.status] = r.n
        return sorted(out.values(), key=lambda x: x["start_utc"], reverse=True)

    def sweep_rows(self, sweep_id):
        """A sweep's runs in plan order, each with its measures {name: (value, verdict)}."""
        from sqlalchemy import select

        from rig.results.tables import sweep_measures, sweep_runs
        with self._guard(), self.engine.connect() as conn:
            rows = [dict(r._mapping) for r in conn.execute(
                select(sweep_runs).where(sweep_runs.c.sweep_id == sweep_id)
                .order_by(sweep_runs.c.run_index))]
            by = {r["run_index"]: r for r in rows}
            for r in rows:
                r["measures"] = {}
            for m in conn.execute(select(sweep_measures)
                                  .where(sweep_measures.c.sweep_id == sweep_id)):
                by[m.run_index]["measures"][m.name] = {
                    "value": m.value if m.value is not None else m.value_text,
                    "verdict": m.verdict}
        return rows

    def count(self):
        from sqlalchemy import func, select

        from rig.results.tables import runs
        with self._guard(), self.engine.connect() as conn:
            return conn.execute(select(func.count()).select_from(runs)).scalar_one()


def read_sweep_folder(folder, station):
    """(sweep row, [run rows], [measure rows]) of a sweep's folder: its identity
    (sweep.json), its file (the same as when it ran: its SHA-256) and every row of its
    results.jsonl read as `rig sweep --resume` reads them."""
    import json

    from rig.provenance import installed_version
    from rig.results.record_in import file_sha256, utc
    from rig.studies.sweep_file import load_sweep
    from rig.studies.sweep_results import IDENTITY, read_identity, read_rows
    folder = Path(folder).absolute()
    ident = read_identity(folder)
    file = Path(ident["file"])
    where = folder / IDENTITY
    try:
        sha = file_sha256(file)[0]
    except OSError:
        raise RigInputError(where, f"its sweep file {file} is gone: its rows cannot be "
                                   f"checked") from None
    if sha != ident["file_sha256"]:
        raise RigInputError(where, f"{file} changed since the sweep ran: its rows cannot be "
                                   f"checked against it")
    sw, plan = load_sweep(file)
    got = read_rows(folder, plan, sw.measures)
    sweep = {"sweep_id": ident["sweep_id"], "name": sw.name, "file": str(file),
             "file_sha256": sha, "start_utc": utc(ident["start_utc"], where, "start_utc"),
             "limits": json.dumps({k: v.model_dump(exclude_none=True)
                                   for k, v in sw.limits.items()}),
             "station": station,
             "software_version": (installed_version() or "not installed")[:32],
             "folder": str(folder)}
    runs_, meas = [], []
    for spec in plan:
        r = got.get(spec["id"])
        if r is None:
            continue                                 # not run yet (a sweep to resume)
        runs_.append({"sweep_id": ident["sweep_id"], "run_index": r["index"],
                      "case_id": r["id"], "case": str(r["case"]), "scenario": r["scenario"],
                      "grid": json.dumps(r["grid"]), "overrides": json.dumps(r["overrides"]),
                      "status": r["status"], "reason": r["reason"],
                      "wall_s": r.get("wall_s"), "log": r["log"]})
        for name in sw.measures:
            v = r["measures"].get(name)
            numeric = isinstance(v, (int, float)) and not isinstance(v, bool)
            meas.append({"sweep_id": ident["sweep_id"], "run_index": r["index"], "name": name,
                         "value": float(v) if numeric else None,
                         "value_text": None if numeric or v is None else str(v)[:80],
                         "verdict": r["verdicts"].get(name)})
    return sweep, runs_, meas


def _add_sweep_rows(conn, sweep, run_rows, measure_rows):
    """A sweep's rows, each skipped if the store has it: the number of runs added."""
    from rig.results.tables import sweep_measures, sweep_runs, sweeps
    conn.execute(_insert_new(conn, sweeps, sweep))
    n = 0
    for r in run_rows:
        n += conn.execute(_insert_new(conn, sweep_runs, r)).first() is not None
    for m in measure_rows:
        conn.execute(_insert_new(conn, sweep_measures, m))
    return n


def _insert_new(conn, table, row):
    """INSERT of a row that is skipped if its key is there (returning the key if not)."""
    if conn.dialect.name == "postgresql":
        from sqlalchemy.dialects.postgresql import insert
    else:
        from sqlalchemy.dialects.sqlite import insert
    key = [c.name for c in table.primary_key.columns]
    return (insert(table).values(row).on_conflict_do_nothing(index_elements=key)
            .returning(*table.primary_key.columns))


class _Guard:
    """A database error as StoreUnavailable (the transaction is rolled back already)."""

    def __init__(self, where):
        self.where = where

    def __enter__(self):
        return self

    def __exit__(self, typ, exc, tb):
        from sqlalchemy.exc import SQLAlchemyError
        if exc is not None and isinstance(exc, SQLAlchemyError | OSError):
            reason = _reason(exc)
            if "file is not a database" in reason:
                raise RigInputError(self.where, "not an SQLite database (not a results "
                                                "store)") from None
            raise StoreUnavailable(self.where, reason) from exc
        return False


def _now():
    return datetime.datetime.now(datetime.UTC).replace(tzinfo=None)


def _software():
    from rig.provenance import installed_version
    return f"ehps-rig {installed_version() or '(not installed)'}"
