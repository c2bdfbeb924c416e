"""The station service's run engine: one run at a time on the table, in a background task.

It owns the drivers for the life of the process, checks them before each
run, journals every state change and window as it happens, and publishes
them as events. Pause is taken at the next checkpoint; abort and faults end
in a safe stop. At start-up a run found in progress is marked interrupted;
resuming it continues after its last committed window.
"""

from __future__ import annotations

import asyncio
import contextlib
import dataclasses
import hashlib
import json
import time
from collections.abc import AsyncIterator, Sequence
from contextlib import AbstractAsyncContextManager
from pathlib import Path
from typing import Any

from prometheus_client import CollectorRegistry

from turncal.drivers.imu import Imu, ImuError
from turncal.drivers.turntable import Turntable
from turncal.service.calibration.records import WindowRecord
from turncal.service.plans.parts import part_judge
from turncal.service.plans.profiles import Profile, predict_step_durations
from turncal.service.plans.station_file import StationConfig
from turncal.service.station.connections import StationDrivers
from turncal.service.station.events import Event, EventHub
from turncal.service.station.recorder import EngineJournal, EngineMetrics
from turncal.service.station.requests import (
    EngineError,
    IdempotencyConflict,
    InvalidState,
    StartRefused,
    StartRequest,
    TableBusy,
    UnknownRun,
    check_part,
    check_slots,
    load_profiles,
)
from turncal.service.station.run_view import LiveRun, run_calibrations, run_view
from turncal.service.station.runner import (
    RunError,
    RunJournal,
    SlotRequest,
    carry_out_run,
    plan_step_timeouts,
    register_run,
)
from turncal.service.station.sequencer import Progress, RunControl, RunHooks
from turncal.service.station.table_hold import AXES, TableAccess, TableUnavailable
from turncal.service.store import Store
from turncal.service.store.schema import utc_now
from turncal.service.store.store import ACTIVE_STATUSES

__all__ = [
    "EngineError",
    "Event",
    "IdempotencyConflict",
    "InvalidState",
    "RunEngine",
    "StartRefused",
    "StartRequest",
    "TableBusy",
    "UnknownRun",
]

CLOSE_TIMEOUT_S = 60.0


