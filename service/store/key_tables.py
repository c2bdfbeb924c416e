"""API keys (stored hashed) and the audit log of every mutating request."""

from __future__ import annotations

from typing import Any

from sqlalchemy import insert, select, update

from turncal.service.store.base import StoreBase, StoreError
from turncal.service.store.schema import api_keys, audit_log, utc_now


class AccessTables(StoreBase):
    """Keys and the audit log; the secret part of a key is never stored."""

    def add_api_key(self, name: str, role: str, prefix: str, key_hash: str) -> int:
        """Store a new key by its public prefix and hash; its id."""
        with self._write(f"add API key {name!r}") as conn:
            taken = conn.execute(select(api_keys.c.id).where(api_keys.c.prefix == prefix)).first()
            if taken is not None:
                raise StoreError(f"an API key with prefix {prefix} exists already")
            new = insert(api_keys).values(
                name=name, role=role, prefix=prefix, key_hash=key_hash, created_at=utc_now()
            )
            key_id: int = conn.execute(new.returning(api_keys.c.id)).scalar_one()
        return key_id

    def api_key(self, prefix: str) -> dict[str, Any] | None:
        """The key with this prefix (revoked or not, with its hash), or None."""
        with self._read("read API key") as conn:
            row = conn.execute(select(api_keys).where(api_keys.c.prefix == prefix)).mappings()
            found = row.first()
        return None if found is None else dict(found)

    def api_keys(self) -> list[dict[str, Any]]:
        """Every key, oldest first, without the hashes."""
        columns = [c for c in api_keys.columns if c.name != "key_hash"]
        with self._read("list API keys") as conn:
            rows = conn.execute(select(*columns).order_by(api_keys.c.id)).mappings()
            return [dict(row) for row in rows]

    def revoke_api_key(self, key_id: int) -> None:
        """Revoke a key for good; revoking it again changes nothing."""
        with self._write(f"revoke API key {key_id}") as conn:
            found = conn.execute(select(api_keys.c.revoked_at).where(api_keys.c.id == key_id))
            row = found.first()
            if row is None:
                raise StoreError(f"unknown key {key_id}")
            if row.revoked_at is None:
                conn.execute(
                    update(api_keys).where(api_keys.c.id == key_id).values(revoked_at=utc_now())
                )

    def add_audit(
        self,
        actor: str,
        key_id: int | None,
        role: str | None,
        method: str,
        path: str,
        status: int,
        detail: dict[str, Any] | None = None,
    ) -> None:
        """Record one request: who (key name and id, or "anonymous"), what, and the outcome."""
        with self._write("record an audit entry") as conn:
            conn.execute(
                insert(audit_log).values(
                    at=utc_now(),
                    actor=actor,
                    key_id=key_id,
                    role=role,
                    method=method,
                    path=path,
                    status=status,
                    detail=detail,
                )
            )

    def audit(self, limit: int = 100) -> list[dict[str, Any]]:
        """The newest ``limit`` audit entries, newest first."""
        query = select(audit_log).order_by(audit_log.c.id.desc()).limit(limit)
        with self._read("read the audit log") as conn:
            return [dict(row) for row in conn.execute(query).mappings()]
