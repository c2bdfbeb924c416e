"""Builders and raw-SQL probes for the store tests: runs, windows, calibrations."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path
from typing import Any

from sqlalchemy import text
from sqlalchemy.engine import URL

from turncal.service.calibration.records import CalibrationRecord, ParameterEstimate, WindowRecord
from turncal.service.store import schema
from turncal.service.store.runs import ProfileRef

PROFILES = [ProfileRef("static-24", "ab12")]


def window(run_id: int, slot: int, sequence: int, **changes: Any) -> WindowRecord:
    """A window whose floats are awkward to round-trip."""
    base = WindowRecord(
        run_id=run_id,
        slot=slot,
        sequence=sequence,
        profile="static-24",
        step_index=sequence,
        kind="static",
        sample_count=1000,
        duration_s=10.0,
        measured_specific_force=(0.1 + 0.2, -0.0, 9.806650000000001),
        measured_angular_rate=(5e-324, -1e-300, math.pi),
        specific_force_std=(1e-3, 2e-3, 3e-3),
        angular_rate_std=(1e-4, 2e-4, 3e-4),
        specific_force_standard_error=(1e308, 1 / 3, 2 / 3),
        angular_rate_standard_error=(math.e, -math.e, 0.0),
        reference_specific_force=(0.0, 0.0, 9.80665),
        reference_angular_rate=(7.292115e-5, 0.0, 0.0),
        reference_rate_sigma=(1e-9, 1e-9, 1e-9),
        start_position_deg=(0.0, 90.0, -180.0),
        mean_rate_deg_s=(0.0, 0.0, 0.0),
        temperature_c=25.123456789012345,
        time_offset_s=1.5e-3,
        time_offset_sigma_s=2e-5,
        rejected_frames=1,
        lost_samples=2,
    )
    return dataclasses.replace(base, **changes)


def calibration(serial: str, run_id: int, window_ids: list[int]) -> CalibrationRecord:
    return CalibrationRecord(
        serial=serial,
        version=99,
        run_id=run_id,
        solver_version="solver 0.1",
        profile_hash="ab12",
        params={
            "accel.b.x": ParameterEstimate(0.1 + 0.2, 1e-5),
            "gyro.K.zz": ParameterEstimate(1.0, 0.0),
        },
        residual_rms={"accel": 1e-3, "gyro": 2e-5},
        condition={"accel": 12.5, "gyro": 40.0},
        window_ids=window_ids,
    )


def raw_sql(db_path: Path, statement: str) -> None:
    engine = schema.create_store_engine(URL.create("sqlite", database=str(db_path)))
    try:
        with engine.begin() as conn:
            conn.execute(text(statement))
    finally:
        engine.dispose()


def count(db_path: Path, table: str) -> int:
    engine = schema.create_store_engine(URL.create("sqlite", database=str(db_path)))
    try:
        with engine.connect() as conn:
            return int(conn.execute(text(f"SELECT count(*) FROM {table}")).scalar_one())
    finally:
        engine.dispose()