class RunEngine:
    """Runs on one station's table, one at a time, with their live state and events."""

    def __init__(
        self,
        station: StationConfig,
        store: Store,
        drivers: StationDrivers,
        raw_dir: Path | None = None,
        parts_dir: Path | None = None,
        profile_dir: Path | None = None,
    ) -> None:
        self.station = station
        self.store = store
        self.drivers = drivers
        self.raw_dir = raw_dir
        self.parts_dir = parts_dir
        self.profile_dir = profile_dir
        self.events = EventHub()
        self.registry = CollectorRegistry()
        self._metrics = EngineMetrics(self.registry)
        self.table = TableAccess(drivers.turntable, station.turntable.timeout_s, self._table_event)
        self._live: LiveRun | None = None
        self._start_lock = asyncio.Lock()
        self._imu_health: dict[int, dict[str, Any]] = {}
        self._steps_of_run: dict[int, int] = {}

    # -- life of the service ---------------------------------------------------

    async def open(self) -> list[int]:
        """Mark runs found in progress interrupted, bring the table to a safe stop, start
        watching it; the interrupted run ids."""
        interrupted = []
        for run in self.store.runs(station=self.station.name):
            if run["status"] in ACTIVE_STATUSES:
                reason = f"the service restarted while the run was {run['status']}"
                self._journal(run["id"]).state("interrupted", reason)
                interrupted.append(run["id"])
        async with self.table.lock:
            with contextlib.suppress(TableUnavailable):
                await self.table.connect()
                await self.table.safe_stop()
        for slot, imu in self.drivers.imus.items():
            try:
                async with asyncio.timeout(self.station.turntable.timeout_s * 5):
                    await imu.connect()
                self._imu_health[slot] = {"connected": True, "error": None}
            except (ImuError, OSError, TimeoutError) as error:
                self._imu_health[slot] = {"connected": False, "error": _text(error)}
        self.table.start_monitor()
        return interrupted

    async def close(self) -> None:
        """Stop a live run resumably (it ends interrupted), stop watching, close the links."""
        live = self._live
        if live is not None and live.task is not None:
            live.control.interrupt.set()
            with contextlib.suppress(Exception, asyncio.CancelledError):
                async with asyncio.timeout(CLOSE_TIMEOUT_S):
                    await live.task
        await self.table.stop_monitor()
        timeout_s = self.station.turntable.timeout_s
        links: list[Imu | Turntable] = [*self.drivers.imus.values(), self.drivers.turntable]
        for link in links:
            with contextlib.suppress(Exception):
                async with asyncio.timeout(timeout_s):
                    await link.close()

    def subscribe(self) -> AbstractAsyncContextManager[AsyncIterator[Event]]:
        """``async with engine.subscribe() as events: async for event in events``."""
        return self.events.subscribe()

    # -- runs ------------------------------------------------------------------

    async def start_run(
        self, request: StartRequest, actor: str, idempotency_key: str | None = None
    ) -> tuple[dict[str, Any], bool]:
        """Queue a run and start it in the background; (run view, created).

        A retried start with the same Idempotency-Key and body returns the
        run it started (created False).
        """
        async with self._start_lock:
            request_hash = hashlib.sha256(
                json.dumps(request.as_json(), sort_keys=True).encode()
            ).hexdigest()
            if idempotency_key is not None:
                found = self.store.idempotent_run(idempotency_key)
                if found is not None:
                    if found[0] != request_hash:
                        raise IdempotencyConflict(idempotency_key, found[1])
                    return self.describe_run(found[1]), False
            self._refuse_if_busy()
            profiles = load_profiles(self.profile_dir, request.profiles)
            check_part(request.part, self.parts_dir)
            requests = [
                SlotRequest(s.slot, s.serial, request.lot, request.part) for s in request.slots
            ]
            check_slots(self.station, requests)
            try:
                plan_step_timeouts(self.station, requests, profiles)
            except RunError as error:
                raise StartRefused("profiles", request.profiles, str(error)) from None
            run_id = register_run(
                self.store,
                self.station,
                requests,
                profiles,
                request=request.as_json(),
                created_by=actor,
                idempotency=None if idempotency_key is None else (idempotency_key, request_hash),
            )
            self._journal(run_id).event("state", {"status": "queued", "reason": None})
            self._metrics.runs_started.inc()
            self._launch(run_id, profiles, skip_steps=0)
        return self.describe_run(run_id), True

    async def pause(self, run_id: int, actor: str) -> dict[str, Any]:
        """Ask the live run to pause at its next checkpoint."""
        live = self._live_run(run_id, "pause")
        status = self.store.run(run_id)["status"]
        if status != "running":
            raise InvalidState(run_id, status, "pause")
        live.control.pause.set()
        self._journal(run_id).state("pausing", f"pause asked by {actor}")
        return self.describe_run(run_id)

    async def resume(self, run_id: int, actor: str) -> dict[str, Any]:
        """Continue a paused run, or an interrupted one after its last committed window."""
        status = self._run(run_id)["status"]
        live = self._live
        if status in ("paused", "pausing") and live is not None and live.run_id == run_id:
            if status == "paused":
                live.control.resume.set()
            else:
                live.control.pause.clear()
                self._journal(run_id).state("running", f"pause cancelled by {actor}")
            return self.describe_run(run_id)
        if status != "interrupted":
            raise InvalidState(run_id, status, "resume")
        async with self._start_lock:
            self._refuse_if_busy()
            profiles = self._resumable_profiles(run_id)
            skip = self._committed_steps(run_id)
            self._journal(run_id).state("queued", f"resumed by {actor}")
            self._launch(run_id, profiles, skip_steps=skip)
        return self.describe_run(run_id)

    async def abort(self, run_id: int, actor: str) -> dict[str, Any]:
        """Stop the live run now: the table is brought to a safe stop, windows kept."""
        live = self._live_run(run_id, "abort")
        live.control.abort.set()
        self._journal(run_id).state("aborting", f"abort asked by {actor}")
        return self.describe_run(run_id)

    def describe_run(self, run_id: int) -> dict[str, Any]:
        """The run view: state, progress, ETA and per-slot status."""
        run = self._run(run_id)
        live = self._live if self._live and self._live.run_id == run_id else None
        return run_view(self.store, run, live, self._total_steps(run))

    def list_runs(
        self, status: str | None = None, lot: str | None = None, limit: int = 100
    ) -> list[dict[str, Any]]:
        """Run views, newest first."""
        found = self.store.runs(station=self.station.name, status=status, lot=lot, limit=limit)
        return [self.describe_run(run["id"]) for run in reversed(found)]

    # -- the table ---------------------------------------------------------------

    def table_state(self) -> dict[str, Any]:
        """The table's last known angles, rates, interlock and mode."""
        return self.table.state()

    async def stop_table(self, actor: str) -> dict[str, Any]:
        """Stop the table now: a live run is aborted (and stops it); otherwise a safe stop."""
        live = self._live
        if live is not None and live.task is not None:
            live.control.abort.set()
            self._journal(live.run_id).state("aborting", f"table stop by {actor}")
            with contextlib.suppress(Exception, asyncio.CancelledError):
                async with asyncio.timeout(self.station.turntable.safe_stop_retry_s + 30.0):
                    await asyncio.shield(live.task)
            return self.table.state()
        async with self.table.lock:
            try:
                await self.table.safe_stop()
            except TableUnavailable as error:
                raise EngineError(str(error)) from None
        return self.table.state()

    async def jog(self, axis: str, delta_deg: float, actor: str) -> dict[str, Any]:
        """Move one axis by ``delta_deg`` (deg) between runs, within its position limits."""
        if axis not in AXES:
            raise StartRefused("axis", axis, f"expected one of {', '.join(AXES)}")
        self._refuse_if_busy()
        limits = self.station.turntable.limits.axes()[AXES.index(axis)]
        position = self.table.state()["position_deg"]
        if position is not None and limits.position_min_deg is not None:
            target = position[AXES.index(axis)] + delta_deg
            low, high = limits.position_min_deg, limits.position_max_deg
            if high is not None and not low <= target <= high:
                raise StartRefused(
                    "delta_deg",
                    delta_deg,
                    f"{axis} axis would reach {target:g} deg, outside [{low:g}, {high:g}] deg",
                )
        move_s = (
            abs(delta_deg) / limits.rate_max_deg_s
            + 2 * limits.rate_max_deg_s / limits.accel_max_deg_s2
        )
        async with self.table.lock:
            try:
                await self.table.jog(axis, delta_deg, move_s + 30.0)
            except TableUnavailable as error:
                raise EngineError(str(error)) from None
        return self.table.state()

    def health(self) -> dict[str, Any]:
        """Whether the table and the IMU links answered at their last check."""
        table = self.table.state()
        imus = {str(slot): state for slot, state in sorted(self._imu_health.items())}
        healthy = table["connected"] and all(state["connected"] for state in imus.values())
        live = self._live
        return {
            "status": "ok" if healthy else "degraded",
            "table": {"connected": table["connected"], "error": table["error"]},
            "imus": imus,
            "run_id": None if live is None else live.run_id,
        }

    # -- inside ----------------------------------------------------------------

    def _launch(self, run_id: int, profiles: list[Profile], skip_steps: int) -> None:
        limits = self.station.turntable.limits
        predicted = [t for p in profiles for t in predict_step_durations(p, limits)]
        live = LiveRun(run_id, profiles, RunControl(), predicted, skip_steps, time.monotonic())
        self._live = live
        self._metrics.run_active.set(1)
        live.task = asyncio.create_task(self._execute(live))

    async def _execute(self, live: LiveRun) -> None:
        journal = self._journal(live.run_id)
        try:
            async with self.table.lock:
                try:
                    await self.table.check()
                except TableUnavailable as error:
                    journal.state("failed", f"health check before the run: {error}")
                    return
                imus = await self._checked_imus(live.run_id, journal)
                hooks = RunHooks(
                    progress=lambda p: self._on_progress(live, p),
                    windows=lambda records: self._on_windows(journal, records),
                    reading=self.table.note_reading,
                    status=self.table.note_status,
                    paused=lambda: journal.state("paused", "paused at a checkpoint"),
                    resumed=lambda: journal.state("running", "resumed"),
                )
                with contextlib.suppress(RunError):
                    await carry_out_run(
                        self.station,
                        self.store,
                        self.drivers.turntable,
                        imus,
                        live.run_id,
                        live.profiles,
                        raw_dir=self.raw_dir,
                        hooks=hooks,
                        control=live.control,
                        journal=journal,
                        judge=part_judge(self.parts_dir),
                        skip_steps=live.skip_steps,
                    )
                with contextlib.suppress(TableUnavailable):
                    await self.table.poll()
        except Exception as error:  # the engine must outlive any run
            with contextlib.suppress(Exception):
                journal.state("failed", f"engine error: {_text(error)}")
        finally:
            status = self.store.run(live.run_id)["status"]
            self._metrics.runs_ended.labels(status=status).inc()
            self._metrics.run_active.set(0)
            for record in run_calibrations(self.store, live.run_id):
                journal.event(
                    "calibration",
                    {"serial": record.serial, "version": record.version, "passed": record.passed},
                )
            if self._live is live:
                self._live = None

    async def _checked_imus(self, run_id: int, journal: RunJournal) -> dict[int, Imu]:
        """The requested slots' IMUs that answer, reconnecting once; the others fail."""
        imus = {}
        timeout_s = self.station.turntable.timeout_s * 5
        for slot in self.store.run(run_id)["slots"]:
            if slot["status"] == "failed":
                continue
            imu = self.drivers.imus.get(slot["slot"])
            if imu is None:
                journal.slot(slot["slot"], "failed", f"slot {slot['slot']} has no IMU connection")
                continue
            try:
                async with asyncio.timeout(timeout_s):
                    await imu.identify()
            except (ImuError, OSError, TimeoutError):
                try:
                    with contextlib.suppress(Exception):
                        await imu.close()
                    async with asyncio.timeout(timeout_s):
                        await imu.connect()
                except (ImuError, OSError, TimeoutError) as error:
                    self._imu_health[slot["slot"]] = {"connected": False, "error": _text(error)}
                    reason = f"slot {slot['slot']}: IMU link: {_text(error)}"
                    journal.slot(slot["slot"], "failed", reason)
                    continue
            self._imu_health[slot["slot"]] = {"connected": True, "error": None}
            imus[slot["slot"]] = imu
        return imus

    def _on_progress(self, live: LiveRun, progress: Progress) -> None:
        live.progress = progress
        self._publish(live.run_id, "progress", dataclasses.asdict(progress))

    def _on_windows(self, journal: EngineJournal, records: Sequence[WindowRecord]) -> None:
        for record in records:
            self._metrics.windows.labels(slot=str(record.slot)).inc()
            self._metrics.rejected_frames.labels(slot=str(record.slot)).inc(record.rejected_frames)
            journal.event(
                "window",
                {
                    "window_id": record.id,
                    "slot": record.slot,
                    "sequence": record.sequence,
                    "profile": record.profile,
                    "step": record.step_index,
                    "kind": record.kind,
                    "sample_count": record.sample_count,
                    "duration_s": record.duration_s,
                    "rejected_frames": record.rejected_frames,
                    "lost_samples": record.lost_samples,
                },
            )

    def _table_event(self, state: dict[str, Any]) -> None:
        self.events.publish(Event(None, None, "table", utc_now(), state))
        if state["position_deg"] is not None:
            for axis, value in zip(AXES, state["position_deg"], strict=True):
                self._metrics.position.labels(axis=axis).set(value)

    def _publish(self, run_id: int | None, kind: str, data: dict[str, Any]) -> None:
        self.events.publish(Event(None, run_id, kind, utc_now(), data))

    def _journal(self, run_id: int) -> EngineJournal:
        return EngineJournal(self.store, run_id, self.events)

    def _total_steps(self, run: dict[str, Any]) -> int | None:
        if run["id"] not in self._steps_of_run:
            try:
                profiles = self._resumable_profiles(run["id"], run)
            except EngineError:
                return None
            self._steps_of_run[run["id"]] = sum(len(p.steps) for p in profiles)
        return self._steps_of_run[run["id"]]

    def _run(self, run_id: int) -> dict[str, Any]:
        try:
            run = self.store.run(run_id)
        except Exception:
            raise UnknownRun(run_id) from None
        if run["station"] != self.station.name:
            raise UnknownRun(run_id)
        return run

    def _live_run(self, run_id: int, action: str) -> LiveRun:
        run = self._run(run_id)
        if self._live is None or self._live.run_id != run_id:
            raise InvalidState(run_id, run["status"], action)
        return self._live

    def _refuse_if_busy(self) -> None:
        if self._live is not None:
            raise TableBusy(self._live.run_id, self.store.run(self._live.run_id)["status"])
        busy = self.store.running_run(self.station.name)
        if busy is not None:
            raise TableBusy(busy["id"], busy["status"])

    def _resumable_profiles(self, run_id: int, run: dict[str, Any] | None = None) -> list[Profile]:
        """The run's profiles as it recorded them; refused if a file changed since."""
        run = run or self._run(run_id)
        names = (run.get("request") or {}).get("profiles")
        if not names:
            raise InvalidState(run_id, run["status"], "resume (it was not started by the service)")
        profiles = load_profiles(self.profile_dir, names)
        recorded = [p["hash"] for p in run["profiles"]]
        if [p.hash for p in profiles] != recorded:
            raise InvalidState(
                run_id, run["status"], "resume (its profiles changed since it started)"
            )
        return profiles

    def _committed_steps(self, run_id: int) -> int:
        sequences = {w.sequence for w in self.store.windows(run_id)}
        return len(sequences)


def _text(error: BaseException) -> str:
    return f"{type(error).__name__}: {error}" if str(error) else type(error).__name__
