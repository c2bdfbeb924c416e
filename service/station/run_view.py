"""What the API shows of a run: state, progress, ETA, and each slot with its calibration.

Progress counts steps (1-based, over all profiles); the fraction weighs each
step by its predicted duration, so the ETA (host seconds) follows the pace of
the run so far, whatever the table's speed.
"""

from __future__ import annotations

import asyncio
import time
from dataclasses import dataclass
from typing import Any

from turncal.service.calibration.records import CalibrationRecord
from turncal.service.plans.profiles import Profile
from turncal.service.station.sequencer import Progress, RunControl
from turncal.service.store import Store


@dataclass
class LiveRun:
    """The run holding the table now."""

    run_id: int
    profiles: list[Profile]
    control: RunControl
    predicted_s: list[float]
    skip_steps: int
    started_host_s: float
    task: asyncio.Task[None] | None = None
    progress: Progress | None = None


def run_view(
    store: Store, run: dict[str, Any], live: LiveRun | None, total_steps: int | None
) -> dict[str, Any]:
    """The run as the API shows it; ``live`` when it holds the table now."""
    counts, steps_done = store.window_counts(run["id"])
    progress, eta = _progress(run, steps_done, live, total_steps)
    calibrations = {record.serial: record for record in run_calibrations(store, run["id"])}
    request = run.get("request") or {}
    first = run["slots"][0] if run["slots"] else {"lot": "", "part": ""}
    slots = []
    for slot in run["slots"]:
        record = calibrations.get(slot["serial"])
        slots.append(
            {
                "slot": slot["slot"],
                "serial": slot["serial"],
                "lot": slot["lot"],
                "part": slot["part"],
                "status": slot["status"],
                "reason": slot["reason"],
                "windows": counts.get(slot["slot"], 0),
                "calibration": None
                if record is None
                else {
                    "version": record.version,
                    "passed": record.passed,
                    "failures": record.failures,
                },
            }
        )
    return {
        "id": run["id"],
        "station": run["station"],
        "status": run["status"],
        "reason": run["reason"],
        "created_at": run["created_at"],
        "started_at": run["started_at"],
        "ended_at": run["ended_at"],
        "created_by": run.get("created_by"),
        "lot": request.get("lot", first["lot"]),
        "part": request.get("part", first["part"]),
        "profiles": run["profiles"],
        "progress": progress,
        "eta_s": eta,
        "slots": slots,
    }


def run_calibrations(store: Store, run_id: int) -> list[CalibrationRecord]:
    """The calibration versions a run produced, one per calibrated slot."""
    return store.run_calibrations(run_id)


def _progress(
    run: dict[str, Any],
    steps_done: int,
    live: LiveRun | None,
    total_steps: int | None,
) -> tuple[dict[str, Any], float | None]:
    if live is None:
        total = total_steps or steps_done
        progress = {
            "step": steps_done,
            "steps": total,
            "profile": None,
            "phase": run["status"],
            "window_fraction": 0.0,
            "fraction": steps_done / total if total else 0.0,
        }
        return progress, None
    predicted = live.predicted_s
    total_s = sum(predicted) or 1.0
    current = live.progress
    step = current.step if current else steps_done + 1
    within = current.window_fraction if current and current.phase != "moving" else 0.0
    done_s = sum(predicted[: max(step - 1, 0)]) + within * predicted[min(step, len(predicted)) - 1]
    fraction = min(done_s / total_s, 1.0)
    start_fraction = sum(predicted[: live.skip_steps]) / total_s
    gained = fraction - start_fraction
    elapsed = time.monotonic() - live.started_host_s
    eta = elapsed * (1.0 - fraction) / gained if gained > 0.01 else None
    progress = {
        "step": step,
        "steps": len(predicted),
        "profile": current.profile if current else None,
        "phase": current.phase if current else "starting",
        "window_fraction": within,
        "fraction": fraction,
    }
    return progress, eta
