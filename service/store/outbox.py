"""The outbox of pushed results: the run journal read in order, and a cursor per webhook.

The journal (``run_events``) is written before any delivery is tried, so it is
the outbox itself: a webhook is delivered event by event, in journal order, and
its cursor moves past an event only once the receiver has taken it. Nothing is
lost to a receiver that is down or to a restart; an event whose answer was lost
is sent again (at least once), with the same id.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from sqlalchemy import func, insert, select, update

from turncal.service.store.base import StoreBase
from turncal.service.store.schema import run_events, runs, utc_now, webhook_cursors


class OutboxTables(StoreBase):
    """Journal reads across runs, and the delivery cursor of each webhook."""

    def webhook_cursor(self, name: str) -> int:
        """The journal event id webhook ``name`` has been delivered up to.

        A webhook seen for the first time starts at the journal's end: it gets
        what happens from now on, not the station's history.
        """
        with self._write(f"read the cursor of webhook {name}") as conn:
            found = conn.scalar(
                select(webhook_cursors.c.delivered_event_id).where(webhook_cursors.c.name == name)
            )
            if found is not None:
                return int(found)
            newest = int(conn.scalar(select(func.coalesce(func.max(run_events.c.id), 0))) or 0)
            conn.execute(
                insert(webhook_cursors).values(
                    name=name, delivered_event_id=newest, updated_at=utc_now()
                )
            )
            return newest

    def advance_webhook(self, name: str, event_id: int) -> None:
        """Webhook ``name`` has been delivered up to ``event_id`` (never moves back)."""
        with self._write(f"advance webhook {name} to event {event_id}") as conn:
            conn.execute(
                update(webhook_cursors)
                .where(
                    webhook_cursors.c.name == name,
                    webhook_cursors.c.delivered_event_id < event_id,
                )
                .values(delivered_event_id=event_id, updated_at=utc_now())
            )

    def journal_after(
        self, after_id: int, kinds: Sequence[str], limit: int = 100
    ) -> list[dict[str, Any]]:
        """Journal events of these kinds after ``after_id``, oldest first, with their run's
        station: id, run_id, at, kind, data, station."""
        query = (
            select(run_events, runs.c.station)
            .join(runs, runs.c.id == run_events.c.run_id)
            .where(run_events.c.id > after_id, run_events.c.kind.in_(kinds))
            .order_by(run_events.c.id)
            .limit(limit)
        )
        with self._read("read the journal") as conn:
            return [dict(row) for row in conn.execute(query).mappings()]
