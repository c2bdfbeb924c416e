"""A run's record as it happens: the append-only journal, idempotent starts, one transaction
for a step's windows, and per-slot status."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from sqlalchemy.exc import DBAPIError

from tests.support.store import PROFILES, count, raw_sql, window
from turncal.service.store import Store, StoreError
from turncal.service.store.runs import SlotRequest

SLOTS = [SlotRequest(1, "S1", "L1", "IMU-A"), SlotRequest(2, "S2", "L1", "IMU-A")]


@pytest.fixture
def db_path(tmp_path: Path) -> Path:
    return tmp_path / "turncal.sqlite"


@pytest.fixture
def store(db_path: Path) -> Iterator[Store]:
    with Store.open(db_path) as opened:
        for serial in ("S1", "S2", "S3"):
            opened.add_unit(serial, "IMU-A", "L1")
        yield opened


def new_run(store: Store, idempotency: tuple[str, str] | None = None) -> int:
    return store.create_run("st1", PROFILES, "ab12", {}, SLOTS, idempotency=idempotency)


# -- the journal -------------------------------------------------------------


def test_events_come_back_in_order_per_run(store: Store) -> None:
    first, second = new_run(store), new_run(store)
    appended: list[tuple[int, str, dict[str, Any]]] = [
        (first, "state", {"status": "queued", "reason": None}),
        (second, "state", {"status": "queued", "reason": None}),
        (first, "window", {"window_id": 7, "slot": 1, "sequence": 0}),
        (first, "state", {"status": "completed", "reason": None}),
    ]
    ids = [store.add_event(run_id, kind, data)[0] for run_id, kind, data in appended]
    assert ids == sorted(ids) and len(set(ids)) == len(ids)
    events = store.events(first)
    assert [(e["id"], e["run_id"], e["kind"], e["data"]) for e in events] == [
        (ids[0], first, "state", {"status": "queued", "reason": None}),
        (ids[2], first, "window", {"window_id": 7, "slot": 1, "sequence": 0}),
        (ids[3], first, "state", {"status": "completed", "reason": None}),
    ]
    assert [e["id"] for e in store.events(second)] == [ids[1]]
    assert [e["id"] for e in store.events(first, after_id=ids[0])] == [ids[2], ids[3]]
    assert store.events(first, after_id=ids[3]) == []


def test_an_event_returns_its_id_and_time(store: Store) -> None:
    run_id = new_run(store)
    event_id, at = store.add_event(run_id, "state", {"status": "running", "reason": None})
    (stored,) = store.events(run_id)
    assert (stored["id"], stored["at"]) == (event_id, at)
    assert at.endswith("+00:00")


def test_an_event_of_an_unknown_run_is_refused(store: Store) -> None:
    with pytest.raises(StoreError, match="cannot journal state of run 999"):
        store.add_event(999, "state", {"status": "running"})


@pytest.mark.parametrize(
    "statement", ["UPDATE run_events SET kind = 'x'", "DELETE FROM run_events"]
)
def test_the_journal_is_append_only(store: Store, db_path: Path, statement: str) -> None:
    run_id = new_run(store)
    store.add_event(run_id, "state", {"status": "queued", "reason": None})
    with pytest.raises(DBAPIError, match="run_events is append-only"):
        raw_sql(db_path, statement)
    assert [e["kind"] for e in store.events(run_id)] == ["state"]


# -- idempotent starts -------------------------------------------------------


def test_an_idempotency_key_finds_the_run_it_started(store: Store) -> None:
    run_id = new_run(store, idempotency=("key-1", "hash-1"))
    assert store.idempotent_run("key-1") == ("hash-1", run_id)
    assert store.idempotent_run("key-2") is None
    assert store.idempotent_run("KEY-1") is None


def test_a_reused_idempotency_key_leaves_no_second_run(store: Store, db_path: Path) -> None:
    run_id = new_run(store, idempotency=("key-1", "hash-1"))
    with pytest.raises(StoreError, match="cannot create run on st1"):
        new_run(store, idempotency=("key-1", "hash-2"))
    assert [run.id for run in store.runs()] == [run_id]
    assert count(db_path, "run_slots") == len(SLOTS)
    assert store.idempotent_run("key-1") == ("hash-1", run_id)


# -- a step's windows ----------------------------------------------------------


def test_the_windows_of_one_step_are_committed_together(store: Store) -> None:
    run_id = new_run(store)
    ids = store.add_windows([window(run_id, 1, 0), window(run_id, 2, 0)])
    stored = store.windows(run_id)
    assert [(w.id, w.slot, w.sequence) for w in stored] == [(ids[0], 1, 0), (ids[1], 2, 0)]


@pytest.mark.parametrize(
    ("bad", "message"),
    [((7, 0), "run .* has no such slot"), ((1, 0), "window 0 of run .* slot 1 is already stored")],
)
def test_one_bad_window_stores_none_of_the_step(
    store: Store, bad: tuple[int, int], message: str
) -> None:
    run_id = new_run(store)
    slot, sequence = bad
    with pytest.raises(StoreError, match=message):
        store.add_windows(
            [window(run_id, 1, 0), window(run_id, 2, 0), window(run_id, slot, sequence)]
        )
    assert store.windows(run_id) == []


# -- slot status ---------------------------------------------------------------


def test_slot_status_moves_with_its_reason(store: Store) -> None:
    run_id = new_run(store)
    store.set_slot_status(run_id, 1, "running")
    store.set_slot_status(run_id, 2, "failed", "slot 2: IMU reports serial X, expected S2")
    slots = {slot.slot: slot for slot in store.run(run_id).slots}
    assert (slots[1].status, slots[1].reason) == ("running", None)
    assert (slots[2].status, slots[2].reason) == (
        "failed",
        "slot 2: IMU reports serial X, expected S2",
    )
    store.set_slot_status(run_id, 1, "completed")
    assert store.run(run_id).slots[0].status == "completed"


def test_slot_status_refuses_unknown_statuses_and_slots(store: Store) -> None:
    run_id = new_run(store)
    with pytest.raises(StoreError, match=r"^unknown slot status 'done'$"):
        store.set_slot_status(run_id, 1, "done")
    with pytest.raises(StoreError, match=rf"^run {run_id} has no slot 7$"):
        store.set_slot_status(run_id, 7, "running")
    with pytest.raises(StoreError, match=r"^run 999 has no slot 1$"):
        store.set_slot_status(999, 1, "running")
    assert [slot.status for slot in store.run(run_id).slots] == ["pending", "pending"]
