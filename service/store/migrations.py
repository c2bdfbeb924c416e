"""Numbered schema migrations, after QCoDeS' ``db_upgrades``.

``MIGRATIONS[n - 1]`` takes a database from schema version ``n - 1`` to ``n``;
the ``schema_version`` table records every applied version with its time. A
released migration is never edited: it holds its own DDL, frozen at its
version, while ``schema.py`` describes the current tables.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Final

from sqlalchemy import (
    JSON,
    Column,
    Double,
    Engine,
    ForeignKey,
    ForeignKeyConstraint,
    Index,
    Integer,
    MetaData,
    String,
    Table,
    UniqueConstraint,
    func,
    insert,
    inspect,
    select,
)
from sqlalchemy.engine import Connection

from turncal.service.store.schema import begin_write, utc_now

Migration = Callable[[Connection], None]

schema_version = Table(
    "schema_version",
    MetaData(),
    Column("version", Integer, primary_key=True, autoincrement=False),
    Column("applied_at", String, nullable=False),
)


class SchemaVersionError(Exception):
    """The database was written by a newer turncal than this one."""


def _v1_initial(conn: Connection) -> None:
    """Create units, runs, run slots, windows, calibrations and active pointers."""
    md = MetaData()
    Table(
        "units",
        md,
        Column("serial", String, primary_key=True),
        Column("part", String, nullable=False),
        Column("lot", String, nullable=False),
        Column("created_at", String, nullable=False),
        Index("ix_units_lot", "lot"),
    )
    Table(
        "runs",
        md,
        Column("id", Integer, primary_key=True, autoincrement=True),
        Column("station", String, nullable=False),
        Column("status", String, nullable=False),
        Column("profiles", JSON, nullable=False),
        Column("profile_hash", String, nullable=False),
        Column("config", JSON, nullable=False),
        Column("created_at", String, nullable=False),
        *(
            Column(name, String)
            for name in ("started_at", "ended_at", "reason", "raw_path", "raw_sha256")
        ),
        Index("ix_runs_station_status", "station", "status"),
        sqlite_autoincrement=True,
    )
    Table(
        "run_slots",
        md,
        Column("run_id", Integer, ForeignKey("runs.id"), primary_key=True),
        Column("slot", Integer, primary_key=True),
        Column("serial", String, ForeignKey("units.serial"), nullable=False),
        Column("lot", String, nullable=False),
        Column("part", String, nullable=False),
        UniqueConstraint("run_id", "serial"),
    )
    vectors = (
        "measured_specific_force",
        "measured_angular_rate",
        "specific_force_std",
        "angular_rate_std",
        "specific_force_standard_error",
        "angular_rate_standard_error",
        "reference_specific_force",
        "reference_angular_rate",
        "reference_rate_sigma",
        "start_position_deg",
        "mean_rate_deg_s",
    )
    Table(
        "windows",
        md,
        Column("id", Integer, primary_key=True, autoincrement=True),
        *(Column(name, Integer, nullable=False) for name in ("run_id", "slot", "sequence")),
        Column("profile", String, nullable=False),
        Column("step_index", Integer, nullable=False),
        Column("kind", String, nullable=False),
        Column("sample_count", Integer, nullable=False),
        Column("duration_s", Double, nullable=False),
        *(Column(name, JSON, nullable=False) for name in vectors),
        *(
            Column(name, Double, nullable=False)
            for name in ("temperature_c", "time_offset_s", "time_offset_sigma_s")
        ),
        *(Column(name, Integer, nullable=False) for name in ("rejected_frames", "lost_samples")),
        ForeignKeyConstraint(["run_id", "slot"], ["run_slots.run_id", "run_slots.slot"]),
        UniqueConstraint("run_id", "slot", "sequence"),
        sqlite_autoincrement=True,
    )
    Table(
        "calibrations",
        md,
        Column("id", Integer, primary_key=True, autoincrement=True),
        Column("serial", String, ForeignKey("units.serial"), nullable=False),
        Column("version", Integer, nullable=False),
        Column("run_id", Integer, ForeignKey("runs.id"), nullable=False),
        Column("solver_version", String, nullable=False),
        Column("profile_hash", String, nullable=False),
        *(
            Column(name, JSON, nullable=False)
            for name in ("params", "residual_rms", "condition", "window_ids")
        ),
        Column("created_at", String, nullable=False),
        UniqueConstraint("serial", "version"),
        sqlite_autoincrement=True,
    )
    Table(
        "active_calibrations",
        md,
        Column("serial", String, ForeignKey("units.serial"), primary_key=True),
        Column("calibration_id", Integer, ForeignKey("calibrations.id"), nullable=False),
    )
    md.create_all(conn)
    # Committed windows and calibrations are never rewritten. Only SQLite gets
    # triggers for it here: other backends need their own trigger dialect
    # (PL/pgSQL functions on PostgreSQL), to be added with the first such backend.
    if conn.dialect.name == "sqlite":
        for table in ("windows", "calibrations"):
            for action in ("UPDATE", "DELETE"):
                conn.exec_driver_sql(
                    f"CREATE TRIGGER {table}_immutable_{action.lower()} "
                    f"BEFORE {action} ON {table} "
                    f"BEGIN SELECT RAISE(ABORT, '{table} are immutable'); END"
                )


def _v2_window_time_and_bias_drift(conn: Connection) -> None:
    """Windows record their mean sample time; calibrations their estimated bias drift.

    Both columns are nullable: windows and calibrations stored before this
    version have neither, and they are never rewritten.
    """
    double, json = (kind().compile(dialect=conn.dialect) for kind in (Double, JSON))
    conn.exec_driver_sql(f"ALTER TABLE windows ADD COLUMN sample_time_s {double}")
    conn.exec_driver_sql(f"ALTER TABLE calibrations ADD COLUMN bias_drift {json}")


def _v3_station_service(conn: Connection) -> None:
    """The station service: API keys, an audit log, a run journal, idempotent starts,
    per-slot status, calibration verdicts and reviews.

    The audit log, the journal and the reviews are append-only (SQLite triggers,
    as for windows and calibrations).
    """
    md = MetaData()
    # The existing tables that the new ones refer to, as far as the foreign keys need them.
    Table("runs", md, Column("id", Integer, primary_key=True))
    Table("calibrations", md, Column("id", Integer, primary_key=True))
    new_tables = (
        "api_keys",
        "audit_log",
        "run_events",
        "idempotency_keys",
        "calibration_reviews",
    )
    Table(
        "api_keys",
        md,
        Column("id", Integer, primary_key=True, autoincrement=True),
        Column("name", String, nullable=False),
        Column("role", String, nullable=False),
        Column("prefix", String, nullable=False, unique=True),
        Column("key_hash", String, nullable=False),
        Column("created_at", String, nullable=False),
        Column("revoked_at", String),
        sqlite_autoincrement=True,
    )
    Table(
        "audit_log",
        md,
        Column("id", Integer, primary_key=True, autoincrement=True),
        Column("at", String, nullable=False),
        Column("actor", String, nullable=False),
        Column("key_id", Integer),
        Column("role", String),
        Column("method", String, nullable=False),
        Column("path", String, nullable=False),
        Column("status", Integer, nullable=False),
        Column("detail", JSON),
        sqlite_autoincrement=True,
    )
    Table(
        "run_events",
        md,
        Column("id", Integer, primary_key=True, autoincrement=True),
        Column("run_id", Integer, ForeignKey("runs.id"), nullable=False),
        Column("at", String, nullable=False),
        Column("kind", String, nullable=False),
        Column("data", JSON, nullable=False),
        Index("ix_run_events_run", "run_id"),
        sqlite_autoincrement=True,
    )
    Table(
        "idempotency_keys",
        md,
        Column("key", String, primary_key=True),
        Column("request_hash", String, nullable=False),
        Column("run_id", Integer, ForeignKey("runs.id"), nullable=False),
        Column("created_at", String, nullable=False),
    )
    Table(
        "calibration_reviews",
        md,
        Column("id", Integer, primary_key=True, autoincrement=True),
        Column("calibration_id", Integer, ForeignKey("calibrations.id"), nullable=False),
        Column("action", String, nullable=False),
        Column("actor", String, nullable=False),
        Column("reason", String),
        Column("at", String, nullable=False),
        sqlite_autoincrement=True,
    )
    md.create_all(conn, tables=[md.tables[name] for name in new_tables])
    json, string, integer = (
        kind().compile(dialect=conn.dialect) for kind in (JSON, String, Integer)
    )
    conn.exec_driver_sql(
        f"ALTER TABLE run_slots ADD COLUMN status {string} NOT NULL DEFAULT 'pending'"
    )
    conn.exec_driver_sql(f"ALTER TABLE run_slots ADD COLUMN reason {string}")
    conn.exec_driver_sql(f"ALTER TABLE runs ADD COLUMN request {json}")
    conn.exec_driver_sql(f"ALTER TABLE runs ADD COLUMN created_by {string}")
    conn.exec_driver_sql(f"ALTER TABLE calibrations ADD COLUMN part {string}")
    conn.exec_driver_sql(f"ALTER TABLE calibrations ADD COLUMN limits_version {integer}")
    conn.exec_driver_sql(f"ALTER TABLE calibrations ADD COLUMN passed {integer}")
    conn.exec_driver_sql(f"ALTER TABLE calibrations ADD COLUMN failures {json}")
    if conn.dialect.name == "sqlite":
        for table in ("audit_log", "run_events", "calibration_reviews"):
            for action in ("UPDATE", "DELETE"):
                conn.exec_driver_sql(
                    f"CREATE TRIGGER {table}_append_only_{action.lower()} "
                    f"BEFORE {action} ON {table} "
                    f"BEGIN SELECT RAISE(ABORT, '{table} is append-only'); END"
                )


def _v4_samples_mode(conn: Connection) -> None:
    """Rate windows keep their centred per-sample moments; calibrations their solver mode.

    Both nullable: windows stored before have only their means (the samples mode
    uses those as they are), and calibrations before were all of the windows mode.
    """
    string, json = (kind().compile(dialect=conn.dialect) for kind in (String, JSON))
    conn.exec_driver_sql(f"ALTER TABLE windows ADD COLUMN rate_moments {json}")
    conn.exec_driver_sql(f"ALTER TABLE calibrations ADD COLUMN solver_mode {string}")


def _v5_lever_arm(conn: Connection) -> None:
    """Rate windows keep their accelerometer moments; calibrations the lever-arm error the
    samples mode estimated from them. Both nullable: stored before, there were none."""
    json = JSON().compile(dialect=conn.dialect)
    conn.exec_driver_sql(f"ALTER TABLE windows ADD COLUMN force_moments {json}")
    conn.exec_driver_sql(f"ALTER TABLE calibrations ADD COLUMN lever_arm_error {json}")


def _v6_webhooks(conn: Connection) -> None:
    """Each webhook's delivery cursor: the journal event id it has been delivered up to."""
    md = MetaData()
    Table(
        "webhook_cursors",
        md,
        Column("name", String, primary_key=True),
        Column("delivered_event_id", Integer, nullable=False),
        Column("updated_at", String, nullable=False),
    )
    md.create_all(conn)


