"""The results store's tables (SQLAlchemy Core), their schema version and the upgrades
from each earlier version.

One row per test run (keyed by the run's UUID, the record's `run_id`), one per step, one per
measurement and one per file of the run's folder. Times are UTC, stored without a zone (the
two engines store zones differently; the store never holds any other time). The plan's
limits are stored with each measurement, so a limit changed between runs of one plan is in
the data (`rig results trend` draws it as a step of the band).
"""
from sqlalchemy import (
    BigInteger,
    Boolean,
    Column,
    DateTime,
    Float,
    ForeignKey,
    Index,
    Integer,
    MetaData,
    String,
    Table,
    Text,
)

# the version of the schema this software writes; a store of a newer one is refused (it is
# never migrated down), an older one is upgraded by UPGRADES in one transaction
SCHEMA_VERSION = 2

metadata = MetaData()

schema_version = Table(
    "rig_schema", metadata,
    Column("version", Integer, nullable=False),
    Column("software", String(64), nullable=False),   # the ehps-rig that made or upgraded it
    Column("changed_utc", DateTime, nullable=False),
)

runs = Table(
    "runs", metadata,
    Column("run_id", String(36), primary_key=True),
    Column("record_sha256", String(64), nullable=False),   # record.json as imported
    Column("dut", String(64), nullable=False),
    Column("plan_name", String(80), nullable=False),
    Column("plan_sha256", String(64), nullable=False),
    Column("article", String(80), nullable=False),
    Column("mode", String(8), nullable=False),              # bench | sim
    Column("station", String(64), nullable=False),
    Column("operator", String(64), nullable=False),
    Column("software_version", String(32), nullable=False),
    Column("software_commit", String(40)),
    Column("software_dirty", Boolean),
    Column("start_utc", DateTime, nullable=False),
    Column("end_utc", DateTime, nullable=False),
    Column("verdict", String(8), nullable=False),
    # measures out of their limits: an aborted run's failures still count against the unit
    Column("failed_measures", Integer, nullable=False),
    Column("deviation", Text),               # the run's reason for loosened safety settings
    Column("loosened", Text),                # what it loosened (JSON list), or null
    Column("overrides", Text, nullable=False),              # the run's --set (JSON list)
    Column("rework", Text),                  # why the unit came back (rig test --rework)
    Column("folder", Text, nullable=False),  # where the run's folder was when imported
    Column("imported_utc", DateTime, nullable=False),
)
Index("runs_dut_start", runs.c.dut, runs.c.start_utc)
Index("runs_plan_start", runs.c.plan_name, runs.c.start_utc)
Index("runs_station_start", runs.c.station, runs.c.start_utc)
Index("runs_start", runs.c.start_utc)
Index("runs_verdict_start", runs.c.verdict, runs.c.start_utc)

steps = Table(
    "steps", metadata,
    Column("run_id", String(36), ForeignKey("runs.run_id", ondelete="CASCADE"),
           primary_key=True),
    Column("step", Integer, primary_key=True),             # 0-based, the plan's order
    Column("name", String(80), nullable=False),
    Column("kind", String(16), nullable=False),
    Column("outcome", String(8), nullable=False),
    Column("reason", Text, nullable=False),
    Column("start_utc", DateTime),
    Column("end_utc", DateTime),
    Column("final_state", String(16)),
    Column("log", Text),
    # the step's loop health (rig.bench.record.loop_health), null for a step that did not run
    Column("cycles", Integer),
    Column("skipped", Integer),
    Column("skipped_percent", Float),
    Column("lateness_p99_s", Float),
    Column("compute_p99_s", Float),
    Column("lost_frames", Integer),
    Column("faults_by_kind", Text),          # JSON object
)

measurements = Table(
    "measurements", metadata,
    Column("run_id", String(36), ForeignKey("runs.run_id", ondelete="CASCADE"),
           primary_key=True),
    Column("step", Integer, primary_key=True),
    Column("item", Integer, primary_key=True),             # 0-based within its step
    Column("name", String(80), nullable=False),
    Column("measure", String(80), nullable=False),
    Column("value", Float),                  # a numeric measure's value (null: not had)
    Column("value_text", String(80)),        # a text measure's value (final_state, ...)
    Column("unit", String(16)),
    Column("limit_lo", Float),
    Column("limit_hi", Float),
    Column("limit_equals", String(80)),
    Column("limit_text", String(120), nullable=False),
    Column("outcome", String(8), nullable=False),
    Column("reason", Text),
)
Index("measurements_name", measurements.c.name, measurements.c.run_id)

artifacts = Table(
    "artifacts", metadata,
    Column("run_id", String(36), ForeignKey("runs.run_id", ondelete="CASCADE"),
           primary_key=True),
    Column("path", String(255), primary_key=True),         # relative to the run's folder
    Column("sha256", String(64), nullable=False),
    Column("bytes", BigInteger, nullable=False),
)


# version 2: a sweep's runs (rig sweep --results): one row per sweep, keyed by the UUID in
# its folder's sweep.json, one per run of its plan and one per measure of each
sweeps = Table(
    "sweeps", metadata,
    Column("sweep_id", String(36), primary_key=True),
    Column("name", Text, nullable=False),
    Column("file", Text, nullable=False),
    Column("file_sha256", String(64), nullable=False),
    Column("limits", Text, nullable=False),          # the sweep's [limits] (JSON)
    Column("start_utc", DateTime, nullable=False),
    Column("station", String(64), nullable=False),
    Column("software_version", String(32), nullable=False),
    Column("folder", Text, nullable=False),
)

sweep_runs = Table(
    "sweep_runs", metadata,
    Column("sweep_id", String(36), ForeignKey("sweeps.sweep_id", ondelete="CASCADE"),
           primary_key=True),
    Column("run_index", Integer, primary_key=True),  # the run's place in its plan
    Column("case_id", String(64), nullable=False),   # the run's id (its overrides' hash)
    Column("case", Text, nullable=False),
    Column("scenario", Text, nullable=False),
    Column("grid", Text, nullable=False),            # JSON
    Column("overrides", Text, nullable=False),       # JSON
    Column("status", String(8), nullable=False),     # passed | failed | error
    Column("reason", Text, nullable=False),
    Column("wall_s", Float),
    Column("log", Text),
)

sweep_measures = Table(
    "sweep_measures", metadata,
    Column("sweep_id", String(36), primary_key=True),
    Column("run_index", Integer, primary_key=True),
    Column("name", String(80), primary_key=True),
    Column("value", Float),
    Column("value_text", String(80)),
    Column("verdict", Boolean),                      # against the sweep's limit; null: none
)
Index("sweep_measures_name", sweep_measures.c.name)

V1_TABLES = (schema_version, runs, steps, measurements, artifacts)
V2_TABLES = (sweeps, sweep_runs, sweep_measures)


def create_v1(conn):
    metadata.create_all(conn, tables=list(V1_TABLES))


def add_sweeps(conn):
    metadata.create_all(conn, tables=list(V2_TABLES))


# UPGRADES[n](conn) takes a store of version n - 1 to version n (0: an empty database); each
# runs in the transaction that writes the new version
UPGRADES = {1: create_v1, 2: add_sweeps}
assert sorted(UPGRADES) == list(range(1, SCHEMA_VERSION + 1))
