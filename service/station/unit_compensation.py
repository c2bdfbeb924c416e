"""The unit's own compensation registers: neutral during a calibration, then the approved
calibration written, saved, read back, and every write in the audit log.

A unit that corrects its output (``drivers.imu.compensation``) would be calibrated
on top of an unknown correction. So a calibration run reads both triads' registers
first, writes identity where they are not, journals what it found and puts it back
when the run ends, however it ends (identity is never saved: a power cycle also
brings the found values back). A resumed run takes what it found from its journal.

Writing a calibration takes an approved version: matrix K^-1 and bias b per triad,
written, saved to non-volatile memory, read back and compared. A unit that takes no
user calibration (Xsens, the in-process simulator) is refused with its format named.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from turncal.drivers.imu import Imu, ImuError
from turncal.drivers.imu.compensation import TRIADS, CompensatedImu, Compensation, Triad
from turncal.service.calibration.records import CalibrationRecord
from turncal.service.calibration.residuals import triad_parameters
from turncal.service.store import Store
from turncal.service.store.reviews import approval

READBACK_TOLERANCE = 1e-6
"""Largest relative difference of a read-back value from the one written."""

COMPENSATION_EVENT = "compensation"
"""Journal kind of what a calibration run found in a unit's registers."""


class CompensationRefused(RuntimeError):
    """The unit cannot take this write, or the version may not be written."""


Found = dict[Triad, Compensation]
AuditHook = Callable[[Triad, Compensation, str], None]
"""Records one register write: triad, values, purpose (``AuditWrite`` into the audit log)."""


@dataclass(frozen=True)
class WriteReport:
    """A calibration written into unit ``serial``: the values per triad (register order),
    what was there before, and the largest read-back difference."""

    serial: str
    version: int
    written: dict[Triad, Compensation]
    previous: dict[Triad, Compensation]
    readback_difference: float

    def as_json(self) -> dict[str, Any]:
        return {
            "serial": self.serial,
            "version": self.version,
            "saved": True,
            "readback_difference": self.readback_difference,
            "written": {t: c.values.tolist() for t, c in self.written.items()},
            "previous": {t: c.values.tolist() for t, c in self.previous.items()},
        }


async def neutralise(
    imu: Imu, found_before: Found | None, audit: AuditHook
) -> tuple[Found, bool] | None:
    """Identity into every triad that is not; (what the unit held, whether anything was
    written). ``found_before``: what a resumed run found the first time. None: the unit
    has no registers."""
    if not isinstance(imu, CompensatedImu):
        return None
    held = {triad: await imu.read_compensation(triad) for triad in TRIADS}
    found = found_before if found_before is not None else held
    wrote = False
    for triad in TRIADS:
        if not held[triad].is_identity():
            await imu.write_compensation(triad, Compensation.identity())
            audit(triad, Compensation.identity(), "identity while calibrating")
            wrote = True
    return found, wrote


async def restore(imu: Imu, found: Found, audit: AuditHook) -> None:
    """Put back what a calibration run found (not saved: it is what the unit saved)."""
    if not isinstance(imu, CompensatedImu):
        return
    for triad in TRIADS:
        if not found[triad].is_identity():
            await imu.write_compensation(triad, found[triad])
            audit(triad, found[triad], "restored after calibrating")


def found_in_journal(events: list[dict[str, Any]], slot: int) -> Found | None:
    """What the run's first look at the unit in ``slot`` found, from its journal."""
    for event in events:
        if event["kind"] == COMPENSATION_EVENT and event["data"]["slot"] == slot:
            found = event["data"]["found"]
            return {triad: Compensation.of_values(found[triad]) for triad in TRIADS}
    return None


def found_json(slot: int, serial: str, found: Found) -> dict[str, Any]:
    """The journal entry of what the unit held."""
    return {
        "slot": slot,
        "serial": serial,
        "found": {triad: found[triad].values.tolist() for triad in TRIADS},
    }


def compensation_of(record: CalibrationRecord) -> dict[Triad, Compensation]:
    """Per triad, the registers that undo the calibration: K^-1 and b."""
    undoing = {}
    for triad in TRIADS:
        scale, bias = triad_parameters(record, triad)
        undoing[triad] = Compensation.undoing(scale, bias)
    return undoing


def writable_version(store: Store, serial: str, version: int | None) -> CalibrationRecord:
    """The version to write (default: the active one); it must be approved."""
    record = store.calibration(serial, version)
    state = approval(store.reviews(serial), record.version)
    if state != "approved":
        raise CompensationRefused(
            f"unit {serial} v{record.version} is {state}: only an approved version is written"
        )
    return record


class AuditWrite:
    """Each register write of one unit into the audit log, as actor ``actor``."""

    def __init__(self, store: Store, actor: str, serial: str, context: dict[str, Any]) -> None:
        self.store, self.actor, self.serial, self.context = store, actor, serial, context

    def __call__(self, triad: Triad, compensation: Compensation, purpose: str) -> None:
        self.store.add_audit(
            self.actor,
            None,
            None,
            "WRITE",
            f"/units/{self.serial}/compensation/{triad}",
            200,
            {**self.context, "purpose": purpose, "values": compensation.values.tolist()},
        )


def compensated(imu: Imu, format_name: str, serial: str) -> CompensatedImu:
    """The IMU as one whose registers can be written, or CompensationRefused."""
    if not isinstance(imu, CompensatedImu):
        raise CompensationRefused(
            f"unit {serial}: a {format_name} unit takes no user calibration; "
            "its output is corrected by the consumer (export the calibration instead)"
        )
    return imu


async def write_calibration(
    imu: CompensatedImu, record: CalibrationRecord, audit: AuditHook
) -> WriteReport:
    """Write, save and read back the registers that undo ``record`` in the connected unit.

    A read-back that differs puts the previous values back (saved) and raises.
    """
    serial = record.serial
    previous = {triad: await imu.read_compensation(triad) for triad in TRIADS}
    target = compensation_of(record)
    for triad in TRIADS:
        await imu.write_compensation(triad, target[triad])
        audit(triad, target[triad], f"calibration v{record.version}")
    await imu.save_compensation()
    readback = {triad: await imu.read_compensation(triad) for triad in TRIADS}
    difference = max(target[t].largest_difference(readback[t]) for t in TRIADS)
    if not np.isfinite(difference) or difference > READBACK_TOLERANCE:
        for triad in TRIADS:
            await imu.write_compensation(triad, previous[triad])
            audit(triad, previous[triad], f"put back: v{record.version} read back wrong")
        await imu.save_compensation()
        raise ImuError(
            f"unit {serial}: v{record.version} read back {difference:.3g} away from what was "
            f"written (tolerance {READBACK_TOLERANCE:g}); the previous values are back"
        )
    return WriteReport(serial, record.version, target, previous, difference)
