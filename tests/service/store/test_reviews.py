"""Approval and revocation of calibration versions and the active pointer they move."""

from __future__ import annotations

import dataclasses
from collections.abc import Iterator
from pathlib import Path

import pytest
from sqlalchemy.exc import DBAPIError

from tests.support.store import PROFILES, calibration, count, raw_sql
from turncal.service.calibration.records import CalibrationRecord
from turncal.service.store import Store, StoreError
from turncal.service.store.reviews import ReviewAction
from turncal.service.store.runs import SlotRequest

SERIAL = "S1"


@pytest.fixture
def db_path(tmp_path: Path) -> Path:
    return tmp_path / "turncal.sqlite"


@pytest.fixture
def store(db_path: Path) -> Iterator[Store]:
    with Store.open(db_path) as opened:
        opened.add_unit(SERIAL, "IMU-A", "L1")
        yield opened


@pytest.fixture
def run_id(store: Store) -> int:
    return store.create_run("st1", PROFILES, "ab12", {}, [SlotRequest(1, SERIAL, "L1", "IMU-A")])


def add_version(store: Store, run_id: int, passed: bool | None = True) -> CalibrationRecord:
    """The unit's next calibration version with the given verdict."""
    record = dataclasses.replace(calibration(SERIAL, run_id, []), part="IMU-A", passed=passed)
    if passed is False:
        record = dataclasses.replace(record, failures=[{"check": "accel.b.x", "message": "out"}])
    return store.add_calibration(record)


def test_approving_a_version_makes_it_active(store: Store, run_id: int) -> None:
    first = add_version(store, run_id)
    add_version(store, run_id)
    assert store.active_version(SERIAL) == 2
    approved = store.review_calibration(SERIAL, 1, "approve", "alice", "checked")
    assert approved == first
    assert store.active_version(SERIAL) == 1
    assert store.calibration(SERIAL) == first


def test_approving_twice_records_one_review(store: Store, run_id: int) -> None:
    add_version(store, run_id)
    store.review_calibration(SERIAL, 1, "approve", "alice", "checked")
    store.review_calibration(SERIAL, 1, "approve", "bob", "checked again")
    assert [(r["action"], r["actor"]) for r in store.reviews(SERIAL)] == [("approve", "alice")]
    assert store.active_version(SERIAL) == 1


def test_revoking_the_active_version_falls_back_to_the_newest_usable_one(
    store: Store, run_id: int
) -> None:
    first = add_version(store, run_id, passed=True)
    add_version(store, run_id, passed=False)
    third = add_version(store, run_id, passed=True)
    add_version(store, run_id, passed=True)
    assert store.active_version(SERIAL) == 4
    store.review_calibration(SERIAL, 4, "revoke", "alice", "fixture swapped")
    assert store.calibration(SERIAL) == third
    store.review_calibration(SERIAL, 3, "revoke", "alice", "fixture swapped")
    assert store.calibration(SERIAL) == first  # the failed version 2 is passed over


def test_revoking_a_version_that_is_not_active_leaves_the_pointer(
    store: Store, run_id: int
) -> None:
    add_version(store, run_id)
    add_version(store, run_id)
    store.review_calibration(SERIAL, 1, "revoke", "alice", "superseded")
    assert store.active_version(SERIAL) == 2


def test_revoking_the_only_version_leaves_no_active_one(store: Store, run_id: int) -> None:
    only = add_version(store, run_id)
    store.review_calibration(SERIAL, 1, "revoke", "alice", "bad mounting")
    assert store.active_version(SERIAL) is None
    with pytest.raises(StoreError, match=rf"^unit {SERIAL} has no calibration$"):
        store.calibration(SERIAL)
    assert store.calibration(SERIAL, 1) == only


@pytest.mark.parametrize("action", ["approve", "revoke"])
def test_a_revoked_version_cannot_be_reviewed_again(
    store: Store, run_id: int, action: ReviewAction
) -> None:
    add_version(store, run_id)
    store.review_calibration(SERIAL, 1, "revoke", "alice", "bad mounting")
    with pytest.raises(StoreError, match=rf"calibration of unit {SERIAL} v1 is revoked"):
        store.review_calibration(SERIAL, 1, action, "bob")
    assert [r["action"] for r in store.reviews(SERIAL)] == ["revoke"]
    assert store.active_version(SERIAL) is None


def test_a_failed_version_is_neither_active_nor_approvable(store: Store, run_id: int) -> None:
    add_version(store, run_id, passed=False)
    assert store.active_version(SERIAL) is None
    with pytest.raises(StoreError, match="failed its limits and cannot be approved"):
        store.review_calibration(SERIAL, 1, "approve", "alice")
    assert store.reviews(SERIAL) == []
    add_version(store, run_id, passed=True)
    add_version(store, run_id, passed=False)
    assert store.active_version(SERIAL) == 2


def test_reviews_list_version_action_actor_reason_and_time(store: Store, run_id: int) -> None:
    add_version(store, run_id)
    add_version(store, run_id)
    store.review_calibration(SERIAL, 1, "approve", "alice", "checked")
    store.review_calibration(SERIAL, 2, "revoke", "bob")
    reviews = store.reviews(SERIAL)
    assert [{k: v for k, v in r.items() if k != "at"} for r in reviews] == [
        {"version": 1, "action": "approve", "actor": "alice", "reason": "checked"},
        {"version": 2, "action": "revoke", "actor": "bob", "reason": None},
    ]
    assert reviews[0]["at"] <= reviews[1]["at"]
    assert all(review["at"].endswith("+00:00") for review in reviews)


def test_reviews_of_unknown_units_and_versions_are_refused(store: Store, run_id: int) -> None:
    add_version(store, run_id)
    with pytest.raises(StoreError, match=rf"^unit {SERIAL} has no version 9$"):
        store.review_calibration(SERIAL, 9, "approve", "alice")
    with pytest.raises(StoreError, match=r"^unknown unit serial GHOST$"):
        store.review_calibration("GHOST", 1, "approve", "alice")
    assert store.reviews(SERIAL) == []


@pytest.mark.parametrize(
    "statement", ["UPDATE calibration_reviews SET actor = 'x'", "DELETE FROM calibration_reviews"]
)
def test_reviews_are_append_only(store: Store, run_id: int, db_path: Path, statement: str) -> None:
    add_version(store, run_id)
    store.review_calibration(SERIAL, 1, "approve", "alice")
    with pytest.raises(DBAPIError, match="calibration_reviews is append-only"):
        raw_sql(db_path, statement)
    assert count(db_path, "calibration_reviews") == 1


def test_the_summary_verdict_is_the_active_versions_else_the_newest(
    store: Store, run_id: int
) -> None:
    """As the lot report counts it: a failed recalibration leaves a unit with an active,
    passed version counted as passed; with no active version the newest verdict stands."""
    add_version(store, run_id, passed=True)
    add_version(store, run_id, passed=False)
    (summary,) = store.unit_summaries()
    assert (summary["active_version"], summary["latest_version"]) == (1, 2)
    assert summary["passed"] is True
    store.review_calibration(SERIAL, 1, "revoke", "qe", "fixture loose")
    (summary,) = store.unit_summaries()
    assert (summary["active_version"], summary["passed"]) == (None, False)
    add_version(store, run_id, passed=True)
    store.review_calibration(SERIAL, 3, "revoke", "qe", "wrong fixture")
    (summary,) = store.unit_summaries()
    assert (summary["active_version"], summary["latest_version"]) == (None, 3)
    assert summary["passed"] is None  # a revoked newest version counts neither way
