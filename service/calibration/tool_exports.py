"""A calibration version in the formats of the tools that consume one.

turncal's model is ``output = K @ input + b`` per triad (SI: m/s^2, rad/s), so
the correction is ``input = K_inv @ (output - b)``. Each tool corrects in its
own way:

- **imucal** (JSON, format 2.0.0, ``cal_type`` "Turntable"):
  ``inv(R_a) @ inv(K_a) @ (acc - b_a)``. ``K_a`` is diagonal and ``R_a`` has
  unit rows, so ``K = K_a @ R_a`` exactly. The gyro has the same form, with
  ``K_ga`` (g-sensitivity) zero: turncal does not estimate it.
- **imu_tk** (one file per triad, as ``CalibratedTriad::load`` reads it):
  ``T @ S @ (x - B)``, with ``T`` of unit diagonal and ``S`` diagonal. Then
  ``T @ S = K_inv`` exactly.
- **ArduPilot** (``INS_ACCOFFS_*``, ``INS_ACCSCAL_*``, ``INS_GYROFFS_*``):
  ``(x - offset) * scale`` per axis for the accelerometer, ``x - offset`` for the
  gyro.
- **PX4** (``CAL_ACC0_*OFF``, ``CAL_ACC0_*SCALE``, ``CAL_GYRO0_*OFF``, QGC's
  parameter file): the same per-axis form.

ArduPilot and PX4 cannot take misalignment (the off-diagonal terms) or a gyro
scale factor. Their files use ``scale_i = 1 / K_ii`` and ``offset = b``, and
they state, in comments and in ``notes``, what was left out and how large it is.
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from turncal.service.calibration.exports import TRIADS, bias_vector, k_matrix
from turncal.service.calibration.records import CalibrationRecord
from turncal.service.calibration.solver import AXIS_NAMES

IMUCAL_FORMAT_VERSION = "2.0.0"
PX4_REAL32 = 9  # MAV_PARAM_TYPE_REAL32, the Type column of a QGC parameter file


@dataclass(frozen=True)
class ToolExport:
    """A tool's file, and what of the calibration it could not express (empty: nothing)."""

    text: str
    notes: tuple[str, ...]


def imucal_json(record: CalibrationRecord) -> ToolExport:
    """imucal's ``TurntableCalibrationInfo`` JSON (``CalibrationInfo.from_json`` reads it)."""
    document: dict[str, Any] = {
        "acc_unit": "m/s^2",
        "gyr_unit": "rad/s",
        "from_acc_unit": "m/s^2",
        "from_gyr_unit": "rad/s",
        "comment": f"turncal {record.serial} v{record.version}, run {record.run_id}",
    }
    for triad, suffix in (("accel", "a"), ("gyro", "g")):
        K = k_matrix(record, triad)[0]
        scale = np.linalg.norm(K, axis=1)
        document[f"K_{suffix}"] = np.diag(scale).tolist()
        document[f"R_{suffix}"] = (K / scale[:, None]).tolist()
        document[f"b_{suffix}"] = bias_vector(record, triad)[0].tolist()
    document["K_ga"] = np.zeros((3, 3)).tolist()
    document["cal_type"] = "Turntable"
    document["_format_version"] = IMUCAL_FORMAT_VERSION
    note = "imucal: K_ga (gyro g-sensitivity) is zero, turncal does not estimate it"
    return ToolExport(json.dumps(document, indent=4, allow_nan=False) + "\n", (note,))


def imutk_triad(record: CalibrationRecord, triad: str) -> ToolExport:
    """imu_tk's triad file: misalignment T, scale S (row-major), bias B; numbers only."""
    K_inv = np.linalg.inv(k_matrix(record, triad)[0])
    scale = np.diag(K_inv).copy()
    misalignment = K_inv / scale[None, :]
    blocks = [misalignment, np.diag(scale), bias_vector(record, triad)[0][:, None]]
    text = "\n\n".join(
        "\n".join(" ".join(repr(float(value)) for value in row) for row in block)
        for block in blocks
    )
    return ToolExport(text + "\n", ())


