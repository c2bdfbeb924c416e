"""The run journal (every state change and window as it happens) and idempotent starts."""

from __future__ import annotations

from typing import Any

from sqlalchemy import insert, select

from turncal.service.store.base import StoreBase
from turncal.service.store.schema import idempotency_keys, run_events, utc_now


class JournalTables(StoreBase):
    """Append-only run events, and the runs that Idempotency-Keys started."""

    def add_event(self, run_id: int, kind: str, data: dict[str, Any]) -> tuple[int, str]:
        """Journal one event of a run; its id and time."""
        at = utc_now()
        with self._write(f"journal {kind} of run {run_id}") as conn:
            new = insert(run_events).values(run_id=run_id, at=at, kind=kind, data=data)
            event_id: int = conn.execute(new.returning(run_events.c.id)).scalar_one()
        return event_id, at

    def events(self, run_id: int, after_id: int = 0) -> list[dict[str, Any]]:
        """The run's journal after event ``after_id``, oldest first."""
        query = (
            select(run_events)
            .where(run_events.c.run_id == run_id, run_events.c.id > after_id)
            .order_by(run_events.c.id)
        )
        with self._read(f"read the journal of run {run_id}") as conn:
            return [dict(row) for row in conn.execute(query).mappings()]

    def idempotent_run(self, key: str) -> tuple[str, int] | None:
        """(request hash, run id) of the run this Idempotency-Key started, or None."""
        query = select(idempotency_keys.c.request_hash, idempotency_keys.c.run_id).where(
            idempotency_keys.c.key == key
        )
        with self._read("read an idempotency key") as conn:
            row = conn.execute(query).first()
        return None if row is None else (row.request_hash, row.run_id)