def _v7_calibrations_by_run(conn: Connection) -> None:
    """An index of calibrations by run: a page of runs finds its calibrations without a
    scan of every version (100,000 runs: 0.29 s a page of 100 without it)."""
    conn.exec_driver_sql("CREATE INDEX ix_calibrations_run ON calibrations (run_id)")


MIGRATIONS: Final[tuple[Migration, ...]] = (
    _v1_initial,
    _v2_window_time_and_bias_drift,
    _v3_station_service,
    _v4_samples_mode,
    _v5_lever_arm,
    _v6_webhooks,
    _v7_calibrations_by_run,
)
SCHEMA_VERSION: Final = len(MIGRATIONS)


def current_version(conn: Connection) -> int:
    """The highest applied schema version; 0 for a database without one."""
    if not inspect(conn).has_table(schema_version.name):
        return 0
    return int(
        conn.execute(select(func.coalesce(func.max(schema_version.c.version), 0))).scalar_one()
    )


def upgrade(engine: Engine) -> int:
    """Apply the missing migrations in order, one transaction each; return the version.

    Raises SchemaVersionError, without touching the database, if it is newer
    than this code. Each step re-reads the version under the write lock, so
    concurrent openers of a fresh SQLite database do not race.
    """
    while True:
        with begin_write(engine) as conn:
            schema_version.create(conn, checkfirst=True)
            version = current_version(conn)
            if version > SCHEMA_VERSION:
                raise SchemaVersionError(
                    f"database schema version {version} is newer than this turncal "
                    f"supports ({SCHEMA_VERSION}); upgrade turncal"
                )
            if version == SCHEMA_VERSION:
                return version
            MIGRATIONS[version](conn)
            conn.execute(insert(schema_version).values(version=version + 1, applied_at=utc_now()))
