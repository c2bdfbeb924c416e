"""The persistent store: units, runs and their slots, windows, calibration versions.

SQLAlchemy Core only, so that PostgreSQL can take over from the embedded
SQLite file. Every public method is one transaction: it either happens whole
or not at all, and every failure surfaces as a one-line StoreError.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from types import TracebackType
from typing import Any, Literal, get_args

from sqlalchemy import Engine, and_, func, insert, select, update
from sqlalchemy.engine import URL, Connection, make_url
from sqlalchemy.exc import SQLAlchemyError

from turncal.service.calibration.records import CalibrationRecord, WindowRecord
from turncal.service.store.base import PASSWORD_IN_URL, StoreError, reason
from turncal.service.store.journal import JournalTables
from turncal.service.store.key_tables import AccessTables
from turncal.service.store.lots import LotTables
from turncal.service.store.migrations import SchemaVersionError, schema_version, upgrade
from turncal.service.store.reviews import ReviewTables, approval
from turncal.service.store.rows import (
    activate,
    calibration_from_row,
    calibration_row,
    require_unit,
    window_from_row,
    window_row,
)
from turncal.service.store.schema import (
    active_calibrations,
    begin_write,
    calibration_reviews,
    calibrations,
    create_store_engine,
    idempotency_keys,
    run_slots,
    runs,
    units,
    utc_now,
    windows,
)

RunStatus = Literal[
    "queued",
    "running",
    "pausing",
    "paused",
    "aborting",
    "aborted",
    "completed",
    "failed",
    "interrupted",
]
RUN_STATUSES: tuple[RunStatus, ...] = get_args(RunStatus)
ACTIVE_STATUSES = ("queued", "running", "pausing", "paused", "aborting")
TERMINAL_STATUSES = ("aborted", "completed", "failed", "interrupted")


SLOT_STATUSES = ("pending", "running", "completed", "failed")


class Store(AccessTables, JournalTables, LotTables, ReviewTables):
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

    def units(self, lot: str | None = None) -> list[dict[str, Any]]:
        """All units, or those of one lot, ordered by serial."""
        query = select(units).order_by(units.c.serial)
        if lot is not None:
            query = query.where(units.c.lot == lot)
        with self._read("list units") as conn:
            return [dict(row) for row in conn.execute(query).mappings()]

    def unit_summaries(self, lot: str | None = None) -> list[dict[str, Any]]:
        """Units (all, or one lot's) by serial with their calibration state, in two queries.

        Each: serial, part, lot, ``active_version``, ``latest_version``, ``passed``
        (the verdict of the active version, or of the newest when none is active; None
        when that newest was revoked, as the lot report counts it) and ``approval``
        (of the active version).
        """
        active, latest = calibrations.alias("active"), calibrations.alias("latest")
        newest = (
            select(calibrations.c.serial, func.max(calibrations.c.version).label("version"))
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
        if lot is not None:
            query, reviews = query.where(units.c.lot == lot), reviews.where(units.c.lot == lot)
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

    # -- runs ----------------------------------------------------------------

    def create_run(
        self,
        station: str,
        profiles: list[dict[str, Any]],
        profile_hash: str,
        config: dict[str, Any],
        slots: list[tuple[int, str, str, str]],
        request: dict[str, Any] | None = None,
        created_by: str | None = None,
        idempotency: tuple[str, str] | None = None,
    ) -> int:
        """Queue a run; ``slots`` are (slot, serial, lot, part) of registered units.

        ``request`` is what was asked for (kept to resume the run), and
        ``idempotency`` an (Idempotency-Key, request hash) pair recorded with it
        in the same transaction.
        """
        if not slots:
            raise StoreError("cannot create run: no slots")
        for position, name in ((0, "slot"), (1, "serial")):
            values = [entry[position] for entry in slots]
            if len(set(values)) != len(values):
                raise StoreError(f"cannot create run: a {name} appears twice in {values}")
        with self._write(f"create run on {station}") as conn:
            serials = [serial for _, serial, _, _ in slots]
            known = set(conn.scalars(select(units.c.serial).where(units.c.serial.in_(serials))))
            missing = [serial for serial in serials if serial not in known]
            if missing:
                raise StoreError(f"unknown unit serial {', '.join(missing)}")
            new_run = insert(runs).values(
                station=station,
                status="queued",
                profiles=profiles,
                profile_hash=profile_hash,
                config=config,
                created_at=utc_now(),
                request=request,
                created_by=created_by,
            )
            run_id: int = conn.execute(new_run.returning(runs.c.id)).scalar_one()
            if idempotency is not None:
                key, request_hash = idempotency
                conn.execute(
                    insert(idempotency_keys).values(
                        key=key, request_hash=request_hash, run_id=run_id, created_at=utc_now()
                    )
                )
            conn.execute(
                insert(run_slots),
                [
                    {"run_id": run_id, "slot": slot, "serial": serial, "lot": lot, "part": part}
                    for slot, serial, lot, part in slots
                ],
            )
        return run_id

    def set_run_status(self, run_id: int, status: str, reason: str | None = None) -> None:
        """Move a run to ``status``; ``reason`` describes the new state.

        The first move to "running" stamps started_at; a terminal state stamps
        ended_at, and any other state (a resumed run) clears it.
        """
        if status not in RUN_STATUSES:
            raise StoreError(f"unknown run status {status!r}")
        now = utc_now()
        values: dict[str, Any] = {
            "status": status,
            "reason": reason,
            "ended_at": now if status in TERMINAL_STATUSES else None,
        }
        if status == "running":
            values["started_at"] = func.coalesce(runs.c.started_at, now)
        self._update_run(run_id, values, f"set status of run {run_id}")

    def set_slot_status(
        self, run_id: int, slot: int, status: str, reason: str | None = None
    ) -> None:
        """Move one slot of a run to ``status`` (pending, running, completed, failed)."""
        if status not in SLOT_STATUSES:
            raise StoreError(f"unknown slot status {status!r}")
        with self._write(f"set status of run {run_id} slot {slot}") as conn:
            changed = conn.execute(
                update(run_slots)
                .where(run_slots.c.run_id == run_id, run_slots.c.slot == slot)
                .values(status=status, reason=reason)
            )
            if changed.rowcount == 0:
                raise StoreError(f"run {run_id} has no slot {slot}")

    def set_run_raw(self, run_id: int, raw_path: str, raw_sha256: str) -> None:
        """Record where the run's raw data file is and its SHA-256."""
        values = {"raw_path": raw_path, "raw_sha256": raw_sha256}
        self._update_run(run_id, values, f"set raw data of run {run_id}")

    def run(self, run_id: int) -> dict[str, Any]:
        """The run with its ``slots``; StoreError if unknown."""
        found = self._runs(runs.c.id == run_id)
        if not found:
            raise StoreError(f"unknown run {run_id}")
        return found[0]

    def runs(
        self,
        station: str | None = None,
        status: str | None = None,
        lot: str | None = None,
        limit: int | None = None,
    ) -> list[dict[str, Any]]:
        """Runs, optionally of one station, status and/or lot, ordered by id.

        ``limit`` keeps the newest ``limit`` of them.
        """
        conditions = []
        if station is not None:
            conditions.append(runs.c.station == station)
        if status is not None:
            conditions.append(runs.c.status == status)
        if lot is not None:
            conditions.append(
                runs.c.id.in_(select(run_slots.c.run_id).where(run_slots.c.lot == lot))
            )
        if limit is not None:
            newest = select(runs.c.id).where(*conditions).order_by(runs.c.id.desc()).limit(limit)
            conditions.append(runs.c.id.in_(newest))
        return self._runs(*conditions)

    def running_run(self, station: str) -> dict[str, Any] | None:
        """The station's newest run that is queued or in progress, or None."""
        found = self._runs(runs.c.station == station, runs.c.status.in_(ACTIVE_STATUSES))
        return found[-1] if found else None

    # -- windows -------------------------------------------------------------

    def add_window(self, record: WindowRecord) -> int:
        """Commit one window (its ``id`` is ignored) and return its new id."""
        return self.add_windows([record])[0]

    def add_windows(self, records: Sequence[WindowRecord]) -> list[int]:
        """Commit the windows of one step, all slots in one transaction; their new ids."""
        what = ", ".join(f"window {r.sequence} of run {r.run_id} slot {r.slot}" for r in records)
        with self._write(f"store {what}") as conn:
            return [_insert_window(conn, record) for record in records]

    def windows(self, run_id: int, slot: int | None = None) -> list[WindowRecord]:
        """The run's windows, or one slot's, ordered by sequence (then slot)."""
        query = select(windows).where(windows.c.run_id == run_id)
        if slot is not None:
            query = query.where(windows.c.slot == slot)
        query = query.order_by(windows.c.sequence, windows.c.slot)
        with self._read(f"read windows of run {run_id}") as conn:
            rows = conn.execute(query).mappings().all()
        return [window_from_row(row) for row in rows]

    def window_counts(self, run_id: int) -> tuple[dict[int, int], int]:
        """Committed windows per slot of a run, and how many steps have any window."""
        per_slot = select(windows.c.slot, func.count()).where(windows.c.run_id == run_id)
        steps = select(func.count(func.distinct(windows.c.sequence))).where(
            windows.c.run_id == run_id
        )
        with self._read(f"count windows of run {run_id}") as conn:
            counts = {
                slot: count for slot, count in conn.execute(per_slot.group_by(windows.c.slot))
            }
            return counts, int(conn.execute(steps).scalar_one())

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
        query = (
            select(calibrations)
            .where(calibrations.c.run_id == run_id)
            .order_by(calibrations.c.serial, calibrations.c.version)
        )
        with self._read(f"read calibrations of run {run_id}") as conn:
            return [calibration_from_row(row) for row in conn.execute(query).mappings()]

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

    def _runs(self, *conditions: Any) -> list[dict[str, Any]]:
        query = select(runs).where(*conditions).order_by(runs.c.id)
        slots = (
            select(run_slots)
            .where(run_slots.c.run_id.in_(select(runs.c.id).where(*conditions)))
            .order_by(run_slots.c.slot)
        )
        with self._read("read runs") as conn:
            found = {row["id"]: {**row, "slots": []} for row in conn.execute(query).mappings()}
            for slot in conn.execute(slots).mappings():
                entry = dict(slot)
                found[entry.pop("run_id")]["slots"].append(entry)
        return list(found.values())

    def _update_run(self, run_id: int, values: dict[str, Any], action: str) -> None:
        with self._write(action) as conn:
            if conn.execute(update(runs).where(runs.c.id == run_id).values(values)).rowcount == 0:
                raise StoreError(f"unknown run {run_id}")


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
