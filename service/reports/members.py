"""Which units belong to a lot, and the calibration version each one is reported with.

A unit's home version is its active version, or its newest when none is active.
The unit belongs to the lot that the home version's run slot recorded, with the
part number recorded there; a unit never calibrated belongs to the lot it is
registered in. A unit calibrated in this lot whose home version was made in
another lot has moved: it is listed as such, and counted there, not here.
Values are in report units (service/units.py).
"""

from __future__ import annotations

from collections import defaultdict
from dataclasses import dataclass
from typing import Any, Literal

from turncal.service.calibration.records import CalibrationRecord
from turncal.service.calibration.units import report_scale, report_value
from turncal.service.plans.parts import PARAMETER_NAMES, TRIADS
from turncal.service.store.lots import LotContents
from turncal.service.store.reviews import approval

UnitStatus = Literal["passed", "failed", "no verdict", "revoked", "not calibrated"]
STATUSES: tuple[UnitStatus, ...] = ("passed", "failed", "no verdict", "revoked", "not calibrated")


@dataclass(frozen=True)
class ReportedCalibration:
    """One calibration version in report units, with where it was made and its review.

    ``approval`` is pending, approved or revoked; ``reviewed_by`` who made the last
    review of this version (empty while pending).
    """

    record: CalibrationRecord
    active: bool
    approval: str
    reviewed_by: str
    station: str
    profiles: tuple[tuple[str, str], ...]
    values: dict[str, float]
    sigmas: dict[str, float]
    residual_rms: dict[str, float]
    condition: dict[str, float]


@dataclass(frozen=True)
class UnitLine:
    """One unit of the lot: its status and the version it is reported with (if any)."""

    serial: str
    part: str
    status: UnitStatus
    calibration: ReportedCalibration | None
    note: str


@dataclass(frozen=True)
class Membership:
    """The lot's units, every version made in the lot of those units (by serial and
    version), and the units that moved to another lot: (serial, that lot)."""

    units: list[UnitLine]
    lot_versions: list[ReportedCalibration]
    moved: list[tuple[str, str]]


def _reported(
    record: CalibrationRecord,
    reviews: list[dict[str, Any]],
    active: bool,
    run: dict[str, Any],
) -> ReportedCalibration:
    """The version with its review state and its run's station and (name, hash) profiles."""
    own = [review for review in reviews if review["version"] == record.version]
    factors = {triad: report_scale(f"{triad}.b.x")[0] for triad in TRIADS}
    return ReportedCalibration(
        record=record,
        active=active,
        approval=approval(own, record.version),
        reviewed_by=own[-1]["actor"] if own else "",
        station=run["station"],
        profiles=tuple((profile["name"], profile["hash"]) for profile in run["profiles"]),
        values={name: report_value(name, record.params[name].estimate) for name in PARAMETER_NAMES},
        sigmas={
            name: record.params[name].sigma * report_scale(name)[0] for name in PARAMETER_NAMES
        },
        residual_rms={triad: record.residual_rms[triad] * factors[triad] for triad in TRIADS},
        condition={triad: record.condition[triad] for triad in TRIADS},
    )


def _status(entry: ReportedCalibration) -> UnitStatus:
    if entry.approval == "revoked":
        return "revoked"
    if entry.record.passed is None:
        return "no verdict"
    return "passed" if entry.record.passed else "failed"


def _slot_notes(contents: LotContents) -> dict[str, str]:
    """Per serial, why its newest run slot of the lot gave no calibration."""
    notes: dict[str, str] = {}
    for slot in contents.slots:  # oldest run first: the newest reason wins
        if slot["reason"]:
            notes[slot["serial"]] = f"run {slot['run_id']}: {slot['reason']}"
        else:
            notes.setdefault(slot["serial"], f"run {slot['run_id']}: slot {slot['status']}")
    return notes


def lot_membership(contents: LotContents, lot: str) -> Membership:
    """Sort the lot's candidate units into members (with their home version) and movers."""
    versions: dict[str, list[CalibrationRecord]] = defaultdict(list)
    for record in contents.calibrations:
        versions[record.serial].append(record)
    reviews: dict[str, list[dict[str, Any]]] = defaultdict(list)
    for review in contents.reviews:
        reviews[review["serial"]].append(review)
    notes = _slot_notes(contents)
    lines: list[UnitLine] = []
    lot_versions: list[ReportedCalibration] = []
    moved: list[tuple[str, str]] = []
    for unit in contents.units:
        serial = unit["serial"]
        own = versions[serial]
        active_id = contents.active_ids.get(serial)
        home = next((r for r in own if r.id == active_id), own[-1] if own else None)
        if home is None:
            if unit["lot"] == lot:
                note = notes.get(serial) or "no run of this lot yet"
                lines.append(UnitLine(serial, unit["part"], "not calibrated", None, note))
            continue
        home_lot, home_part = contents.origins[home.id or 0]
        if home_lot != lot:
            moved.append((serial, home_lot))
            continue
        entries = {
            record.version: _reported(
                record,
                reviews[serial],
                record.id == active_id,
                contents.runs[record.run_id],
            )
            for record in own
            if contents.origins[record.id or 0][0] == lot
        }
        lot_versions += entries.values()
        chosen = entries[home.version]
        note = "; ".join(str(failure["message"]) for failure in home.failures)
        if chosen.approval == "revoked":
            last = [r for r in reviews[serial] if r["version"] == home.version][-1]
            note = f"revoked by {last['actor']}" + (f": {last['reason']}" if last["reason"] else "")
        lines.append(UnitLine(serial, home_part, _status(chosen), chosen, note))
    return Membership(lines, lot_versions, moved)
