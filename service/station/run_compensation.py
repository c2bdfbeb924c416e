"""A calibration run's side of the units' own compensation (``unit_compensation``): identity
before the run, journaled the first time, and what was found put back after it."""

from __future__ import annotations

import asyncio
from collections.abc import Mapping
from typing import Any

from turncal.drivers.imu import Imu, ImuError
from turncal.service.station.recorder import RunRecorder
from turncal.service.station.unit_compensation import (
    COMPENSATION_EVENT,
    AuditWrite,
    Found,
    found_in_journal,
    found_json,
    neutralise,
    restore,
)
from turncal.service.store import Store
from turncal.service.store.runs import RunRecord, SlotRequest


async def neutralise_unit(
    store: Store,
    timeout_s: float,
    run: RunRecord,
    request: SlotRequest,
    imu: Imu,
    events: list[dict[str, Any]],
    recorder: RunRecorder,
    neutral: dict[int, Found],
) -> str | None:
    """Identity into the unit's compensation (within ``timeout_s``); None, or why the slot
    cannot be calibrated."""
    before = found_in_journal(events, request.slot)
    audit = run_audit(store, run, request.slot, request.serial)
    try:
        async with asyncio.timeout(timeout_s):
            done = await neutralise(imu, before, audit)
    except (ImuError, OSError, TimeoutError) as error:
        return f"its compensation could not be set to identity: {error or type(error).__name__}"
    if done is not None:
        found, _ = done
        if before is None:
            recorder.event(COMPENSATION_EVENT, found_json(request.slot, request.serial, found))
        neutral[request.slot] = found
    return None


async def restore_units(
    store: Store,
    imus: Mapping[int, Imu],
    timeout_s: float,
    run: RunRecord,
    neutral: dict[int, Found],
    recorder: RunRecorder,
) -> None:
    """Put back what each unit held before the run; a unit that cannot be reached keeps
    identity until its next power cycle (identity was never saved), and the journal says so."""
    for slot, found in neutral.items():
        imu = imus[slot]
        serial = next(s.serial for s in run.slots if s.slot == slot)
        try:
            async with asyncio.timeout(timeout_s):
                await restore(imu, found, run_audit(store, run, slot, serial))
        except (ImuError, OSError, TimeoutError) as error:
            recorder.event(
                "compensation-not-restored",
                {"slot": slot, "serial": serial, "error": str(error) or type(error).__name__},
            )


def run_audit(store: Store, run: RunRecord, slot: int, serial: str) -> AuditWrite:
    """The audit of a run's writes into one unit, as who started the run (or its station)."""
    actor = run.created_by or run.station
    return AuditWrite(store, actor, serial, {"slot": slot, "run_id": run.id})
