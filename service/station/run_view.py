"""What the station service shows of a run: state, progress, ETA, each slot with its verdict.

Progress counts steps (1-based, over all profiles); the fraction weighs each
step by its predicted duration, so the ETA (host seconds) follows the pace of
the run so far, whatever the table's speed. These records are the API's
response models as they are.
"""

from __future__ import annotations

import asyncio
import time
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Annotated

from pydantic import Field

from turncal.service.calibration.records import CalibrationRecord
from turncal.service.plans.acceptance import CheckedPlan
from turncal.service.plans.parts import Failure
from turncal.service.station.run_control import Progress, RunControl
from turncal.service.store import Store
from turncal.service.store.lifecycle import RunStatus, SlotStatus
from turncal.service.store.runs import ProfileRef, RunRecord


@dataclass
class LiveRun:
    """The run holding the table now."""

    run_id: int
    plan: CheckedPlan
    control: RunControl
    skip_steps: int
    started_host_s: float
    task: asyncio.Task[None] | None = None
    progress: Progress | None = None


@dataclass(frozen=True)
class RunProgress:
    """Where a run is: step (1-based) of steps, fraction of the current window and of the run."""

    step: int
    steps: int
    profile: str | None
    phase: str | None
    window_fraction: float
    fraction: float


@dataclass(frozen=True)
class SlotVerdict:
    """The calibration a slot produced and its verdict against the part's limits."""

    version: int
    passed: bool | None
    failures: tuple[Failure, ...]


@dataclass(frozen=True)
class SlotView:
    slot: int
    serial: str
    lot: str
    part: str
    status: SlotStatus
    reason: str | None
    windows: int
    calibration: SlotVerdict | None


@dataclass(frozen=True)
class RunView:
    """A run as the API shows it. Times are UTC ISO-8601."""

    id: int
    station: str
    status: RunStatus
    reason: str | None
    created_at: str
    started_at: str | None
    ended_at: str | None
    created_by: Annotated[
        str | None, Field(description="Key name of who started it (null: the CLI).")
    ]
    lot: str
    part: str
    profiles: tuple[ProfileRef, ...]
    progress: RunProgress
    eta_s: Annotated[float | None, Field(description="Seconds until the run ends, when known.")]
    slots: tuple[SlotView, ...]


def run_view(
    store: Store, run: RunRecord, live: LiveRun | None, total_steps: int | None
) -> RunView:
    """The run as the API shows it; ``live`` when it holds the table now."""
    counts = store.window_counts(run.id)
    return stored_run_view(run, counts, store.run_calibrations(run.id), live, total_steps)


def stored_run_view(
    run: RunRecord,
    window_counts: tuple[dict[int, int], int],
    calibrations: Sequence[CalibrationRecord],
    live: LiveRun | None,
    total_steps: int | None,
) -> RunView:
    """The view of a run from what the store holds of it (``Store.window_counts`` and
    the calibrations made from it), read beforehand: many runs' in a few queries."""
    counts, steps_done = window_counts
    progress, eta = _progress(run, steps_done, live, total_steps)
    made = {record.serial: record for record in calibrations}
    slots = tuple(
        SlotView(
            slot=slot.slot,
            serial=slot.serial,
            lot=slot.lot,
            part=slot.part,
            status=slot.status,
            reason=slot.reason,
            windows=counts.get(slot.slot, 0),
            calibration=_verdict(made.get(slot.serial)),
        )
        for slot in run.slots
    )
    return RunView(
        id=run.id,
        station=run.station,
        status=run.status,
        reason=run.reason,
        created_at=run.created_at,
        started_at=run.started_at,
        ended_at=run.ended_at,
        created_by=run.created_by,
        lot=run.lot,
        part=run.part,
        profiles=run.profiles,
        progress=progress,
        eta_s=eta,
        slots=slots,
    )


def _verdict(record: CalibrationRecord | None) -> SlotVerdict | None:
    if record is None:
        return None
    failures = tuple(Failure(**failure) for failure in record.failures)
    return SlotVerdict(record.version, record.passed, failures)


def _progress(
    run: RunRecord, steps_done: int, live: LiveRun | None, total_steps: int | None
) -> tuple[RunProgress, float | None]:
    if live is None:
        total = total_steps or steps_done
        fraction = steps_done / total if total else 0.0
        return RunProgress(steps_done, total, None, run.status, 0.0, fraction), None
    predicted = live.plan.predicted_s
    total_s = sum(predicted) or 1.0
    current = live.progress
    step = current.step if current else steps_done + 1
    in_window = current is not None and current.phase not in ("moving", "soaking")
    within = current.window_fraction if current is not None and in_window else 0.0
    done_s = sum(predicted[: max(step - 1, 0)]) + within * predicted[min(step, len(predicted)) - 1]
    fraction = min(done_s / total_s, 1.0)
    start_fraction = sum(predicted[: live.skip_steps]) / total_s
    gained = fraction - start_fraction
    elapsed = time.monotonic() - live.started_host_s
    eta = elapsed * (1.0 - fraction) / gained if gained > 0.01 else None
    progress = RunProgress(
        step=step,
        steps=len(predicted),
        profile=current.profile if current else None,
        phase=current.phase if current else "starting",
        window_fraction=within,
        fraction=fraction,
    )
    return progress, eta
