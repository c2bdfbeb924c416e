"""The station service's Prometheus metrics: runs, windows, frames, table angles."""

from __future__ import annotations

from prometheus_client import CollectorRegistry, Counter, Gauge


class EngineMetrics:
    """The engine's Prometheus metrics, in the registry the API serves at /metrics."""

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
