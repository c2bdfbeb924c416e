"""API keys (stored by prefix and hash) and the append-only audit log."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import pytest
from sqlalchemy.exc import DBAPIError

from tests.support.store import count, raw_sql
from turncal.service.store import Store, StoreError


@pytest.fixture
def db_path(tmp_path: Path) -> Path:
    return tmp_path / "turncal.sqlite"


@pytest.fixture
def store(db_path: Path) -> Iterator[Store]:
    with Store.open(db_path) as opened:
        yield opened


def test_keys_are_listed_without_their_hashes(store: Store) -> None:
    first = store.add_api_key("line-1", "station", "tc_aaaa", "hash-a")
    second = store.add_api_key("alice", "technician", "tc_bbbb", "hash-b")
    listed = store.api_keys()
    assert [(k["id"], k["name"], k["role"], k["prefix"]) for k in listed] == [
        (first, "line-1", "station", "tc_aaaa"),
        (second, "alice", "technician", "tc_bbbb"),
    ]
    assert all("key_hash" not in key for key in listed)
    assert all(key["created_at"] and key["revoked_at"] is None for key in listed)
    found = store.api_key("tc_bbbb")
    assert found is not None
    assert (found["id"], found["key_hash"]) == (second, "hash-b")
    assert store.api_key("tc_zzzz") is None


def test_a_duplicate_prefix_is_refused(store: Store) -> None:
    store.add_api_key("line-1", "station", "tc_aaaa", "hash-a")
    with pytest.raises(StoreError, match="an API key with prefix tc_aaaa exists already"):
        store.add_api_key("line-2", "admin", "tc_aaaa", "hash-other")
    assert [key["name"] for key in store.api_keys()] == ["line-1"]
    found = store.api_key("tc_aaaa")
    assert found is not None and found["key_hash"] == "hash-a"


def test_revoking_an_unknown_key_is_refused(store: Store) -> None:
    with pytest.raises(StoreError, match=r"^unknown key 999$"):
        store.revoke_api_key(999)


def test_revoking_twice_keeps_the_first_time(store: Store) -> None:
    kept = store.add_api_key("line-1", "station", "tc_aaaa", "hash-a")
    revoked = store.add_api_key("alice", "technician", "tc_bbbb", "hash-b")
    store.revoke_api_key(revoked)
    first = store.api_keys()[1]["revoked_at"]
    assert first is not None
    store.revoke_api_key(revoked)
    by_id = {key["id"]: key for key in store.api_keys()}
    assert by_id[revoked]["revoked_at"] == first
    assert by_id[kept]["revoked_at"] is None


def test_audit_entries_come_newest_first_with_every_field(store: Store) -> None:
    key_id = store.add_api_key("alice", "technician", "tc_bbbb", "hash-b")
    store.add_audit("alice", key_id, "technician", "POST", "/api/v1/runs", 201, {"run_id": 1})
    store.add_audit("anonymous", None, None, "POST", "/api/v1/turntable/stop", 401)
    store.add_audit("alice", key_id, "technician", "POST", "/api/v1/runs/1/pause", 200)
    entries = store.audit()
    assert [entry["path"] for entry in entries] == [
        "/api/v1/runs/1/pause",
        "/api/v1/turntable/stop",
        "/api/v1/runs",
    ]
    oldest = entries[-1]
    assert {name: value for name, value in oldest.items() if name not in ("id", "at")} == {
        "actor": "alice",
        "key_id": key_id,
        "role": "technician",
        "method": "POST",
        "path": "/api/v1/runs",
        "status": 201,
        "detail": {"run_id": 1},
    }
    anonymous = entries[1]
    assert (anonymous["actor"], anonymous["key_id"], anonymous["role"]) == ("anonymous", None, None)
    assert (anonymous["status"], anonymous["detail"]) == (401, None)
    assert [entry["id"] for entry in entries] == sorted((e["id"] for e in entries), reverse=True)
    assert [entry["at"] for entry in entries] == sorted((e["at"] for e in entries), reverse=True)
    assert store.audit(limit=2) == entries[:2]


@pytest.mark.parametrize(
    "statement", ["UPDATE audit_log SET status = 200", "DELETE FROM audit_log"]
)
def test_the_audit_log_is_append_only(store: Store, db_path: Path, statement: str) -> None:
    store.add_audit("alice", None, "technician", "POST", "/api/v1/runs", 403)
    with pytest.raises(DBAPIError, match="audit_log is append-only"):
        raw_sql(db_path, statement)
    assert count(db_path, "audit_log") == 1
    assert store.audit()[0]["status"] == 403
