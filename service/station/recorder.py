"""How the engine records a run: store the change, journal it, publish it; and its metrics."""

from __future__ import annotations

from typing import Any

from prometheus_client import CollectorRegistry, Counter, Gauge

from turncal.service.station.events import Event, EventHub
from turncal.service.station.runner import RunJournal
from turncal.service.store import Store


class EngineJournal(RunJournal):
    """Store the change, journal it, and publish it as an event."""

    def __init__(self, store: Store, run_id: int, events: EventHub) -> None:
        super().__init__(store, run_id)
        self.events = events

    def state(self, status: str, reason: str | None = None) -> None:
        super().state(status, reason)
        self.event("state", {"status": status, "reason": reason})

    def slot(self, slot: int, status: str, reason: str | None = None) -> None:
        super().slot(slot, status, reason)
        self.event("slot", {"slot": slot, "status": status, "reason": reason})

    def event(self, kind: str, data: dict[str, Any]) -> None:
        event_id, at = self.store.add_event(self.run_id, kind, data)
        self.events.publish(Event(event_id, self.run_id, kind, at, data))


class EngineMetrics:
    """The engine's Prometheus metrics."""

    def __init__(self, registry: CollectorRegistry) -> None:
        self.runs_started = Counter("turncal_runs_started", "Runs started.", registry=registry)
        self.runs_ended = Counter(
            "turncal_runs_ended", "Runs ended, by final status.", ["status"], registry=registry
        )
        self.run_active = Gauge(
            "turncal_run_active", "1 while a run holds the table.", registry=registry
        )
        self.windows = Counter(
            "turncal_windows_committed", "Windows committed.", ["slot"], registry=registry
        )
        self.rejected_frames = Counter(
            "turncal_rejected_frames",
            "IMU frames rejected in windows.",
            ["slot"],
            registry=registry,
        )
        self.position = Gauge(
            "turncal_table_position_deg",
            "Last known table angle (deg).",
            ["axis"],
            registry=registry,
        )
