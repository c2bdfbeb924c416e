"""How a run is recorded as it happens: the store's state, the journal, the live events.

Every state and slot change goes to the run's record in the store and to its
journal (an append-only event per change); the station service also publishes
each one to its subscribers. A move the run lifecycle does not have raises
``TransitionRefused`` before anything is journaled.
"""

from __future__ import annotations

from typing import Any

from turncal.service.station.events import Event, EventHub
from turncal.service.store import Store
from turncal.service.store.lifecycle import RunStatus, SlotStatus


class RunRecorder:
    """The record of one run: state, slots and events into the store, and out as events."""

    def __init__(self, store: Store, run_id: int, events: EventHub | None = None) -> None:
        self.store = store
        self.run_id = run_id
        self.events = events

    def state(self, status: RunStatus, reason: str | None = None) -> None:
        """The run moved to ``status``."""
        self.store.set_run_status(self.run_id, status, reason)
        self.event("state", {"status": status, "reason": reason})

    def slot(self, slot: int, status: SlotStatus, reason: str | None = None) -> None:
        """One slot moved to ``status`` (pending, running, completed, failed)."""
        self.store.set_slot_status(self.run_id, slot, status, reason)
        self.event("slot", {"slot": slot, "status": status, "reason": reason})

    def event(self, kind: str, data: dict[str, Any]) -> None:
        """Journal an event of the run and publish it."""
        event_id, at = self.store.add_event(self.run_id, kind, data)
        if self.events is not None:
            self.events.publish(Event(event_id, self.run_id, kind, at, data))
