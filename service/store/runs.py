"""Runs and their fixture slots: typed records, and the tables that keep them.

A run is queued with its slots (one registered unit each), the profiles it
runs (name and SHA-256), the station file as it was, and what was asked for
(``RunRequest``, kept so that an interrupted run can be resumed). Its state
moves only along the lifecycle of ``lifecycle.py``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, cast

from sqlalchemy import func, insert, select, update
from sqlalchemy.engine import Connection, RowMapping

from turncal.service.calibration.records import SOLVER_MODES, SolverMode
from turncal.service.store.base import StoreBase, StoreError
from turncal.service.store.lifecycle import (
    ACTIVE_STATUSES,
    RUN_STATUSES,
    SLOT_STATUSES,
    TERMINAL_STATUSES,
    RunStatus,
    SlotStatus,
    TransitionRefused,
    predecessors,
)
from turncal.service.store.schema import idempotency_keys, run_slots, runs, units, utc_now


@dataclass(frozen=True)
class SlotRequest:
    """A unit to calibrate: which fixture slot, its serial, lot and part number."""

    slot: int
    serial: str
    lot: str = ""
    part: str = ""


def _solver_mode(value: object) -> SolverMode:
    if value not in SOLVER_MODES:
        raise StoreError(f"stored run request has an unknown solver mode {value!r}")
    return value


@dataclass(frozen=True)
class RunRequest:
    """What a run was asked for: units in slots, the profiles by name, lot and part number,
    the solver mode when it is not the station file's, and whether it verifies the units'
    written calibrations (``station.verify``) instead of calibrating them."""

    slots: tuple[SlotRequest, ...]
    profiles: tuple[str, ...]
    lot: str
    part: str
    mode: SolverMode | None = None
    verify: bool = False

    def as_json(self) -> dict[str, Any]:
        """The request as stored (and hashed for Idempotency-Key checks)."""
        stored: dict[str, Any] = {
            "slots": [{"slot": s.slot, "serial": s.serial} for s in self.slots],
            "profiles": list(self.profiles),
            "lot": self.lot,
            "part": self.part,
        }
        if self.mode is not None:
            stored["mode"] = self.mode
        if self.verify:
            stored["verify"] = True
        return stored

    @classmethod
    def from_json(cls, data: dict[str, Any]) -> RunRequest:
        lot, part = str(data.get("lot", "")), str(data.get("part", ""))
        slots = tuple(
            SlotRequest(int(s["slot"]), str(s["serial"]), lot, part) for s in data["slots"]
        )
        mode = data.get("mode")
        profiles = tuple(str(name) for name in data["profiles"])
        verify = bool(data.get("verify", False))
        return cls(slots, profiles, lot, part, None if mode is None else _solver_mode(mode), verify)


@dataclass(frozen=True)
class ProfileRef:
    """A profile as a run recorded it: its name and the SHA-256 of its expanded steps."""

    name: str
    hash: str


@dataclass(frozen=True)
class RunSlot:
    """One fixture slot of a run: its unit, lot, part, and how far it got."""

    slot: int
    serial: str
    lot: str
    part: str
    status: SlotStatus
    reason: str | None


@dataclass(frozen=True)
class RunRecord:
    """A run as stored. Times are UTC ISO-8601; ``config`` is the station file it ran with."""

    id: int
    station: str
    status: RunStatus
    reason: str | None
    profiles: tuple[ProfileRef, ...]
    profile_hash: str
    config: dict[str, Any]
    created_at: str
    started_at: str | None
    ended_at: str | None
    request: RunRequest | None
    created_by: str | None
    raw_path: str | None
    raw_sha256: str | None
    slots: tuple[RunSlot, ...]

    @property
    def lot(self) -> str:
        """The lot asked for (the first slot's for a run without a request)."""
        if self.request is not None:
            return self.request.lot
        return self.slots[0].lot if self.slots else ""

    @property
    def part(self) -> str:
        """The part number asked for (the first slot's for a run without a request)."""
        if self.request is not None:
            return self.request.part
        return self.slots[0].part if self.slots else ""

    @property
    def terminal(self) -> bool:
        return self.status in TERMINAL_STATUSES

    def slot_of(self, serial: str) -> RunSlot:
        """The slot that held the unit ``serial`` in this run."""
        for slot in self.slots:
            if slot.serial == serial:
                return slot
        raise StoreError(f"run {self.id} has no unit {serial}")

    def slot(self, number: int) -> RunSlot:
        for slot in self.slots:
            if slot.slot == number:
                return slot
        raise StoreError(f"run {self.id} has no slot {number}")


@dataclass(frozen=True)
class RunFilters:
    """Which runs a listing keeps: each filter given must hold (times UTC ISO-8601).

    A run passes ``lot``, ``part`` or ``serial`` when one of its slots has them;
    ``created_from`` is inclusive, ``created_before`` exclusive; ``before_id``
    keeps runs older than that run (a page's cursor).
    """

    station: str | None = None
    status: RunStatus | None = None
    lot: str | None = None
    part: str | None = None
    serial: str | None = None
    created_from: str | None = None
    created_before: str | None = None
    before_id: int | None = None

    def store_filters(self) -> dict[str, Any]:
        """The filters but the station, as keywords of ``RunTables.runs``."""
        return {
            name: getattr(self, name)
            for name in (
                "status",
                "lot",
                "part",
                "serial",
                "created_from",
                "created_before",
                "before_id",
            )
        }


class RunTables(StoreBase):
    """Runs, their slots, and the run each Idempotency-Key started."""

    def create_run(
        self,
        station: str,
        profiles: Sequence[ProfileRef],
        profile_hash: str,
        config: dict[str, Any],
        slots: Sequence[SlotRequest],
        request: RunRequest | None = None,
        created_by: str | None = None,
        idempotency: tuple[str, str] | None = None,
    ) -> int:
        """Queue a run of registered units; its id.

        ``request`` is what was asked for (kept to resume the run), and
        ``idempotency`` an (Idempotency-Key, request hash) pair recorded with it
        in the same transaction.
        """
        if not slots:
            raise StoreError("cannot create run: no slots")
        for name in ("slot", "serial"):
            values = [getattr(entry, name) for entry in slots]
            if len(set(values)) != len(values):
                raise StoreError(f"cannot create run: a {name} appears twice in {values}")
        with self._write(f"create run on {station}") as conn:
            serials = [slot.serial for slot in slots]
            known = set(conn.scalars(select(units.c.serial).where(units.c.serial.in_(serials))))
            missing = [serial for serial in serials if serial not in known]
            if missing:
                raise StoreError(f"unknown unit serial {', '.join(missing)}")
            new_run = insert(runs).values(
                station=station,
                status="queued",
                profiles=[{"name": p.name, "hash": p.hash} for p in profiles],
                profile_hash=profile_hash,
                config=config,
                created_at=utc_now(),
                request=None if request is None else request.as_json(),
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
                    {
                        "run_id": run_id,
                        "slot": s.slot,
                        "serial": s.serial,
                        "lot": s.lot,
                        "part": s.part,
                    }
                    for s in slots
                ],
            )
        return run_id

    def set_run_status(self, run_id: int, status: RunStatus, reason: str | None = None) -> None:
        """Move a run to ``status`` along the lifecycle; ``reason`` describes the new state.

        A move the lifecycle does not have raises TransitionRefused and changes
        nothing. The first move to "running" stamps started_at; a terminal state
        stamps ended_at, and any other state (a resumed run) clears it.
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
        with self._write(f"set status of run {run_id}") as conn:
            changed = conn.execute(
                update(runs)
                .where(runs.c.id == run_id, runs.c.status.in_(predecessors(status)))
                .values(values)
            )
            if changed.rowcount == 0:
                current = conn.scalar(select(runs.c.status).where(runs.c.id == run_id))
                if current is None:
                    raise StoreError(f"unknown run {run_id}")
                raise TransitionRefused(run_id, current, status)

    def set_slot_status(
        self, run_id: int, slot: int, status: SlotStatus, reason: str | None = None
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
        with self._write(f"set raw data of run {run_id}") as conn:
            changed = conn.execute(
                update(runs)
                .where(runs.c.id == run_id)
                .values(raw_path=raw_path, raw_sha256=raw_sha256)
            )
            if changed.rowcount == 0:
                raise StoreError(f"unknown run {run_id}")

    def run(self, run_id: int) -> RunRecord:
        """The run with its slots; StoreError if unknown."""
        found = self._runs(runs.c.id == run_id)
        if not found:
            raise StoreError(f"unknown run {run_id}")
        return found[0]

    def runs(
        self,
        station: str | None = None,
        status: RunStatus | None = None,
        lot: str | None = None,
        limit: int | None = None,
        *,
        part: str | None = None,
        serial: str | None = None,
        created_from: str | None = None,
        created_before: str | None = None,
        before_id: int | None = None,
    ) -> list[RunRecord]:
        """Runs, ordered by id, of one station, status, lot, part and/or serial if given.

        ``created_from`` and ``created_before`` bound ``created_at`` (UTC ISO-8601,
        the first inclusive); ``before_id`` keeps runs older than that id, and
        ``limit`` keeps the newest ``limit`` of the rest: a page, newest last.
        """
        conditions = []
        if station is not None:
            conditions.append(runs.c.station == station)
        if status is not None:
            conditions.append(runs.c.status == status)
        slot_filters = [
            column == value
            for column, value in (
                (run_slots.c.lot, lot),
                (run_slots.c.part, part),
                (run_slots.c.serial, serial),
            )
            if value is not None
        ]
        if slot_filters:
            conditions.append(runs.c.id.in_(select(run_slots.c.run_id).where(*slot_filters)))
        if created_from is not None:
            conditions.append(runs.c.created_at >= created_from)
        if created_before is not None:
            conditions.append(runs.c.created_at < created_before)
        if before_id is not None:
            conditions.append(runs.c.id < before_id)
        if limit is not None:
            newest = select(runs.c.id).where(*conditions).order_by(runs.c.id.desc()).limit(limit)
            conditions.append(runs.c.id.in_(newest))
        return self._runs(*conditions)

    def running_run(self, station: str) -> RunRecord | None:
        """The station's newest run that is queued or in progress, or None."""
        found = self._runs(runs.c.station == station, runs.c.status.in_(ACTIVE_STATUSES))
        return found[-1] if found else None

    def idempotent_run(self, key: str) -> tuple[str, int] | None:
        """(request hash, run id) of the run this Idempotency-Key started, or None."""
        query = select(idempotency_keys.c.request_hash, idempotency_keys.c.run_id).where(
            idempotency_keys.c.key == key
        )
        with self._read("read an idempotency key") as conn:
            row = conn.execute(query).first()
        return None if row is None else (row.request_hash, row.run_id)

    def _runs(self, *conditions: Any) -> list[RunRecord]:
        with self._read("read runs") as conn:
            return read_runs(conn, *conditions)