def _axis_model(record: CalibrationRecord, triad: str) -> tuple[list[float], list[float], str]:
    """Per axis: offset (= b), scale (= 1/K_ii), and the misalignment left out, in words."""
    K = k_matrix(record, triad)[0]
    off_diagonal = {
        f"K.{AXIS_NAMES[row]}{AXIS_NAMES[column]}": K[row, column] * 1e3
        for row in range(3)
        for column in range(3)
        if row != column
    }
    left_out = ", ".join(f"{name} {value:+.3f} mrad" for name, value in off_diagonal.items())
    return bias_vector(record, triad)[0].tolist(), (1.0 / np.diag(K)).tolist(), left_out


def _flight_controller_notes(record: CalibrationRecord, tool: str) -> list[str]:
    notes = []
    for triad in TRIADS:
        left_out = _axis_model(record, triad)[2]
        notes.append(f"{tool}: {triad} misalignment not expressible, left out: {left_out}")
    K_gyro = k_matrix(record, "gyro")[0]
    scales = ", ".join(f"{(K_gyro[i, i] - 1) * 1e6:+.0f} ppm" for i in range(3))
    notes.append(f"{tool}: no gyro scale parameter; gyro K diagonal left out: {scales}")
    return notes


def _header(record: CalibrationRecord, unit: Mapping[str, Any], notes: list[str]) -> list[str]:
    return [
        f"# turncal calibration of {record.serial} (part {record.part or unit['part']}, "
        f"lot {unit['lot']}), version {record.version}, run {record.run_id}",
        "# SI: offsets m/s^2 and rad/s; scales dimensionless; in the IMU's own axes",
        *(f"# NOTE {note}" for note in notes),
    ]


def ardupilot_params(record: CalibrationRecord, unit: Mapping[str, Any]) -> ToolExport:
    """An ArduPilot parameter file (``NAME VALUE`` lines) for the first IMU."""
    notes = _flight_controller_notes(record, "ArduPilot")
    lines = _header(record, unit, notes)
    accel_offset, accel_scale, _ = _axis_model(record, "accel")
    gyro_offset = bias_vector(record, "gyro")[0].tolist()
    for index, axis in enumerate("XYZ"):
        lines.append(f"INS_ACCOFFS_{axis} {accel_offset[index]!r}")
    for index, axis in enumerate("XYZ"):
        lines.append(f"INS_ACCSCAL_{axis} {accel_scale[index]!r}")
    for index, axis in enumerate("XYZ"):
        lines.append(f"INS_GYROFFS_{axis} {gyro_offset[index]!r}")
    return ToolExport("\n".join(lines) + "\n", tuple(notes))


def px4_params(record: CalibrationRecord, unit: Mapping[str, Any]) -> ToolExport:
    """A QGroundControl parameter file (vehicle 1, component 1) for accel 0 and gyro 0."""
    notes = _flight_controller_notes(record, "PX4")
    notes.append("PX4: set CAL_ACC0_ID and CAL_GYRO0_ID to the unit's device ids on the vehicle")
    lines = _header(record, unit, notes)
    lines.append("# Vehicle-Id\tComponent-Id\tName\tValue\tType")
    accel_offset, accel_scale, _ = _axis_model(record, "accel")
    gyro_offset = bias_vector(record, "gyro")[0].tolist()
    values: list[tuple[str, float]] = []
    values += [(f"CAL_ACC0_{axis}OFF", accel_offset[i]) for i, axis in enumerate("XYZ")]
    values += [(f"CAL_ACC0_{axis}SCALE", accel_scale[i]) for i, axis in enumerate("XYZ")]
    values += [(f"CAL_GYRO0_{axis}OFF", gyro_offset[i]) for i, axis in enumerate("XYZ")]
    lines += [f"1\t1\t{name}\t{value!r}\t{PX4_REAL32}" for name, value in values]
    return ToolExport("\n".join(lines) + "\n", tuple(notes))
