"""The station service's run engine: one run at a time on the table, in a background task.

It owns the drivers for the life of the process, checks them before each
run, records every state change and window as it happens (``recorder.py``),
and publishes them as events. Every state change follows the run lifecycle
(``store/lifecycle.py``). Pause is taken at the next checkpoint; abort and
faults end in a safe stop. At start-up a run found in progress is marked
interrupted; resuming it continues after its last committed window.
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

from turncal.drivers.chamber import Chamber, ChamberError
from turncal.drivers.imu import Imu, ImuError
from turncal.drivers.turntable import Turntable
from turncal.service.calibration.records import WindowRecord
from turncal.service.plans.acceptance import CheckedPlan, PlanRefused, accept_plan
from turncal.service.plans.search_path import SearchPath
from turncal.service.plans.station_file import StationConfig
from turncal.service.station.connections import StationDrivers
from turncal.service.station.events import Event, EventHub
from turncal.service.station.heap import trim_heap
from turncal.service.station.metrics import EngineMetrics
from turncal.service.station.recorder import RunRecorder
from turncal.service.station.requests import (
    EngineError,
    IdempotencyConflict,
    InvalidState,
    StartRefused,
    TableBusy,
    UnknownRun,
    WriteRefused,
    check_part,
    check_slots,
    load_profiles,
)
from turncal.service.station.resume import recorded_profiles, reopen_run
from turncal.service.station.run_control import Progress, RunControl, RunHooks
from turncal.service.station.run_view import LiveRun, RunView, run_view, stored_run_view
from turncal.service.station.runner import RunContext, RunError, carry_out_run, queue_run
from turncal.service.station.table_hold import AXES, TableHold, TableUnavailable
from turncal.service.station.unit_compensation import CompensationRefused
from turncal.service.station.webhooks import WebhookMetrics, WebhookSender, webhook_secret
from turncal.service.station.write_unit import write_approved
from turncal.service.store import Store
from turncal.service.store.lifecycle import ACTIVE_STATUSES, RunStatus, allowed
from turncal.service.store.runs import ProfileRef, RunFilters, RunRecord, RunRequest
from turncal.service.store.schema import utc_now

__all__ = [
    "EngineError",
    "Event",
    "IdempotencyConflict",
    "InvalidState",
    "RunEngine",
    "StartRefused",
    "TableBusy",
    "UnknownRun",
    "WriteRefused",
]

CLOSE_TIMEOUT_S = 60.0
WRAP_UP_S = 10.0
"""Longest wait (host s) for an ended run's wrap-up before the next start is refused busy."""


