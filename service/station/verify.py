"""A verification run's end: each unit solved as if calibrated again, the solve judged
against K = I and b = 0 (``calibration.verification``), no calibration version stored.

The version checked is the unit's active one, which must be approved: the version a
write puts into the unit (``unit_compensation.write_calibration``). The check goes
into the run's journal as a ``verification`` event; a unit that fails it fails its
slot with the worst parameter named.
"""

from __future__ import annotations

import asyncio
from collections.abc import Sequence

from turncal.service.calibration.calibrate import calibration_record
from turncal.service.calibration.verification import Verification, verify_written
from turncal.service.plans.station_file import parse_station
from turncal.service.station.recorder import RunRecorder
from turncal.service.station.unit_compensation import CompensationRefused, writable_version
from turncal.service.store import Store, StoreError

VERIFICATION_EVENT = "verification"


async def verify_slots(
    store: Store, run_id: int, slots: Sequence[int], recorder: RunRecorder
) -> dict[int, Verification]:
    """Check each of ``slots`` of the run; the checks of the slots that could be solved."""
    run = store.run(run_id)
    solver = parse_station(run.config, f"station file of run {run.id}").solver
    checks = {}
    for slot in run.slots:
        if slot.slot not in slots:
            continue
        try:
            written = writable_version(store, slot.serial, None)
        except (CompensationRefused, StoreError) as error:
            recorder.slot(slot.slot, "failed", f"nothing to verify: {error}")
            continue
        windows = store.windows(run.id, slot=slot.slot)
        try:
            check = await asyncio.to_thread(
                calibration_record,
                slot.serial,
                run.id,
                run.profile_hash,
                windows,
                solver.bias_drift,
                None,
                solver.mode,
            )
        except Exception as error:
            recorder.slot(slot.slot, "failed", f"solve failed: {type(error).__name__}: {error}")
            continue
        verification = verify_written(check, written)
        recorder.event(VERIFICATION_EVENT, {"slot": slot.slot, **verification.as_json()})
        checks[slot.slot] = verification
        if verification.passed:
            recorder.slot(slot.slot, "completed")
        else:
            recorder.slot(slot.slot, "failed", verification.summary())
    return checks
