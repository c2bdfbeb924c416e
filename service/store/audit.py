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

    def audit(
        self,
        limit: int = 100,
        *,
        before_id: int | None = None,
        actor: str | None = None,
        at_from: str | None = None,
        at_before: str | None = None,
    ) -> list[dict[str, Any]]:
        """The newest ``limit`` audit entries, newest first.

        Only entries older than ``before_id`` (a page's cursor), of one actor,
        and at or after ``at_from`` and before ``at_before`` (UTC ISO-8601), when given.
        """
        query = select(audit_log).order_by(audit_log.c.id.desc()).limit(limit)
        if before_id is not None:
            query = query.where(audit_log.c.id < before_id)
        if actor is not None:
            query = query.where(audit_log.c.actor == actor)
        if at_from is not None:
            query = query.where(audit_log.c.at >= at_from)
        if at_before is not None:
            query = query.where(audit_log.c.at < at_before)
        with self._read("read the audit log") as conn:
            return [dict(row) for row in conn.execute(query).mappings()]