class RunEngine:
    """Runs on one station's table, one at a time, with their live state and events."""

    def __init__(
        self,
        station: StationConfig,
        store: Store,
        drivers: StationDrivers,
        raw_dir: Path | None = None,
        search: SearchPath | None = None,
    ) -> None:
        self.station = station
        self.store = store
        self.drivers = drivers
        self.search = search or SearchPath.of(station)
        self.context = RunContext(station, drivers, store, raw_dir, self.search.part)
        self.events = EventHub()
        self.registry = CollectorRegistry()
        self._metrics = EngineMetrics(self.registry)
        self.table = TableHold(drivers.turntable, station.turntable.timeout_s, self._table_event)
        self._live: LiveRun | None = None
        self._start_lock = asyncio.Lock()
        self._imu_health: dict[int, dict[str, Any]] = {}
        self._chamber_health: dict[str, Any] | None = None  # None: no chamber, or not yet
        self._steps_of_plan: dict[tuple[tuple[str, ...], tuple[ProfileRef, ...]], int | None] = {}
        """Steps of a plan by its profiles' names and hashes (None: they changed since)."""
        hook_metrics = WebhookMetrics(self.registry)
        self.webhooks = [
            WebhookSender(hook, webhook_secret(hook), store, station.name, hook_metrics)
            for hook in station.webhook
        ]
        self._webhook_tasks: list[asyncio.Task[None]] = []

    # -- life of the service ---------------------------------------------------

    async def open(self) -> list[int]:
        """Mark runs found in progress interrupted, bring the table to a safe stop, start
        watching it and delivering the webhooks; the interrupted run ids."""
        interrupted = []
        for run in self.store.runs(station=self.station.name):
            if run.status in ACTIVE_STATUSES:
                reason = f"the service restarted while the run was {run.status}"
                self._recorder(run.id).state("interrupted", reason)
                interrupted.append(run.id)
        async with self.table.lock:
            with contextlib.suppress(TableUnavailable):
                await self.table.connect()
                await self.table.safe_stop()
        for slot, imu in self.drivers.imus.items():
            try:
                async with asyncio.timeout(self.station.turntable.timeout_s * 5):
                    await imu.connect()
                self._note_link(slot, None)
            except (ImuError, OSError, TimeoutError) as error:
                self._note_link(slot, _text(error))
        chamber = self.drivers.chamber
        if chamber is not None:
            try:
                async with asyncio.timeout(self.station.turntable.timeout_s * 5):
                    await chamber.connect()
                self._chamber_health = {"connected": True, "error": None}
            except (ChamberError, OSError, TimeoutError) as error:
                self._chamber_health = {"connected": False, "error": _text(error)}
        self.table.start_monitor()
        self._webhook_tasks = [hook.start() for hook in self.webhooks]
        return interrupted

    async def close(self) -> None:
        """Stop a live run resumably (it ends interrupted), stop watching and delivering,
        close the links."""
        live = self._live
        if live is not None and live.task is not None:
            live.control.interrupt.set()
            with contextlib.suppress(Exception, asyncio.CancelledError):
                async with asyncio.timeout(CLOSE_TIMEOUT_S):
                    await live.task
        await self.table.stop_monitor()
        for task in self._webhook_tasks:  # a delivery cut short is sent again at the next start
            task.cancel()
        await asyncio.gather(*self._webhook_tasks, return_exceptions=True)
        timeout_s = self.station.turntable.timeout_s
        links: list[Imu | Turntable | Chamber] = [
            *self.drivers.imus.values(),
            self.drivers.turntable,
        ]
        if self.drivers.chamber is not None:
            links.append(self.drivers.chamber)
        for link in links:
            with contextlib.suppress(Exception):
                async with asyncio.timeout(timeout_s):
                    await link.close()

    def subscribe(self) -> AbstractAsyncContextManager[AsyncIterator[Event]]:
        """``async with engine.subscribe() as events: async for event in events``."""
        return self.events.subscribe()

    # -- runs ------------------------------------------------------------------

    async def start_run(
        self, request: RunRequest, actor: str, idempotency_key: str | None = None
    ) -> tuple[RunView, bool]:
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
            await self._refuse_if_busy()
            profiles = load_profiles(self.search, request.profiles)
            limits = check_part(request.part, self.search)
            check_slots(self.station, request.slots)
            try:
                # a verification judges K = I, b = 0, not the part's limits
                plan = accept_plan(
                    profiles,
                    self.station.with_solver_mode(request.mode),
                    None if request.verify else limits,
                )
            except PlanRefused as error:
                raise StartRefused("profiles", list(request.profiles), str(error)) from None
            run_id = queue_run(
                self.context,
                request.slots,
                plan,
                request=request,
                created_by=actor,
                idempotency=None if idempotency_key is None else (idempotency_key, request_hash),
            )
            self._recorder(run_id).event("state", {"status": "queued", "reason": None})
            self._metrics.runs_started.inc()
            self._launch(run_id, plan, skip_steps=0)
        return self.describe_run(run_id), True

    async def pause(self, run_id: int, actor: str) -> RunView:
        """Ask the live run to pause at its next checkpoint."""
        live = self._live_run(run_id, "pause")
        self._require(self._run(run_id), "pausing", "pause")
        live.control.pause.set()
        self._recorder(run_id).state("pausing", f"pause asked by {actor}")
        return self.describe_run(run_id)

    async def resume(self, run_id: int, actor: str) -> RunView:
        """Continue a paused run, or a failed or interrupted one after its last committed
        window (``resume.py``)."""
        run = self._run(run_id)
        live = self._live
        if run.status in ("paused", "pausing") and live is not None and live.run_id == run_id:
            if run.status == "paused":
                live.control.resume.set()
            else:
                live.control.pause.clear()
                self._recorder(run_id).state("running", f"pause cancelled by {actor}")
            return self.describe_run(run_id)
        self._require(run, "queued", "resume")
        async with self._start_lock:
            await self._refuse_if_busy()
            plan = self._resumable_plan(run)
            skip = reopen_run(self.store, run_id, self._recorder(run_id), actor)
            self._launch(run_id, plan, skip_steps=skip)
        return self.describe_run(run_id)

    async def abort(self, run_id: int, actor: str) -> RunView:
        """Stop the live run now: the table is brought to a safe stop, windows kept."""
        live = self._live_run(run_id, "abort")
        run = self._run(run_id)
        if run.status != "aborting":
            self._require(run, "aborting", "abort")
            live.control.abort.set()
            self._recorder(run_id).state("aborting", f"abort asked by {actor}")
        return self.describe_run(run_id)

    def describe_run(self, run_id: int) -> RunView:
        """The run view: state, progress, ETA and per-slot status."""
        run = self._run(run_id)
        live = self._live if self._live and self._live.run_id == run_id else None
        return run_view(self.store, run, live, self._total_steps(run))

    def list_runs(self, filters: RunFilters | None = None, limit: int = 100) -> list[RunView]:
        """Views of the newest ``limit`` runs that pass ``filters``, newest first, read in
        five queries whatever their number. Without a station filter, this station's."""
        chosen = filters or RunFilters()
        station = chosen.station or self.station.name
        found = self.store.runs(station=station, limit=limit, **chosen.store_filters())
        ids = [run.id for run in found]
        counts = self.store.window_counts_of(ids)
        made = self.store.calibrations_of_runs(ids)
        live = self._live
        return [
            stored_run_view(
                run,
                counts.get(run.id, ({}, 0)),
                made.get(run.id, []),
                live if live is not None and live.run_id == run.id else None,
                self._total_steps(run),
            )
            for run in reversed(found)
        ]

    # -- the table ---------------------------------------------------------------

    def table_state(self) -> dict[str, Any]:
        """The table's last known angles, rates, interlock and mode."""
        return self.table.state()

    async def stop_table(self, actor: str) -> dict[str, Any]:
        """Stop the table now: a live run is aborted (and stops it); otherwise a safe stop."""
        live = self._live
        if live is not None and live.task is not None:
            live.control.abort.set()
            if allowed(self._run(live.run_id).status, "aborting"):
                self._recorder(live.run_id).state("aborting", f"table stop by {actor}")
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

    async def write_unit(
        self, serial: str, slot: int, version: int | None, actor: str
    ) -> dict[str, Any]:
        """Write ``serial``'s approved version into the unit in ``slot`` (refused while a run
        holds the table: its units' registers are the run's); the write's report."""
        async with self._start_lock:
            await self._refuse_if_busy()
            imu = self.drivers.imus.get(slot)
            if imu is None:
                raise StartRefused("slot", slot, "the station has no IMU link in this slot")
            config = self.station.slot_by_id(slot)
            try:
                report = await write_approved(
                    imu,
                    config.format,
                    self.store,
                    slot,
                    serial,
                    version,
                    actor,
                    self.station.turntable.timeout_s,
                )
            except CompensationRefused as error:
                raise WriteRefused(str(error)) from None
            except (ImuError, OSError) as error:
                self._note_link(slot, _text(error))
                raise EngineError(f"unit {serial} in slot {slot}: {error}") from None
        return report.as_json()

    async def jog(self, axis: str, delta_deg: float, actor: str) -> dict[str, Any]:
        """Move one axis by ``delta_deg`` (deg) between runs, within its position limits."""
        if axis not in AXES:
            raise StartRefused("axis", axis, f"expected one of {', '.join(AXES)}")
        await self._refuse_if_busy()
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
        chamber = self._chamber_health
        healthy = table["connected"] and all(state["connected"] for state in imus.values())
        healthy = healthy and (chamber is None or chamber["connected"])
        live = self._live
        return {
            "status": "ok" if healthy else "degraded",
            "table": {"connected": table["connected"], "error": table["error"]},
            "imus": imus,
            "chamber": chamber,
            "run_id": None if live is None else live.run_id,
        }

    # -- inside ----------------------------------------------------------------

    def _launch(self, run_id: int, plan: CheckedPlan, skip_steps: int) -> None:
        live = LiveRun(run_id, plan, RunControl(), skip_steps, time.monotonic())
        self._live = live
        self._steps_of_plan[_plan_key(self.store.run(run_id))] = plan.steps
        self._metrics.run_active.set(1)
        live.task = asyncio.create_task(self._execute(live))

    async def _execute(self, live: LiveRun) -> None:
        recorder = self._recorder(live.run_id)
        try:
            async with self.table.lock:
                try:
                    await self.table.check()
                except TableUnavailable as error:
                    recorder.state("failed", f"health check before the run: {error}")
                    return
                hooks = RunHooks(
                    progress=lambda p: self._on_progress(live, p),
                    windows=lambda records: self._on_windows(recorder, records),
                    reading=self.table.note_reading,
                    status=self.table.note_status,
                    paused=lambda: recorder.state("paused", "paused at a checkpoint"),
                    resumed=lambda: recorder.state("running", "resumed"),
                    link=self._note_link,
                )
                with contextlib.suppress(RunError):
                    await carry_out_run(
                        self.context,
                        live.run_id,
                        live.plan,
                        hooks,
                        live.control,
                        recorder,
                        skip_steps=live.skip_steps,
                    )
                with contextlib.suppress(TableUnavailable):
                    await self.table.poll()
        except Exception as error:  # the engine must outlive any run
            with contextlib.suppress(Exception):
                recorder.state("failed", f"engine error: {_text(error)}")
        finally:
            status = self.store.run(live.run_id).status
            self._metrics.runs_ended.labels(status=status).inc()
            self._metrics.run_active.set(0)
            for record in self.store.run_calibrations(live.run_id):
                recorder.event(
                    "calibration",
                    {"serial": record.serial, "version": record.version, "passed": record.passed},
                )
            if self._live is live:
                self._live = None
            trim_heap()  # the run's buffers are freed: their pages go back

    def _note_link(self, slot: int, problem: str | None) -> None:
        self._imu_health[slot] = {"connected": problem is None, "error": problem}

    def _on_progress(self, live: LiveRun, progress: Progress) -> None:
        live.progress = progress
        self._publish(live.run_id, "progress", dataclasses.asdict(progress))

    def _on_windows(self, recorder: RunRecorder, records: Sequence[WindowRecord]) -> None:
        for record in records:
            self._metrics.windows.labels(slot=str(record.slot)).inc()
            self._metrics.rejected_frames.labels(slot=str(record.slot)).inc(record.rejected_frames)
            recorder.event(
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

    def _recorder(self, run_id: int) -> RunRecorder:
        return RunRecorder(self.store, run_id, self.events)

    def _total_steps(self, run: RunRecord) -> int | None:
        """The steps of the run's plan: known since a launch of the same plan, or from its
        profiles (the same names and hashes have the same steps; None when they changed)."""
        plan = _plan_key(run)
        if plan not in self._steps_of_plan:
            try:
                profiles = recorded_profiles(run, self.search)
            except RunError:
                self._steps_of_plan[plan] = None
            else:
                self._steps_of_plan[plan] = sum(len(p.steps) for p in profiles)
        return self._steps_of_plan[plan]

    def _run(self, run_id: int) -> RunRecord:
        try:
            run = self.store.run(run_id)
        except Exception:
            raise UnknownRun(run_id) from None
        if run.station != self.station.name:
            raise UnknownRun(run_id)
        return run

    def _require(self, run: RunRecord, target: RunStatus, action: str) -> None:
        """InvalidState unless the lifecycle lets the run move to ``target``."""
        if not allowed(run.status, target):
            raise InvalidState(run.id, run.status, action)

    def _live_run(self, run_id: int, action: str) -> LiveRun:
        run = self._run(run_id)
        if self._live is None or self._live.run_id != run_id:
            raise InvalidState(run_id, run.status, action)
        return self._live

    async def _refuse_if_busy(self) -> None:
        """TableBusy while a run holds the table. A run already in a terminal state is
        let finish its wrap-up first (a last table poll, its calibration events), so that
        a client starting the next run the moment it sees one end is not refused."""
        live = self._live
        ended = live is not None and self.store.run(live.run_id).status not in ACTIVE_STATUSES
        if live is not None and live.task is not None and ended:
            with contextlib.suppress(TimeoutError):
                await asyncio.wait_for(asyncio.shield(live.task), WRAP_UP_S)
        if self._live is not None:
            raise TableBusy(self._live.run_id, self.store.run(self._live.run_id).status)
        busy = self.store.running_run(self.station.name)
        if busy is not None:
            raise TableBusy(busy.id, busy.status)

    def _resumable_plan(self, run: RunRecord) -> CheckedPlan:
        if run.request is None:
            raise InvalidState(run.id, run.status, "resume (it was not started by the service)")
        try:
            return accept_plan(recorded_profiles(run, self.search), self.station)
        except (RunError, PlanRefused) as error:
            raise InvalidState(run.id, run.status, f"resume ({error})") from None


def _plan_key(run: RunRecord) -> tuple[tuple[str, ...], tuple[ProfileRef, ...]]:
    """A run's plan as its profiles' names (as asked) and their names and hashes."""
    return (run.request.profiles if run.request is not None else (), run.profiles)


def _text(error: BaseException) -> str:
    return f"{type(error).__name__}: {error}" if str(error) else type(error).__name__
