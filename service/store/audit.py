"""The audit log: every mutating request, who made it and how it ended, append-only."""

from __future__ import annotations

from typing import Any

from sqlalchemy import insert, select

from turncal.service.store.base import StoreBase
from turncal.service.store.schema import audit_log, utc_now


class AuditTables(StoreBase):
    """The audit log of the station service."""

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
