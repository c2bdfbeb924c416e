"""The Store: units, runs, windows, calibration versions, failures."""

from __future__ import annotations

import dataclasses
import math
import sqlite3
import struct
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
from sqlalchemy.exc import DBAPIError

from tests.support.store import PROFILES, calibration, count, raw_sql, window
from turncal.service.calibration.records import ParameterEstimate, WindowRecord
from turncal.service.store import Store, StoreError, schema
from turncal.service.store import store as store_module
from turncal.service.store.lifecycle import RUN_STATUSES, TransitionRefused
from turncal.service.store.runs import RunSlot, SlotRequest


@pytest.fixture
def db_path(tmp_path: Path) -> Path:
    return tmp_path / "data" / "turncal.sqlite"


@pytest.fixture
def store(db_path: Path) -> Iterator[Store]:
    with Store.open(db_path) as opened:
        opened.add_unit("S1", "IMU-A", "L1")
        opened.add_unit("S2", "IMU-A", "L1")
        opened.add_unit("S3", "IMU-B", "L2")
        yield opened


@pytest.fixture
def run_id(store: Store) -> int:
    slots = [SlotRequest(1, "S1", "L1", "IMU-A"), SlotRequest(2, "S2", "L1", "IMU-A")]
    return store.create_run("st1", PROFILES, "ab12", {"speed": 1.0}, slots)


def bits(record: WindowRecord) -> list[bytes]:
    """Every float of the record as its IEEE-754 bytes, so -0.0 != 0.0."""
    values: list[bytes] = []
    for value in dataclasses.astuple(record):
        for item in value if isinstance(value, tuple) else (value,):
            if isinstance(item, float):
                values.append(struct.pack("<d", item))
    return values


# -- opening -----------------------------------------------------------------


def test_open_creates_parent_directories(db_path: Path) -> None:
    Store.open(db_path).close()
    assert db_path.is_file()


def test_open_accepts_a_url(tmp_path: Path) -> None:
    with Store.open(f"sqlite:///{tmp_path / 'url.sqlite'}") as store:
        store.add_unit("S1", "P", "L")
    assert (tmp_path / "url.sqlite").is_file()


@pytest.mark.parametrize("where", ["under_a_file", "a_directory"])
def test_unwritable_location_gives_one_line_error(tmp_path: Path, where: str) -> None:
    (tmp_path / "afile").write_text("not a directory")
    target = tmp_path / "afile" / "db.sqlite" if where == "under_a_file" else tmp_path
    with pytest.raises(StoreError) as error:
        Store.open(target)
    message = str(error.value)
    assert message.startswith(f"cannot open store at {target}: ")
    assert "\n" not in message


def test_read_only_database_is_refused_at_open(db_path: Path) -> None:
    Store.open(db_path).close()
    with pytest.raises(StoreError, match="readonly") as error:
        Store.open(f"sqlite:///file:{db_path}?mode=ro&uri=true")
    assert "\n" not in str(error.value)


