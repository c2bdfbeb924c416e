"""Approval and revocation of calibration versions, and the active pointer they move.

A review never changes a calibration: it is appended to its history. Approving
a version makes it the unit's active one; revoking the active version moves
the pointer back to the newest version that is neither revoked nor failed, or
leaves the unit with none.
"""

from __future__ import annotations

from typing import Any, Literal

from sqlalchemy import ColumnElement, delete, insert, select
from sqlalchemy.engine import Connection

from turncal.service.calibration.records import CalibrationRecord
from turncal.service.store.base import StoreBase, StoreError
from turncal.service.store.rows import activate, calibration_from_row, require_unit
from turncal.service.store.schema import (
    active_calibrations,
    calibration_reviews,
    calibrations,
    utc_now,
)

ReviewAction = Literal["approve", "revoke"]


class ReviewTables(StoreBase):
    """Reviews of calibration versions and the unit's active version."""

    def active_version(self, serial: str) -> int | None:
        """The version number of the unit's active calibration, or None."""
        query = (
            select(calibrations.c.version)
            .join(active_calibrations, active_calibrations.c.calibration_id == calibrations.c.id)
            .where(active_calibrations.c.serial == serial)
        )
        with self._read(f"read active calibration of unit {serial}") as conn:
            return conn.execute(query).scalar()

    def reviews(self, serial: str) -> list[dict[str, Any]]:
        """Every review of the unit's versions, oldest first."""
        with self._read(f"read reviews of unit {serial}") as conn:
            return _reviews(conn, serial)

    def review_calibration(
        self,
        serial: str,
        version: int,
        action: ReviewAction,
        actor: str,
        reason: str | None = None,
    ) -> CalibrationRecord:
        """Approve or revoke one version; refused for a revoked version, or approving a failed one.

        Approving an approved version again records nothing new.
        """
        what = f"calibration of unit {serial} v{version}"
        with self._write(f"{action} {what}") as conn:
            require_unit(conn, serial)
            row = (
                conn.execute(
                    select(calibrations).where(
                        calibrations.c.serial == serial, calibrations.c.version == version
                    )
                )
                .mappings()
                .first()
            )
            if row is None:
                raise StoreError(f"unit {serial} has no version {version}")
            record = calibration_from_row(row)
            assert record.id is not None
            state = approval(_reviews(conn, serial), version)
            if state == "revoked":
                raise StoreError(f"{what} is revoked")
            if action == "approve":
                if record.passed is False:
                    raise StoreError(f"{what} failed its limits and cannot be approved")
                if state != "approved":
                    _append(conn, record.id, action, actor, reason)
                activate(conn, serial, record.id)
            else:
                _append(conn, record.id, action, actor, reason)
                _fall_back(conn, serial, record.id)
        return record


def approval(reviews: list[dict[str, Any]], version: int) -> str:
    """pending, approved or revoked: the state the reviews leave a version in."""
    state = "pending"
    for review in reviews:
        if review["version"] == version:
            state = "approved" if review["action"] == "approve" else "revoked"
    return state


def _reviews(conn: Connection, serial: str) -> list[dict[str, Any]]:
    """The unit's reviews (version, action, actor, reason, at), without the serial they share."""
    rows = review_rows(conn, calibrations.c.serial == serial)
    return [{name: value for name, value in row.items() if name != "serial"} for row in rows]


def review_rows(conn: Connection, condition: ColumnElement[bool]) -> list[dict[str, Any]]:
    """Reviews of the versions ``condition`` selects: serial, version, action, actor,
    reason, at; oldest first."""
    query = (
        select(
            calibrations.c.serial,
            calibrations.c.version,
            calibration_reviews.c.action,
            calibration_reviews.c.actor,
            calibration_reviews.c.reason,
            calibration_reviews.c.at,
        )
        .join(calibrations, calibrations.c.id == calibration_reviews.c.calibration_id)
        .where(condition)
        .order_by(calibration_reviews.c.id)
    )
    return [dict(row) for row in conn.execute(query).mappings()]


def _append(
    conn: Connection, calibration_id: int, action: str, actor: str, reason: str | None
) -> None:
    conn.execute(
        insert(calibration_reviews).values(
            calibration_id=calibration_id, action=action, actor=actor, reason=reason, at=utc_now()
        )
    )


def _fall_back(conn: Connection, serial: str, revoked_id: int) -> None:
    """After revoking ``revoked_id``: if it was active, activate the newest usable version."""
    pointer = active_calibrations
    active = conn.execute(select(pointer.c.calibration_id).where(pointer.c.serial == serial))
    if active.scalar() != revoked_id:
        return
    revoked = select(calibration_reviews.c.calibration_id).where(
        calibration_reviews.c.action == "revoke"
    )
    candidate = conn.execute(
        select(calibrations.c.id)
        .where(
            calibrations.c.serial == serial,
            calibrations.c.id.not_in(revoked),
            (calibrations.c.passed.is_(None)) | (calibrations.c.passed != 0),
        )
        .order_by(calibrations.c.version.desc())
        .limit(1)
    ).scalar()
    if candidate is None:
        conn.execute(delete(pointer).where(pointer.c.serial == serial))
    else:
        activate(conn, serial, candidate)
