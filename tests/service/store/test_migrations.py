"""Schema migrations, engine setup and the schema they produce."""

from __future__ import annotations

import dataclasses
from collections.abc import Iterator
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import pytest
from sqlalchemy import Engine, Table, inspect, text
from sqlalchemy.engine import URL, Connection

from turncal.service.calibration.records import CalibrationRecord, WindowRecord
from turncal.service.store import SCHEMA_VERSION, Store, StoreError, migrations, schema
from turncal.service.store.migrations import SchemaVersionError, current_version, upgrade


@pytest.fixture
def engine(tmp_path: Path) -> Iterator[Engine]:
    engine = schema.create_store_engine(URL.create("sqlite", database=str(tmp_path / "db.sqlite")))
    yield engine
    engine.dispose()


def _versions(engine: Engine) -> list[tuple[int, str]]:
    with engine.connect() as conn:
        rows = conn.execute(text("SELECT version, applied_at FROM schema_version ORDER BY version"))
        return [(version, applied_at) for version, applied_at in rows]


def test_fresh_database_reaches_current_version(engine: Engine) -> None:
    assert upgrade(engine) == SCHEMA_VERSION
    versions = _versions(engine)
    assert [version for version, _ in versions] == list(range(1, SCHEMA_VERSION + 1))
    assert all(datetime.fromisoformat(at).tzinfo == UTC for _, at in versions)
    with engine.connect() as conn:
        assert current_version(conn) == SCHEMA_VERSION


def test_upgrade_and_reopen_are_idempotent(tmp_path: Path, engine: Engine) -> None:
    upgrade(engine)
    before = _versions(engine)
    assert upgrade(engine) == SCHEMA_VERSION
    with Store.open(tmp_path / "db.sqlite") as store:
        store.add_unit("S1", "P", "L")
    with Store.open(tmp_path / "db.sqlite") as store:
        assert store.unit("S1") is not None
    assert _versions(engine) == before


def test_future_version_is_refused(tmp_path: Path, engine: Engine) -> None:
    upgrade(engine)
    with engine.begin() as conn:
        conn.execute(
            text("INSERT INTO schema_version VALUES (:v, '2999-01-01T00:00:00+00:00')"),
            {"v": SCHEMA_VERSION + 1},
        )
    with pytest.raises(SchemaVersionError, match="newer"):
        upgrade(engine)
    with pytest.raises(StoreError, match=r"^cannot open store at .*db\.sqlite: .* is newer than"):
        Store.open(tmp_path / "db.sqlite")
    assert len(_versions(engine)) == SCHEMA_VERSION + 1


def test_failing_migration_leaves_nothing(monkeypatch: pytest.MonkeyPatch, engine: Engine) -> None:
    upgrade(engine)

    def broken(conn: Connection) -> None:
        conn.exec_driver_sql("CREATE TABLE half_done (x INTEGER)")
        raise RuntimeError("boom")

    monkeypatch.setattr(migrations, "MIGRATIONS", (*migrations.MIGRATIONS, broken))
    monkeypatch.setattr(migrations, "SCHEMA_VERSION", SCHEMA_VERSION + 1)
    with pytest.raises(RuntimeError, match="boom"):
        upgrade(engine)
    assert not inspect(engine).has_table("half_done")
    with engine.connect() as conn:
        assert current_version(conn) == SCHEMA_VERSION


def _layout(engine: Engine) -> dict[str, Any]:
    """Tables, columns, keys, constraints, indexes and triggers as plain data."""
    found = inspect(engine)
    layout: dict[str, Any] = {}
    for table in found.get_table_names():
        if table == "schema_version":
            continue
        layout[table] = {
            "columns": [
                (c["name"], str(c["type"]), c["nullable"]) for c in found.get_columns(table)
            ],
            "pk": found.get_pk_constraint(table)["constrained_columns"],
            "fks": sorted(
                (fk["constrained_columns"], fk["referred_table"], fk["referred_columns"])
                for fk in found.get_foreign_keys(table)
            ),
            "unique": sorted(u["column_names"] for u in found.get_unique_constraints(table)),
            "indexes": sorted((i["name"], i["column_names"]) for i in found.get_indexes(table)),
        }
    return layout


