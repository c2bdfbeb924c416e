"""Current table layout and the engine setup shared by the migrations and the store.

The tables here describe the schema at ``SCHEMA_VERSION`` and are what the store
queries. The migrations carry their own frozen DDL; a test keeps the two equal.
Timestamps are UTC ISO-8601 strings; 3-vectors are JSON arrays of floats.
"""

from __future__ import annotations

import sqlite3
from collections.abc import Iterator
from contextlib import contextmanager
from datetime import UTC, datetime
from typing import Any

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
    create_engine,
    event,
)
from sqlalchemy.engine import URL, Connection

BUSY_TIMEOUT_MS = 10_000

# Execution option marking a connection whose transactions will write.
_WRITE_OPTION = "turncal_write"

metadata = MetaData()

units = Table(
    "units",
    metadata,
    Column("serial", String, primary_key=True),
    Column("part", String, nullable=False),
    Column("lot", String, nullable=False),
    Column("created_at", String, nullable=False),
    Index("ix_units_lot", "lot"),
)

runs = Table(
    "runs",
    metadata,
    Column("id", Integer, primary_key=True, autoincrement=True),
    Column("station", String, nullable=False),
    Column("status", String, nullable=False),
    Column("profiles", JSON, nullable=False),
    Column("profile_hash", String, nullable=False),
    Column("config", JSON, nullable=False),
    Column("created_at", String, nullable=False),
    Column("started_at", String),
    Column("ended_at", String),
    Column("reason", String),
    Column("raw_path", String),
    Column("raw_sha256", String),
    Column("request", JSON),
    Column("created_by", String),
    Index("ix_runs_station_status", "station", "status"),
    sqlite_autoincrement=True,
)

run_slots = Table(
    "run_slots",
    metadata,
    Column("run_id", Integer, ForeignKey("runs.id"), primary_key=True),
    Column("slot", Integer, primary_key=True),
    Column("serial", String, ForeignKey("units.serial"), nullable=False),
    Column("lot", String, nullable=False),
    Column("part", String, nullable=False),
    Column("status", String, nullable=False, server_default="pending"),
    Column("reason", String),
    UniqueConstraint("run_id", "serial"),
)

windows = Table(
    "windows",
    metadata,
    Column("id", Integer, primary_key=True, autoincrement=True),
    Column("run_id", Integer, nullable=False),
    Column("slot", Integer, nullable=False),
    Column("sequence", Integer, nullable=False),
    Column("profile", String, nullable=False),
    Column("step_index", Integer, nullable=False),
    Column("kind", String, nullable=False),
    Column("sample_count", Integer, nullable=False),
    Column("duration_s", Double, nullable=False),
    Column("measured_specific_force", JSON, nullable=False),
    Column("measured_angular_rate", JSON, nullable=False),
    Column("specific_force_std", JSON, nullable=False),
    Column("angular_rate_std", JSON, nullable=False),
    Column("specific_force_standard_error", JSON, nullable=False),
    Column("angular_rate_standard_error", JSON, nullable=False),
    Column("reference_specific_force", JSON, nullable=False),
    Column("reference_angular_rate", JSON, nullable=False),
    Column("reference_rate_sigma", JSON, nullable=False),
    Column("start_position_deg", JSON, nullable=False),
    Column("mean_rate_deg_s", JSON, nullable=False),
    Column("temperature_c", Double, nullable=False),
    Column("time_offset_s", Double, nullable=False),
    Column("time_offset_sigma_s", Double, nullable=False),
    Column("rejected_frames", Integer, nullable=False),
    Column("lost_samples", Integer, nullable=False),
    Column("sample_time_s", Double),
    Column("rate_moments", JSON),
    Column("force_moments", JSON),
    ForeignKeyConstraint(["run_id", "slot"], ["run_slots.run_id", "run_slots.slot"]),
    UniqueConstraint("run_id", "slot", "sequence"),
    sqlite_autoincrement=True,
)

calibrations = Table(
    "calibrations",
    metadata,
    Column("id", Integer, primary_key=True, autoincrement=True),
    Column("serial", String, ForeignKey("units.serial"), nullable=False),
    Column("version", Integer, nullable=False),
    Column("run_id", Integer, ForeignKey("runs.id"), nullable=False),
    Column("solver_version", String, nullable=False),
    Column("profile_hash", String, nullable=False),
    Column("params", JSON, nullable=False),
    Column("residual_rms", JSON, nullable=False),
    Column("condition", JSON, nullable=False),
    Column("window_ids", JSON, nullable=False),
    Column("created_at", String, nullable=False),
    Column("bias_drift", JSON),
    Column("part", String),
    Column("limits_version", Integer),
    Column("passed", Integer),
    Column("failures", JSON),
    Column("solver_mode", String),
    Column("lever_arm_error", JSON),
    UniqueConstraint("serial", "version"),
    Index("ix_calibrations_run", "run_id"),
    sqlite_autoincrement=True,
)

