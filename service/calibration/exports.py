"""A calibration version exported for firmware (C header) and for people (JSON, CSV).

Model: ``output = K @ input + b``, so firmware corrects with
``input = K_inv @ (output - b)``. JSON and the C header are in SI (bias m/s^2 or
rad/s, K dimensionless); the CSV has SI and report units (mg, deg/h, ppm, mrad) side by side.
"""

from __future__ import annotations

import csv
import io
import math
import re
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray

from turncal.service.calibration.records import CalibrationRecord
from turncal.service.calibration.solver import AXIS_NAMES
from turncal.service.calibration.units import report_scale, report_value

EXPORT_FORMAT = "turncal-calibration"
EXPORT_FORMAT_VERSION = 1
MODEL = "output = K @ input + b; input = K_inv @ (output - b)"
TRIADS = ("accel", "gyro")
UNITS = {
    "accel.b": "m/s^2",
    "gyro.b": "rad/s",
    "K": "1",
    "accel.drift": "m/s^2/s",
    "gyro.drift": "rad/s/s",
    "residual_rms.accel": "m/s^2",
    "residual_rms.gyro": "rad/s",
    "condition": "1",
}
CSV_COLUMNS = (
    "parameter",
    "estimate",
    "sigma",
    "unit",
    "report_estimate",
    "report_sigma",
    "report_unit",
)

FloatArray = NDArray[np.float64]


def bias_vector(record: CalibrationRecord, triad: str) -> tuple[FloatArray, FloatArray]:
    """(estimate, sigma) of the triad's bias, each (3,), SI."""
    values = [record.params[f"{triad}.b.{axis}"] for axis in AXIS_NAMES]
    return np.array([v.estimate for v in values]), np.array([v.sigma for v in values])


def k_matrix(record: CalibrationRecord, triad: str) -> tuple[FloatArray, FloatArray]:
    """(estimate, sigma) of the triad's K, each (3, 3), row = output axis."""
    values = [
        record.params[f"{triad}.K.{row}{column}"] for row in AXIS_NAMES for column in AXIS_NAMES
    ]
    estimate = np.array([v.estimate for v in values]).reshape(3, 3)
    return estimate, np.array([v.sigma for v in values]).reshape(3, 3)


def _triad_json(record: CalibrationRecord, triad: str) -> dict[str, Any]:
    bias, bias_sigma = bias_vector(record, triad)
    K, K_sigma = k_matrix(record, triad)
    return {
        "b": bias.tolist(),
        "b_sigma": bias_sigma.tolist(),
        "K": K.tolist(),
        "K_sigma": K_sigma.tolist(),
        "K_inv": np.linalg.inv(K).tolist(),
    }


def calibration_json(record: CalibrationRecord, unit: Mapping[str, Any]) -> dict[str, Any]:
    """The full calibration as a JSON-able mapping (SI; ``units`` names every unit)."""
    return {
        "format": EXPORT_FORMAT,
        "format_version": EXPORT_FORMAT_VERSION,
        "serial": record.serial,
        "part": record.part or unit["part"],
        "lot": unit["lot"],
        "version": record.version,
        "run_id": record.run_id,
        "created_at": record.created_at,
        "solver_version": record.solver_version,
        "solver_mode": record.solver_mode,
        "profile_hash": record.profile_hash,
        "model": MODEL,
        "units": dict(UNITS),
        **{triad: _triad_json(record, triad) for triad in TRIADS},
        "bias_drift": {
            name: {"estimate": value.estimate, "sigma": value.sigma}
            for name, value in record.bias_drift.items()
        },
        "residual_rms": dict(record.residual_rms),
        "condition": dict(record.condition),
        "verdict": {
            "part": record.part,
            "limits_version": record.limits_version,
            "passed": record.passed,
            "failures": list(record.failures),
        },
    }


def _exact(value: float) -> str:
    """The shortest text that reads back as exactly ``value``."""
    return repr(float(value))


def calibration_csv(record: CalibrationRecord, unit: Mapping[str, Any]) -> str:
    """One row per parameter in the record's order; floats written round-trip exact.

    ``unit`` is accepted for symmetry with the other exports; the rows carry no unit data.
    """
    out = io.StringIO()
    writer = csv.writer(out)
    writer.writerow(CSV_COLUMNS)
    for name, value in record.params.items():
        factor, report_unit = report_scale(name)
        si_unit = UNITS.get(name.rsplit(".", 1)[0], UNITS["K"])
        writer.writerow(
            [
                name,
                _exact(value.estimate),
                _exact(value.sigma),
                si_unit,
                _exact(report_value(name, value.estimate)),
                _exact(value.sigma * factor),
                report_unit,
            ]
        )
    return out.getvalue()


def _guard(serial: str) -> str:
    """An include guard from the serial, upper-cased and limited to [A-Z0-9_]."""
    return f"TURNCAL_CALIBRATION_{re.sub(r'[^A-Z0-9_]', '_', serial.upper())}_H"


def comment_text(text: object) -> str:
    """Text safe inside a C block comment: printable ASCII, no comment terminator."""
    printable = re.sub(r"[^\x20-\x7e]", "?", str(text))
    return printable.replace("*/", "* /")


def c_float(value: float, where: str) -> str:
    """A float32 literal with 9 significant digits (round-trips a float32)."""
    if not math.isfinite(value):
        raise ValueError(f"{where}: cannot export the non-finite value {value!r}")
    return f"{value:.8e}f"


def _c_vector(values: Sequence[float], where: str) -> str:
    return "{" + ", ".join(c_float(v, f"{where}[{k}]") for k, v in enumerate(values)) + "}"


def _c_arrays(record: CalibrationRecord, triad: str) -> list[str]:
    name = f"TURNCAL_{triad.upper()}"
    bias = bias_vector(record, triad)[0].tolist()
    K_inv = np.linalg.inv(k_matrix(record, triad)[0]).tolist()
    rows = [f"    {_c_vector(row, f'{name}_K_INV[{k}]')}," for k, row in enumerate(K_inv)]
    return [
        f"static const float {name}_BIAS[3] = {_c_vector(bias, f'{name}_BIAS')};",
        f"static const float {name}_K_INV[3][3] = {{",
        *rows,
        "};",
    ]


def calibration_c_header(record: CalibrationRecord, unit: Mapping[str, Any]) -> str:
    """A C header with the biases and inverse K of both triads (SI, float32)."""
    guard = _guard(record.serial)
    facts = {
        "serial": record.serial,
        "part": record.part or unit["part"],
        "lot": unit["lot"],
        "version": record.version,
        "run": record.run_id,
        "created": record.created_at,
        "solver": f"{record.solver_version} ({record.solver_mode} mode)",
        "profile hash": record.profile_hash,
        "model": MODEL,
        "units": "accel bias m/s^2, gyro bias rad/s, K_inv dimensionless",
    }
    comment = [f" * {key + ':':<14}{comment_text(value)}" for key, value in facts.items()]
    lines = [
        "/* turncal calibration: generated by turncal — do not edit.",
        *comment,
        " */",
        f"#ifndef {guard}",
        f"#define {guard}",
        "",
        f"#define TURNCAL_CALIBRATION_VERSION {record.version}",
        "",
        *_c_arrays(record, "accel"),
        "",
        *_c_arrays(record, "gyro"),
        "",
        f"#endif /* {guard} */",
        "",
    ]
    return "\n".join(lines)
