"""Everything the store knows about one IMU lot, read in one transaction for its report."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from sqlalchemy import and_, select

from service.records import CalibrationRecord
from service.store.base import StoreBase
from service.store.rows import calibration_from_row
from service.store.schema import (
    active_calibrations,
    calibration_reviews,
    calibrations,
    run_slots,
    runs,
    units,
)


@dataclass(frozen=True)
class LotContents:
    """The rows behind a lot report.

    ``units``: the units registered in the lot or calibrated in one of its run
    slots, by serial. ``calibrations``: every version made in a run slot of the
    lot, by serial and version. ``active_ids``: serial -> the id of its active
    calibration (any lot). ``reviews``: serial, version, action, actor, reason,
    at, oldest first. ``runs``: run id -> station, profiles, created_at,
    ended_at. ``slots``: the lot's run slots (run_id, serial, status, reason).
    """

    lot: str
    units: list[dict[str, Any]]
    calibrations: list[CalibrationRecord]
    active_ids: dict[str, int]
    reviews: list[dict[str, Any]]
    runs: dict[int, dict[str, Any]]
    slots: list[dict[str, Any]]


class LotTables(StoreBase):
    """Reads across units, runs, calibrations and reviews for one lot."""

    def lot_contents(self, lot: str) -> LotContents:
        """The lot's units, calibration versions, reviews, runs and slots (empty if unknown)."""
        in_lot_slot = and_(
            run_slots.c.run_id == calibrations.c.run_id,
            run_slots.c.serial == calibrations.c.serial,
        )
        lot_versions = (
            select(calibrations)
            .join(run_slots, in_lot_slot)
            .where(run_slots.c.lot == lot)
            .order_by(calibrations.c.serial, calibrations.c.version)
        )
        calibrated = select(run_slots.c.serial).where(run_slots.c.lot == lot)
        lot_units = (
            select(units)
            .where((units.c.lot == lot) | units.c.serial.in_(calibrated))
            .order_by(units.c.serial)
        )
        serials = select(lot_units.subquery().c.serial)
        active = select(active_calibrations).where(active_calibrations.c.serial.in_(serials))
        reviews = (
            select(
                calibrations.c.serial,
                calibrations.c.version,
                calibration_reviews.c.action,
                calibration_reviews.c.actor,
                calibration_reviews.c.reason,
                calibration_reviews.c.at,
            )
            .join(calibrations, calibrations.c.id == calibration_reviews.c.calibration_id)
            .where(calibrations.c.serial.in_(serials))
            .order_by(calibration_reviews.c.id)
        )
        slots = (
            select(run_slots.c.run_id, run_slots.c.serial, run_slots.c.status, run_slots.c.reason)
            .where(run_slots.c.lot == lot)
            .order_by(run_slots.c.run_id, run_slots.c.slot)
        )
        lot_runs = select(
            runs.c.id, runs.c.station, runs.c.profiles, runs.c.created_at, runs.c.ended_at
        ).where(runs.c.id.in_(select(run_slots.c.run_id).where(run_slots.c.lot == lot)))
        with self._read(f"read lot {lot}") as conn:
            return LotContents(
                lot=lot,
                units=[dict(row) for row in conn.execute(lot_units).mappings()],
                calibrations=[
                    calibration_from_row(row) for row in conn.execute(lot_versions).mappings()
                ],
                active_ids={row.serial: row.calibration_id for row in conn.execute(active)},
                reviews=[dict(row) for row in conn.execute(reviews).mappings()],
                runs={row["id"]: dict(row) for row in conn.execute(lot_runs).mappings()},
                slots=[dict(row) for row in conn.execute(slots).mappings()],
            )