active_calibrations = Table(
    "active_calibrations",
    metadata,
    Column("serial", String, ForeignKey("units.serial"), primary_key=True),
    Column("calibration_id", Integer, ForeignKey("calibrations.id"), nullable=False),
)

api_keys = Table(
    "api_keys",
    metadata,
    Column("id", Integer, primary_key=True, autoincrement=True),
    Column("name", String, nullable=False),
    Column("role", String, nullable=False),
    Column("prefix", String, nullable=False, unique=True),
    Column("key_hash", String, nullable=False),
    Column("created_at", String, nullable=False),
    Column("revoked_at", String),
    sqlite_autoincrement=True,
)

audit_log = Table(
    "audit_log",
    metadata,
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

run_events = Table(
    "run_events",
    metadata,
    Column("id", Integer, primary_key=True, autoincrement=True),
    Column("run_id", Integer, ForeignKey("runs.id"), nullable=False),
    Column("at", String, nullable=False),
    Column("kind", String, nullable=False),
    Column("data", JSON, nullable=False),
    Index("ix_run_events_run", "run_id"),
    sqlite_autoincrement=True,
)

idempotency_keys = Table(
    "idempotency_keys",
    metadata,
    Column("key", String, primary_key=True),
    Column("request_hash", String, nullable=False),
    Column("run_id", Integer, ForeignKey("runs.id"), nullable=False),
    Column("created_at", String, nullable=False),
)

calibration_reviews = Table(
    "calibration_reviews",
    metadata,
    Column("id", Integer, primary_key=True, autoincrement=True),
    Column("calibration_id", Integer, ForeignKey("calibrations.id"), nullable=False),
    Column("action", String, nullable=False),
    Column("actor", String, nullable=False),
    Column("reason", String),
    Column("at", String, nullable=False),
    sqlite_autoincrement=True,
)

webhook_cursors = Table(
    "webhook_cursors",
    metadata,
    Column("name", String, primary_key=True),
    Column("delivered_event_id", Integer, nullable=False),
    Column("updated_at", String, nullable=False),
)
"""Per webhook of the station file: the journal event id up to which it has been delivered."""


def utc_now() -> str:
    """The current time as a UTC ISO-8601 string with microseconds."""
    return datetime.now(UTC).isoformat(timespec="microseconds")


def create_store_engine(url: URL) -> Engine:
    """An engine for ``url``; SQLite gets WAL, foreign keys, a busy timeout and real BEGINs."""
    engine = create_engine(url)
    if engine.dialect.name == "sqlite":
        event.listen(engine, "connect", _sqlite_connect)
        event.listen(engine, "begin", _sqlite_begin)
    return engine


@contextmanager
def begin_write(engine: Engine) -> Iterator[Connection]:
    """A transaction meant to write; on SQLite it takes the write lock at BEGIN.

    Taking the lock up front (BEGIN IMMEDIATE) makes read-then-write sequences,
    such as picking the next calibration version, safe against other writers
    and lets them wait out the busy timeout instead of failing mid-transaction.
    """
    with engine.connect() as conn:
        conn.execution_options(**{_WRITE_OPTION: True})
        with conn.begin():
            yield conn


def _sqlite_connect(dbapi_connection: sqlite3.Connection, _record: Any) -> None:
    # sqlite3's legacy mode neither BEGINs before DDL nor before SELECT, so
    # migrations would autocommit statement by statement: take over BEGIN.
    dbapi_connection.isolation_level = None
    cursor = dbapi_connection.cursor()
    cursor.execute("PRAGMA journal_mode = WAL")
    cursor.execute("PRAGMA foreign_keys = ON")
    cursor.execute(f"PRAGMA busy_timeout = {BUSY_TIMEOUT_MS}")
    cursor.close()


def _sqlite_begin(conn: Connection) -> None:
    mode = "IMMEDIATE" if conn.get_execution_options().get(_WRITE_OPTION) else "DEFERRED"
    conn.exec_driver_sql(f"BEGIN {mode}")
