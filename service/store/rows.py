"""Records to rows and back: plain ints, finite floats, JSON vectors."""

from __future__ import annotations

import math
import operator
from collections.abc import Mapping
from typing import Any

import numpy as np
from sqlalchemy import JSON, Float, Integer, insert, select, update
from sqlalchemy.engine import Connection, RowMapping

from turncal.service.calibration.moments import RateMoments
from turncal.service.calibration.records import CalibrationRecord, ParameterEstimate, WindowRecord
from turncal.service.store.base import StoreError
from turncal.service.store.schema import active_calibrations, units, windows

MOMENTS = ("rate_moments", "force_moments")
WINDOW_VECTORS = tuple(
    c.name for c in windows.columns if isinstance(c.type, JSON) and c.name not in MOMENTS
)


def finite(name: str, value: float) -> float:
    number = float(value)
    if not math.isfinite(number):
        raise ValueError(f"{name} is not finite ({number})")
    return number


def finite_map(name: str, values: Mapping[str, float]) -> dict[str, float]:
    return {key: finite(f"{name}[{key}]", value) for key, value in values.items()}


def window_row(record: WindowRecord) -> dict[str, Any]:
    """The record as a row; numbers coerced to plain int and finite float."""
    row: dict[str, Any] = {}
    for column in windows.columns:
        if column.primary_key:
            continue
        name, value = column.name, getattr(record, column.name)
        if name in MOMENTS:
            row[name] = None if value is None else _finite_moments(name, value)
        elif name in WINDOW_VECTORS:
            if len(value) != 3:
                raise ValueError(f"{name} has {len(value)} components, not 3")
            row[name] = [finite(name, component) for component in value]
        elif isinstance(column.type, Integer):
            row[name] = operator.index(value)
        elif isinstance(column.type, Float):
            row[name] = None if value is None and column.nullable else finite(name, value)
        else:
            row[name] = value
    return row


def window_from_row(row: RowMapping) -> WindowRecord:
    values: dict[str, Any] = dict(row)
    for name in WINDOW_VECTORS:
        values[name] = tuple(values[name])
    for name in MOMENTS:
        if values[name] is not None:
            values[name] = RateMoments.from_json(values[name])
    return WindowRecord(**values)


def _finite_moments(column: str, moments: RateMoments) -> dict[str, Any]:
    values = moments.to_json()
    for name, value in values.items():
        if name != "prior_sigma" and not np.all(np.isfinite(value)):
            raise ValueError(f"{column}.{name} is not finite")
    return values


def _estimates(values: Mapping[str, ParameterEstimate]) -> dict[str, dict[str, float]]:
    return {
        name: {
            "estimate": finite(f"{name}.estimate", estimate.estimate),
            "sigma": finite(f"{name}.sigma", estimate.sigma),
        }
        for name, estimate in values.items()
    }


def _from_estimates(values: Mapping[str, Any] | None) -> dict[str, ParameterEstimate]:
    return {name: ParameterEstimate(**value) for name, value in (values or {}).items()}


def calibration_row(record: CalibrationRecord) -> dict[str, Any]:
    return {
        "serial": record.serial,
        "run_id": operator.index(record.run_id),
        "solver_version": record.solver_version,
        "profile_hash": record.profile_hash,
        "params": _estimates(record.params),
        "residual_rms": finite_map("residual_rms", record.residual_rms),
        "condition": finite_map("condition", record.condition),
        "window_ids": [operator.index(window_id) for window_id in record.window_ids],
        "bias_drift": _estimates(record.bias_drift),
        "lever_arm_error": _estimates(record.lever_arm_error),
        "part": record.part,
        "limits_version": record.limits_version,
        "passed": None if record.passed is None else int(record.passed),
        "failures": list(record.failures),
        "solver_mode": record.solver_mode,
    }


def calibration_from_row(row: Mapping[Any, Any]) -> CalibrationRecord:
    return CalibrationRecord(
        serial=row["serial"],
        version=row["version"],
        run_id=row["run_id"],
        solver_version=row["solver_version"],
        profile_hash=row["profile_hash"],
        params=_from_estimates(row["params"]),
        residual_rms=row["residual_rms"],
        condition=row["condition"],
        window_ids=row["window_ids"],
        bias_drift=_from_estimates(row["bias_drift"]),
        lever_arm_error=_from_estimates(row["lever_arm_error"]),
        created_at=row["created_at"],
        id=row["id"],
        part=row["part"] or "",
        limits_version=row["limits_version"],
        passed=None if row["passed"] is None else bool(row["passed"]),
        failures=list(row["failures"] or []),
        solver_mode=row["solver_mode"] or "windows",
    )


def require_unit(conn: Connection, serial: str) -> None:
    """StoreError unless the unit is registered."""
    if conn.execute(select(units.c.serial).where(units.c.serial == serial)).first() is None:
        raise StoreError(f"unknown unit serial {serial}")


def activate(conn: Connection, serial: str, calibration_id: int) -> None:
    """Point the unit's active calibration at ``calibration_id``."""
    pointer = active_calibrations
    moved = conn.execute(
        update(pointer).where(pointer.c.serial == serial).values(calibration_id=calibration_id)
    )
    if moved.rowcount == 0:
        conn.execute(insert(pointer).values(serial=serial, calibration_id=calibration_id))
