"""Everything the store knows about one IMU lot, read in one transaction for its report."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from sqlalchemy import and_, select

from turncal.service.calibration.records import CalibrationRecord
from turncal.service.store.base import StoreBase
from turncal.service.store.reviews import review_rows
from turncal.service.store.rows import calibration_from_row
from turncal.service.store.schema import (
    active_calibrations,
    calibrations,
    run_slots,
    runs,
    units,
)


@dataclass(frozen=True)
class LotContents:
    """The rows behind a lot report.

    ``units``: the units registered in the lot or with a run slot in it, by
    serial. ``calibrations``: every version of those units, in any lot, by serial
    and version; ``origins`` gives each version's (lot, part) by calibration id,
    as its run slot recorded them. ``active_ids``: serial -> the id of its active
    calibration. ``reviews``: serial, version, action, actor, reason, at, oldest
    first. ``runs``: run id -> station, profiles, created_at, ended_at, for every
    run of those versions. ``slots``: the lot's run slots (run_id, serial, status,
    reason), oldest run first.
    """

    units: list[dict[str, Any]]
    calibrations: list[CalibrationRecord]
    origins: dict[int, tuple[str, str]]
    active_ids: dict[str, int]
    reviews: list[dict[str, Any]]
    runs: dict[int, dict[str, Any]]
    slots: list[dict[str, Any]]


class LotTables(StoreBase):
    """Reads across units, runs, calibrations and reviews for one lot."""

    def lot_contents(self, lot: str) -> LotContents:
        """The lot's units with all their versions, reviews, runs and slots (empty if unknown)."""
        slotted = select(run_slots.c.serial).where(run_slots.c.lot == lot)
        lot_units = (
            select(units)
            .where((units.c.lot == lot) | units.c.serial.in_(slotted))
            .order_by(units.c.serial)
        )
        serials = select(lot_units.subquery().c.serial)
        versions = (
            select(
                calibrations, run_slots.c.lot.label("slot_lot"), run_slots.c.part.label("slot_part")
            )
            .join(
                run_slots,
                and_(
                    run_slots.c.run_id == calibrations.c.run_id,
                    run_slots.c.serial == calibrations.c.serial,
                ),
            )
            .where(calibrations.c.serial.in_(serials))
            .order_by(calibrations.c.serial, calibrations.c.version)
        )
        active = select(active_calibrations).where(active_calibrations.c.serial.in_(serials))
        slots = (
            select(run_slots.c.run_id, run_slots.c.serial, run_slots.c.status, run_slots.c.reason)
            .where(run_slots.c.lot == lot)
            .order_by(run_slots.c.run_id, run_slots.c.slot)
        )
        version_runs = select(calibrations.c.run_id).where(calibrations.c.serial.in_(serials))
        lot_runs = select(
            runs.c.id, runs.c.station, runs.c.profiles, runs.c.created_at, runs.c.ended_at
        ).where(runs.c.id.in_(version_runs))
        with self._read(f"read lot {lot}") as conn:
            version_rows = list(conn.execute(versions).mappings())
            return LotContents(
                units=[dict(row) for row in conn.execute(lot_units).mappings()],
                calibrations=[calibration_from_row(row) for row in version_rows],
                origins={row["id"]: (row["slot_lot"], row["slot_part"]) for row in version_rows},
                active_ids={row.serial: row.calibration_id for row in conn.execute(active)},
                reviews=review_rows(conn, calibrations.c.serial.in_(serials)),
                runs={row["id"]: dict(row) for row in conn.execute(lot_runs).mappings()},
                slots=[dict(row) for row in conn.execute(slots).mappings()],
            )