def test_migrations_build_the_tables_in_schema(tmp_path: Path, engine: Engine) -> None:
    upgrade(engine)
    reference = schema.create_store_engine(URL.create("sqlite", database=str(tmp_path / "ref")))
    schema.metadata.create_all(reference)
    assert _layout(engine) == _layout(reference)
    reference.dispose()
    with engine.connect() as conn:
        triggers = conn.scalars(text("SELECT name FROM sqlite_master WHERE type = 'trigger'"))
        assert sorted(triggers) == [
            "audit_log_append_only_delete",
            "audit_log_append_only_update",
            "calibration_reviews_append_only_delete",
            "calibration_reviews_append_only_update",
            "calibrations_immutable_delete",
            "calibrations_immutable_update",
            "run_events_append_only_delete",
            "run_events_append_only_update",
            "windows_immutable_delete",
            "windows_immutable_update",
        ]


@pytest.mark.parametrize(
    ("table", "record"),
    [(schema.windows, WindowRecord), (schema.calibrations, CalibrationRecord)],
)
def test_tables_hold_every_record_field(table: Table, record: type) -> None:
    assert {c.name for c in table.columns} == {f.name for f in dataclasses.fields(record)}


def test_sqlite_connections_are_configured(engine: Engine) -> None:
    with engine.connect() as conn:
        assert conn.exec_driver_sql("PRAGMA journal_mode").scalar() == "wal"
        assert conn.exec_driver_sql("PRAGMA foreign_keys").scalar() == 1
        assert conn.exec_driver_sql("PRAGMA busy_timeout").scalar() == schema.BUSY_TIMEOUT_MS


WINDOW_VECTORS = (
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


def test_version_1_rows_survive_the_upgrades(tmp_path: Path) -> None:
    """A database written at schema 1 upgrades in place; its windows read back without times,
    its slots as pending and its runs without a request."""
    target = tmp_path / "old.sqlite"
    engine = schema.create_store_engine(URL.create("sqlite", database=str(target)))
    with schema.begin_write(engine) as conn:
        migrations.MIGRATIONS[0](conn)
        migrations.schema_version.create(conn)
        conn.execute(text("INSERT INTO schema_version VALUES (1, '2026-01-01T00:00:00+00:00')"))
        conn.execute(text("INSERT INTO units VALUES ('0388A1F2', 'P', 'L', 'now')"))
        conn.execute(
            text(
                "INSERT INTO runs (station, status, profiles, profile_hash, config, "
                "created_at) VALUES ('s', 'completed', '[]', 'h', '{}', 'now')"
            )
        )
        conn.execute(text("INSERT INTO run_slots VALUES (1, 1, '0388A1F2', 'L', 'P')"))
        vectors = list(WINDOW_VECTORS)
        columns = ["run_id", "slot", "sequence", "profile", "step_index", "kind"]
        columns += ["sample_count", "duration_s", *vectors, "temperature_c", "time_offset_s"]
        columns += ["time_offset_sigma_s", "rejected_frames", "lost_samples"]
        values = ["1", "1", "0", "'p'", "1", "'static'", "3000", "30.0"]
        values += ["'[0.0, 0.0, 9.8]'"] * len(vectors) + ["35.0", "0.0", "0.0", "0", "0"]
        conn.execute(
            text(f"INSERT INTO windows ({', '.join(columns)}) VALUES ({', '.join(values)})")
        )
    engine.dispose()
    with Store.open(target) as store:
        (window,) = store.windows(1)
        assert window.sample_time_s is None and window.sample_count == 3000
        assert window.rate_moments is None and window.force_moments is None
        run = store.run(1)
        assert run.request is None and run.slots[0].status == "pending"
    engine = schema.create_store_engine(URL.create("sqlite", database=str(target)))
    with engine.connect() as conn:
        assert current_version(conn) == SCHEMA_VERSION == 7
    engine.dispose()
