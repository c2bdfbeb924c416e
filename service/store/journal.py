"""The run journal: every state change and window of a run, as it happened, append-only."""

from __future__ import annotations

from typing import Any

from sqlalchemy import insert, select

from turncal.service.store.base import StoreBase
from turncal.service.store.schema import run_events, utc_now


class JournalTables(StoreBase):
    """Append-only run events."""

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
