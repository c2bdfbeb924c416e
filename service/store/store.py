"""The persistent store: units, windows and calibration versions, and every table group.

SQLAlchemy Core only, so that PostgreSQL can take over from the embedded
SQLite file. Every public method is one transaction: it either happens whole
or not at all, and every failure surfaces as a one-line StoreError.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from types import TracebackType
from typing import Any

from sqlalchemy import ColumnElement, Engine, and_, func, insert, select, update
from sqlalchemy.engine import URL, Connection, make_url
from sqlalchemy.exc import SQLAlchemyError

from turncal.service.calibration.records import CalibrationRecord, WindowRecord
from turncal.service.store.audit import AuditTables
from turncal.service.store.base import PASSWORD_IN_URL, StoreError, reason
from turncal.service.store.journal import JournalTables
from turncal.service.store.keys import KeyTables
from turncal.service.store.lots import LotTables
from turncal.service.store.migrations import SchemaVersionError, schema_version, upgrade
from turncal.service.store.outbox import OutboxTables
from turncal.service.store.reviews import ReviewTables, approval
from turncal.service.store.rows import (
    activate,
    calibration_from_row,
    calibration_row,
    require_unit,
    window_from_row,
    window_row,
)
from turncal.service.store.runs import RunTables
from turncal.service.store.schema import (
    active_calibrations,
    begin_write,
    calibration_reviews,
    calibrations,
    create_store_engine,
    run_slots,
    units,
    utc_now,
    windows,
)


class Store(
    RunTables, KeyTables, AuditTables, JournalTables, LotTables, ReviewTables, OutboxTables
):
    """Access to one database; open it with ``Store.open``."""

    @classmethod
    def open(cls, target: str | Path) -> Store:
        """Open a store at a file path or a SQLAlchemy URL, creating or upgrading it."""
        text = str(target)
        shown = PASSWORD_IN_URL.sub(r"\1***@", text)
        engine: Engine | None = None
        try:
            if "://" in text:
                url = make_url(text)
            else:
                path = Path(target)
                if path.is_dir():
                    raise StoreError(f"cannot open store at {shown}: it is a directory")
                path.parent.mkdir(parents=True, exist_ok=True)
                url = URL.create("sqlite", database=str(path))
            engine = create_store_engine(url)
            upgrade(engine)
            _check_writable(engine)
        except (ImportError, OSError, SQLAlchemyError, SchemaVersionError) as exc:
            if engine is not None:
                engine.dispose()
            raise StoreError(f"cannot open store at {shown}: {reason(exc)}") from exc
        return cls(engine)

    def close(self) -> None:
        """Release every pooled connection."""
        self._engine.dispose()

    def __enter__(self) -> Store:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        traceback: TracebackType | None,
    ) -> None:
        self.close()

    # -- units ---------------------------------------------------------------

    def add_unit(self, serial: str, part: str, lot: str) -> None:
        """Register a unit, or update the part and lot of a known one."""
        with self._write(f"add unit {serial}") as conn:
            changed = conn.execute(
                update(units).where(units.c.serial == serial).values(part=part, lot=lot)
            )
            if changed.rowcount == 0:
                conn.execute(
                    insert(units).values(serial=serial, part=part, lot=lot, created_at=utc_now())
                )

    def unit(self, serial: str) -> dict[str, Any] | None:
        """The unit with this serial, or None."""
        with self._read(f"read unit {serial}") as conn:
            row = conn.execute(select(units).where(units.c.serial == serial)).mappings().first()
        return None if row is None else dict(row)

    def unit_of_version(self, record: CalibrationRecord) -> dict[str, Any]:
        """The unit's row as the version ``record`` found it: with the lot of its run slot."""
        unit = self.unit(record.serial)
        if unit is None:
            raise StoreError(f"unknown unit serial {record.serial}")
        return unit | {"lot": self.run(record.run_id).slot_of(record.serial).lot}

    def units(self, lot: str | None = None) -> list[dict[str, Any]]:
        """All units, or those of one lot, ordered by serial."""
        query = select(units).order_by(units.c.serial)
        if lot is not None:
            query = query.where(units.c.lot == lot)
        with self._read("list units") as conn:
            return [dict(row) for row in conn.execute(query).mappings()]

    def unit_summaries(
        self,
        lot: str | Sequence[str] | None = None,
        *,
        part: str | None = None,
        after: str | None = None,
        limit: int | None = None,
    ) -> list[dict[str, Any]]:
        """Units by serial with their calibration state, in two queries.

        All units, or those of one lot (or of any of several), of one part, with
        a serial after ``after``; the first ``limit`` of them. Each: serial, part,
        lot, ``active_version``, ``latest_version``, ``passed`` (the verdict of the
        active version, or of the newest when none is active; None when that
        newest was revoked, as the lot report counts it) and ``approval`` (of the
        active version).
        """
        conditions: list[ColumnElement[bool]] = []
        if lot is not None:
            lots = [lot] if isinstance(lot, str) else list(lot)
            conditions.append(units.c.lot.in_(lots))
        if part is not None:
            conditions.append(units.c.part == part)
        if after is not None:
            conditions.append(units.c.serial > after)
        chosen = select(units.c.serial).where(*conditions).order_by(units.c.serial).limit(limit)
        active, latest = calibrations.alias("active"), calibrations.alias("latest")
        newest = (  # of the units listed only: a page does not scan every version
            select(calibrations.c.serial, func.max(calibrations.c.version).label("version"))
            .where(calibrations.c.serial.in_(chosen))
            .group_by(calibrations.c.serial)
            .subquery()
        )
        query = (
            select(
                units.c.serial,
                units.c.part,
                units.c.lot,
                active.c.version.label("active_version"),
                latest.c.version.label("latest_version"),
                func.coalesce(active.c.passed, latest.c.passed).label("passed"),
            )
            .outerjoin(active_calibrations, active_calibrations.c.serial == units.c.serial)
            .outerjoin(active, active.c.id == active_calibrations.c.calibration_id)
            .outerjoin(newest, newest.c.serial == units.c.serial)
            .outerjoin(
                latest,
                and_(latest.c.serial == units.c.serial, latest.c.version == newest.c.version),
            )
            .order_by(units.c.serial)
        )
        reviews = (
            select(calibrations.c.serial, calibrations.c.version, calibration_reviews.c.action)
            .join(calibrations, calibrations.c.id == calibration_reviews.c.calibration_id)
            .join(units, units.c.serial == calibrations.c.serial)
            .order_by(calibration_reviews.c.id)
        )
        query = query.where(*conditions).limit(limit)
        reviews = reviews.where(units.c.serial.in_(chosen))  # the reviews of the units listed
        with self._read("summarise units") as conn:
            found = [dict(row) for row in conn.execute(query).mappings()]
            reviewed: dict[str, list[dict[str, Any]]] = {}
            for review in conn.execute(reviews).mappings():
                reviewed.setdefault(review["serial"], []).append(dict(review))
        for unit in found:
            version = unit["active_version"]
            own = reviewed.get(unit["serial"], [])
            unit["approval"] = None if version is None else approval(own, version)
            newest = unit["latest_version"]
            withdrawn = version is None and newest and approval(own, newest) == "revoked"
            verdict = unit["passed"]
            unit["passed"] = None if verdict is None or withdrawn else bool(verdict)
        return found

    def lot_names(
        self, part: str | None = None, after: str | None = None, limit: int | None = None
    ) -> list[str]:
        """The lots that units are registered in, sorted: of one part, after ``after``."""
        query = select(units.c.lot).distinct().order_by(units.c.lot)
        if part is not None:
            query = query.where(units.c.part == part)
        if after is not None:
            query = query.where(units.c.lot > after)
        if limit is not None:
            query = query.limit(limit)
        with self._read("list lots") as conn:
            return list(conn.scalars(query))

    # -- windows -------------------------------------------------------------

    def add_window(self, record: WindowRecord) -> int:
        """Commit one window (its ``id`` is ignored) and return its new id."""
        return self.add_windows([record])[0]

    def add_windows(self, records: Sequence[WindowRecord]) -> list[int]:
        """Commit the windows of one step, all slots in one transaction; their new ids."""
        what = ", ".join(f"window {r.sequence} of run {r.run_id} slot {r.slot}" for r in records)
        with self._write(f"store {what}") as conn:
            return [_insert_window(conn, record) for record in records]

    def windows(
        self,
        run_id: int,
        slot: int | None = None,
        *,
        kind: str | None = None,
        after: tuple[int, int] | None = None,
        limit: int | None = None,
    ) -> list[WindowRecord]:
        """The run's windows ordered by sequence, then slot: all, or one slot's, or one kind's.

        ``after`` (sequence, slot) keeps those after that window; ``limit`` the first
        ``limit`` of the rest.
        """
        query = select(windows).where(windows.c.run_id == run_id)
        if slot is not None:
            query = query.where(windows.c.slot == slot)
        if kind is not None:
            query = query.where(windows.c.kind == kind)
        if after is not None:
            sequence, after_slot = after
            query = query.where(
                (windows.c.sequence > sequence)
                | and_(windows.c.sequence == sequence, windows.c.slot > after_slot)
            )
        query = query.order_by(windows.c.sequence, windows.c.slot)
        if limit is not None:
            query = query.limit(limit)
        with self._read(f"read windows of run {run_id}") as conn:
            rows = conn.execute(query).mappings().all()
        return [window_from_row(row) for row in rows]

    def window_counts(self, run_id: int) -> tuple[dict[int, int], int]:
        """Committed windows per slot of a run, and how many steps have any window."""
        return self.window_counts_of([run_id]).get(run_id, ({}, 0))

    def window_counts_of(self, run_ids: Sequence[int]) -> dict[int, tuple[dict[int, int], int]]:
        """``window_counts`` of many runs in two queries (runs with no window left out)."""
        chosen = windows.c.run_id.in_(run_ids)
        per_slot = select(windows.c.run_id, windows.c.slot, func.count()).where(chosen)
        steps = select(windows.c.run_id, func.count(func.distinct(windows.c.sequence))).where(
            chosen
        )
        counts: dict[int, tuple[dict[int, int], int]] = {}
        with self._read(f"count windows of {len(run_ids)} runs") as conn:
            for run_id, step_count in conn.execute(steps.group_by(windows.c.run_id)):
                counts[run_id] = ({}, int(step_count))
            for run_id, slot, count in conn.execute(
                per_slot.group_by(windows.c.run_id, windows.c.slot)
            ):
                counts[run_id][0][slot] = count
        return counts

    # -- calibrations --------------------------------------------------------

    def add_calibration(self, record: CalibrationRecord) -> CalibrationRecord:
        """Store the next version of the unit's calibration; make it active unless it failed.

        ``record.version``, ``created_at`` and ``id`` are ignored and assigned
        here. The unit must have been in the run, and every window id must be
        one of the unit's windows.
        """
        serial = record.serial
        try:
            row = calibration_row(record)
        except ValueError as exc:
            raise StoreError(f"cannot store calibration of unit {serial}: {exc}") from exc
        with self._write(f"store calibration of unit {serial}") as conn:
            require_unit(conn, serial)
            in_run = select(run_slots.c.slot).where(
                run_slots.c.run_id == record.run_id, run_slots.c.serial == serial
            )
            if conn.execute(in_run).first() is None:
                raise StoreError(f"unit {serial} was not in run {record.run_id}")
            own = (
                select(windows.c.id)
                .join(run_slots)
                .where(windows.c.id.in_(row["window_ids"]), run_slots.c.serial == serial)
            )
            stray = sorted(set(row["window_ids"]) - set(conn.scalars(own)))
            if stray:
                raise StoreError(f"windows {stray} are not windows of unit {serial}")
            latest = select(func.max(calibrations.c.version)).where(calibrations.c.serial == serial)
            row["version"] = (conn.execute(latest).scalar() or 0) + 1
            row["created_at"] = utc_now()
            new = insert(calibrations).values(row).returning(calibrations.c.id)
            row["id"] = conn.execute(new).scalar_one()
            if record.passed is not False:
                activate(conn, serial, row["id"])
        return calibration_from_row(row)

    def calibration(self, serial: str, version: int | None = None) -> CalibrationRecord:
        """One version of the unit's calibration; the active one if ``version`` is None."""
        with self._read(f"read calibration of unit {serial}") as conn:
            require_unit(conn, serial)
            if version is None:
                query = select(calibrations).join(
                    active_calibrations,
                    active_calibrations.c.calibration_id == calibrations.c.id,
                )
                missing = f"unit {serial} has no calibration"
            else:
                query = select(calibrations).where(calibrations.c.version == version)
                missing = f"unit {serial} has no version {version}"
            query = query.where(calibrations.c.serial == serial)
            row = conn.execute(query).mappings().first()
        if row is None:
            raise StoreError(missing)
        return calibration_from_row(row)

    def run_calibrations(self, run_id: int) -> list[CalibrationRecord]:
        """The calibration versions made from a run, by serial."""
        return self.calibrations_of_runs([run_id]).get(run_id, [])

    def calibrations_of_runs(self, run_ids: Sequence[int]) -> dict[int, list[CalibrationRecord]]:
        """The calibration versions made from each of many runs, by serial, in one query."""
        query = (
            select(calibrations)
            .where(calibrations.c.run_id.in_(run_ids))
            .order_by(calibrations.c.serial, calibrations.c.version)
        )
        found: dict[int, list[CalibrationRecord]] = {}
        with self._read(f"read calibrations of {len(run_ids)} runs") as conn:
            for row in conn.execute(query).mappings():
                found.setdefault(row["run_id"], []).append(calibration_from_row(row))
        return found

    def history(self, serial: str) -> list[CalibrationRecord]:
        """Every calibration version of the unit, oldest first."""
        query = (
            select(calibrations)
            .where(calibrations.c.serial == serial)
            .order_by(calibrations.c.version)
        )
        with self._read(f"read calibrations of unit {serial}") as conn:
            require_unit(conn, serial)
            return [calibration_from_row(row) for row in conn.execute(query).mappings()]

    # -- plumbing ------------------------------------------------------------


def _check_writable(engine: Engine) -> None:
    """Fail at open, not at the first window, if the database refuses writes."""
    with begin_write(engine) as conn:
        conn.execute(update(schema_version).values(applied_at=schema_version.c.applied_at))


def _insert_window(conn: Connection, record: WindowRecord) -> int:
    """Insert one window after checking its slot exists and its sequence is new."""
    what = f"window {record.sequence} of run {record.run_id} slot {record.slot}"
    try:
        row = window_row(record)
    except ValueError as exc:
        raise StoreError(f"cannot store {what}: {exc}") from exc
    slot = select(run_slots.c.slot).where(
        run_slots.c.run_id == record.run_id, run_slots.c.slot == record.slot
    )
    if conn.execute(slot).first() is None:
        raise StoreError(f"cannot store {what}: run {record.run_id} has no such slot")
    duplicate = select(windows.c.id).where(
        windows.c.run_id == record.run_id,
        windows.c.slot == record.slot,
        windows.c.sequence == record.sequence,
    )
    if conn.execute(duplicate).first() is not None:
        raise StoreError(f"{what} is already stored")
    new_id: int = conn.execute(insert(windows).values(row).returning(windows.c.id)).scalar_one()
    return new_id