def read_runs(conn: Connection, *conditions: Any) -> list[RunRecord]:
    """The runs matching ``conditions`` with their slots, by id, in two queries."""
    query = select(runs).where(*conditions).order_by(runs.c.id)
    slot_query = (
        select(run_slots)
        .where(run_slots.c.run_id.in_(select(runs.c.id).where(*conditions)))
        .order_by(run_slots.c.slot)
    )
    slots: dict[int, list[RunSlot]] = {}
    for row in conn.execute(slot_query).mappings():
        slots.setdefault(row["run_id"], []).append(_slot_from_row(row))
    return [_run_from_row(row, slots.get(row["id"], [])) for row in conn.execute(query).mappings()]


def _slot_from_row(row: RowMapping) -> RunSlot:
    return RunSlot(
        slot=int(row["slot"]),
        serial=str(row["serial"]),
        lot=str(row["lot"]),
        part=str(row["part"]),
        status=cast(SlotStatus, row["status"]),
        reason=row["reason"],
    )


def _run_from_row(row: RowMapping, slots: Sequence[RunSlot]) -> RunRecord:
    request = row["request"]
    return RunRecord(
        id=int(row["id"]),
        station=str(row["station"]),
        status=cast(RunStatus, row["status"]),
        reason=row["reason"],
        profiles=tuple(ProfileRef(p["name"], p["hash"]) for p in row["profiles"]),
        profile_hash=str(row["profile_hash"]),
        config=dict(row["config"]),
        created_at=str(row["created_at"]),
        started_at=row["started_at"],
        ended_at=row["ended_at"],
        request=None if request is None else RunRequest.from_json(request),
        created_by=row["created_by"],
        raw_path=row["raw_path"],
        raw_sha256=row["raw_sha256"],
        slots=tuple(slots),
    )