def test_a_database_locked_by_another_process_is_waited_for_then_named(
    db_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setattr(schema, "BUSY_TIMEOUT_MS", 300)
    with Store.open(db_path) as store:
        other = sqlite3.connect(db_path, isolation_level=None)
        other.execute("BEGIN IMMEDIATE")  # another process writing, and not letting go
        try:
            started = time.monotonic()
            with pytest.raises(StoreError, match="database is locked") as refused:
                store.add_unit("0388A1F2", "P", "L")
            assert time.monotonic() - started >= 0.25
            assert str(db_path) in str(refused.value) and "waited 0.3 s" in str(refused.value)
        finally:
            other.execute("ROLLBACK")
            other.close()
        store.add_unit("0388A1F2", "P", "L")  # once it is released, the write goes through
        assert store.unit("0388A1F2") is not None


def test_password_is_hidden_in_errors() -> None:
    with pytest.raises(StoreError) as error:
        Store.open("nosuchdialect://user:secret@host/db")
    assert "secret" not in str(error.value)
    assert "user:***@host" in str(error.value)


# -- units -------------------------------------------------------------------


def test_units_are_added_updated_and_listed(store: Store) -> None:
    first = store.unit("S1")
    assert first is not None
    store.add_unit("S1", "IMU-C", "L9")
    assert store.unit("S1") == {**first, "part": "IMU-C", "lot": "L9"}
    assert store.unit("nope") is None
    assert [u["serial"] for u in store.units()] == ["S1", "S2", "S3"]
    assert [u["serial"] for u in store.units(lot="L1")] == ["S2"]


# -- runs --------------------------------------------------------------------


def test_create_run_queues_it_with_slots(store: Store, run_id: int) -> None:
    run = store.run(run_id)
    assert run.status == "queued"
    assert list(run.profiles) == PROFILES
    assert run.config == {"speed": 1.0}
    assert run.started_at is None
    assert run.slots == (
        RunSlot(1, "S1", "L1", "IMU-A", "pending", None),
        RunSlot(2, "S2", "L1", "IMU-A", "pending", None),
    )


def test_create_run_with_unknown_unit_leaves_nothing(store: Store, db_path: Path) -> None:
    slots = [SlotRequest(1, "S1", "L1", "IMU-A"), SlotRequest(2, "GHOST", "L1", "IMU-A")]
    with pytest.raises(StoreError, match="unknown unit serial GHOST"):
        store.create_run("st1", PROFILES, "ab12", {}, slots)
    assert store.runs() == []
    assert count(db_path, "run_slots") == 0


@pytest.mark.parametrize(
    "slots",
    [
        [],
        [SlotRequest(1, "S1", "L1", "P"), SlotRequest(1, "S2", "L1", "P")],
        [SlotRequest(1, "S1", "L", "P"), SlotRequest(2, "S1", "L", "P")],
    ],
)
def test_create_run_rejects_bad_slots(store: Store, slots: list[SlotRequest]) -> None:
    with pytest.raises(StoreError, match="cannot create run"):
        store.create_run("st1", PROFILES, "ab12", {}, slots)


def test_run_status_timestamps(store: Store, run_id: int) -> None:
    store.set_run_status(run_id, "running")
    started = store.run(run_id).started_at
    assert started is not None
    store.set_run_status(run_id, "interrupted", reason="power loss")
    run = store.run(run_id)
    assert (run.status, run.reason, run.started_at) == (
        "interrupted",
        "power loss",
        started,
    )
    assert run.ended_at is not None
    store.set_run_status(run_id, "queued", "resumed")
    store.set_run_status(run_id, "running")
    run = store.run(run_id)
    assert (run.started_at, run.ended_at, run.reason) == (started, None, None)
    store.set_run_status(run_id, "completed")
    ended = store.run(run_id).ended_at
    assert ended is not None and ended >= started


def test_a_move_outside_the_lifecycle_is_refused_naming_both_states(
    store: Store, run_id: int
) -> None:
    with pytest.raises(TransitionRefused, match="cannot move from queued to completed") as refused:
        store.set_run_status(run_id, "completed")
    assert (refused.value.current, refused.value.target) == ("queued", "completed")
    assert store.run(run_id).status == "queued"  # nothing changed
    store.set_run_status(run_id, "running")
    store.set_run_status(run_id, "completed")
    for status in RUN_STATUSES:  # a completed run never moves again
        with pytest.raises(TransitionRefused):
            store.set_run_status(run_id, status)


def test_run_errors(store: Store, run_id: int) -> None:
    with pytest.raises(StoreError, match="unknown run status 'done'"):
        store.set_run_status(run_id, "done")
    with pytest.raises(StoreError, match="unknown run 999"):
        store.set_run_status(999, "running")
    with pytest.raises(StoreError, match="unknown run 999"):
        store.set_run_raw(999, "raw.bin", "00")
    with pytest.raises(StoreError, match="unknown run 999"):
        store.run(999)


def test_run_raw_data(store: Store, run_id: int) -> None:
    store.set_run_raw(run_id, "runs/1.bin", "f" * 64)
    run = store.run(run_id)
    assert (run.raw_path, run.raw_sha256) == ("runs/1.bin", "f" * 64)


def test_runs_filters_and_running_run(store: Store, run_id: int) -> None:
    other = store.create_run("st2", PROFILES, "ab12", {}, [SlotRequest(1, "S3", "L2", "IMU-B")])
    assert store.running_run("st1") == store.run(run_id)
    store.set_run_status(run_id, "running")
    store.set_run_status(run_id, "completed")
    assert store.running_run("st1") is None
    assert [r.id for r in store.runs()] == [run_id, other]
    assert [r.id for r in store.runs(station="st2")] == [other]
    assert [r.id for r in store.runs(status="completed")] == [run_id]
    assert store.runs(station="st2", status="completed") == []
    assert store.runs(station="st2")[0].slots[0].serial == "S3"


# -- windows -----------------------------------------------------------------


def test_windows_round_trip_exactly(store: Store, run_id: int) -> None:
    records = [window(run_id, 2, 0), window(run_id, 1, 1), window(run_id, 1, 0)]
    ids = [store.add_window(record) for record in records]
    stored = store.windows(run_id, slot=1)
    assert [w.id for w in stored] == [ids[2], ids[1]]
    by_id = dict(zip(ids, records, strict=True))
    for record in stored:
        assert record.id is not None
        original = by_id[record.id]
        assert record == dataclasses.replace(original, id=record.id)
        assert bits(record) == bits(original)
    assert [(w.sequence, w.slot) for w in store.windows(run_id)] == [(0, 1), (0, 2), (1, 1)]
    assert store.windows(999) == []


def test_numpy_scalars_are_stored_as_plain_numbers(store: Store, run_id: int) -> None:
    record = window(
        run_id,
        1,
        0,
        sample_count=np.int64(500),
        temperature_c=np.float32(21.5),
        mean_rate_deg_s=tuple(np.array([1.0, 2.0, 3.0])),
    )
    store.add_window(record)
    (stored,) = store.windows(run_id)
    assert type(stored.sample_count) is int
    assert type(stored.temperature_c) is float
    assert stored.mean_rate_deg_s == (1.0, 2.0, 3.0)
    assert all(type(x) is float for x in stored.mean_rate_deg_s)


def test_window_errors(store: Store, run_id: int) -> None:
    store.add_window(window(run_id, 1, 0))
    with pytest.raises(StoreError, match="already stored"):
        store.add_window(window(run_id, 1, 0))
    with pytest.raises(StoreError, match=r"run .* has no such slot"):
        store.add_window(window(run_id, 7, 0))
    with pytest.raises(StoreError, match="run 999 has no such slot"):
        store.add_window(window(999, 1, 0))
    with pytest.raises(StoreError, match="temperature_c is not finite"):
        store.add_window(window(run_id, 1, 1, temperature_c=math.nan))
    with pytest.raises(StoreError, match="reference_rate_sigma is not finite"):
        store.add_window(window(run_id, 1, 1, reference_rate_sigma=(0.0, math.inf, 0.0)))
    assert len(store.windows(run_id)) == 1


@pytest.mark.parametrize("table", ["windows", "calibrations"])
@pytest.mark.parametrize("statement", ["UPDATE {t} SET run_id = run_id", "DELETE FROM {t}"])
def test_committed_rows_are_immutable(
    store: Store, run_id: int, db_path: Path, table: str, statement: str
) -> None:
    store.add_calibration(calibration("S1", run_id, [store.add_window(window(run_id, 1, 0))]))
    with pytest.raises(DBAPIError, match=f"{table} are immutable"):
        raw_sql(db_path, statement.format(t=table))
    assert count(db_path, table) == 1


# -- calibrations ------------------------------------------------------------


def test_calibration_versions_and_active_pointer(store: Store, run_id: int) -> None:
    window_id = store.add_window(window(run_id, 1, 0))
    first = store.add_calibration(calibration("S1", run_id, [window_id]))
    assert (first.version, first.serial, first.window_ids) == (1, "S1", [window_id])
    assert first.id is not None and first.created_at.endswith("+00:00")
    second = store.add_calibration(calibration("S1", run_id, []))
    assert second.version == 2
    assert store.calibration("S1") == second
    assert store.calibration("S1", 1) == first
    assert first.params["accel.b.x"] == ParameterEstimate(0.1 + 0.2, 1e-5)
    assert list(first.params) == ["accel.b.x", "gyro.K.zz"]
    assert store.history("S1") == [first, second]
    assert store.history("S2") == []


def test_calibration_lookup_errors(store: Store, run_id: int) -> None:
    with pytest.raises(StoreError, match=r"^unknown unit serial NOPE$"):
        store.calibration("NOPE")
    with pytest.raises(StoreError, match=r"^unknown unit serial NOPE$"):
        store.history("NOPE")
    with pytest.raises(StoreError, match=r"^unit S1 has no calibration$"):
        store.calibration("S1")
    store.add_calibration(calibration("S1", run_id, []))
    with pytest.raises(StoreError, match=r"^unit S1 has no version 2$"):
        store.calibration("S1", 2)


def test_add_calibration_checks_its_inputs(store: Store, run_id: int, db_path: Path) -> None:
    other_slot = store.add_window(window(run_id, 2, 0))
    with pytest.raises(StoreError, match=r"^unknown unit serial GHOST$"):
        store.add_calibration(calibration("GHOST", run_id, []))
    with pytest.raises(StoreError, match=r"^unit S3 was not in run"):
        store.add_calibration(calibration("S3", run_id, []))
    with pytest.raises(
        StoreError, match=rf"windows \[{other_slot}, 12345\] are not windows of unit S1"
    ):
        store.add_calibration(calibration("S1", run_id, [other_slot, 12345]))
    bad = dataclasses.replace(calibration("S1", run_id, []), condition={"gyro": math.inf})
    with pytest.raises(StoreError, match=r"condition\[gyro\] is not finite"):
        store.add_calibration(bad)
    assert count(db_path, "calibrations") == 0


def test_failure_mid_transaction_leaves_nothing(
    store: Store, run_id: int, db_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    def fail(*_: object) -> None:
        raise RuntimeError("crash after the insert")

    monkeypatch.setattr(store_module, "activate", fail)
    with pytest.raises(RuntimeError, match="crash after the insert"):
        store.add_calibration(calibration("S1", run_id, []))
    assert count(db_path, "calibrations") == 0
    assert store.history("S1") == []
