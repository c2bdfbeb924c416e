"""The export formats of a calibration version, as documents: text, media type, file name.

turncal's own (json, csv, c: ``exports.py``) and those of the tools that consume
a calibration (imucal, imu_tk, ArduPilot, PX4: ``tool_exports.py``).

The API (``GET .../export?format=F``) and the CLI (``turncal export``) give the
same bytes for the same version and format. ``unit`` is the unit's row with
the lot the version was calibrated in (its run slot's), so that a version's
export never changes.
"""

from __future__ import annotations

import json
import re
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any, Literal, get_args

from turncal.service.calibration.exports import (
    calibration_c_header,
    calibration_csv,
    calibration_json,
)
from turncal.service.calibration.records import CalibrationRecord
from turncal.service.calibration.tool_exports import (
    ToolExport,
    ardupilot_params,
    imucal_json,
    imutk_triad,
    px4_params,
)

ExportFormat = Literal[
    "json", "csv", "c", "imucal", "imutk-accel", "imutk-gyro", "ardupilot", "px4"
]
EXPORT_FORMATS: tuple[ExportFormat, ...] = get_args(ExportFormat)
UNSAFE_IN_FILENAME = re.compile(r"[^0-9A-Za-z_.-]")
Writer = Callable[[CalibrationRecord, Mapping[str, Any]], ToolExport]


@dataclass(frozen=True)
class ExportDocument:
    """One exported version: its text, media type, the file name to save it as, and what
    the format could not express (said in the file too, where it takes comments)."""

    text: str
    media_type: str
    filename: str
    notes: tuple[str, ...]


def _plain(write: Callable[[CalibrationRecord, Mapping[str, Any]], str]) -> Writer:
    return lambda record, unit: ToolExport(write(record, unit), ())


def _json_text(record: CalibrationRecord, unit: Mapping[str, Any]) -> str:
    return json.dumps(calibration_json(record, unit), indent=2, allow_nan=False) + "\n"


WRITERS: dict[ExportFormat, tuple[Writer, str, str]] = {
    "json": (_plain(_json_text), "application/json", "json"),
    "csv": (_plain(calibration_csv), "text/csv", "csv"),
    "c": (_plain(calibration_c_header), "text/x-c", "h"),
    "imucal": (lambda record, _: imucal_json(record), "application/json", "imucal.json"),
    "imutk-accel": (lambda record, _: imutk_triad(record, "accel"), "text/plain", "acc.calib"),
    "imutk-gyro": (lambda record, _: imutk_triad(record, "gyro"), "text/plain", "gyro.calib"),
    "ardupilot": (ardupilot_params, "text/plain", "parm"),
    "px4": (px4_params, "text/plain", "params"),
}


def export_document(
    record: CalibrationRecord, unit: Mapping[str, Any], export_format: ExportFormat
) -> ExportDocument:
    """The version in ``export_format``, named ``SERIAL-vVERSION.EXT`` (unsafe characters: _)."""
    write, media_type, extension = WRITERS[export_format]
    stem = UNSAFE_IN_FILENAME.sub("_", f"{record.serial}-v{record.version}")
    written = write(record, unit)
    return ExportDocument(written.text, media_type, f"{stem}.{extension}", written.notes)
