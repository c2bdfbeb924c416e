"""The export formats of a calibration version, as documents: text, media type, file name.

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

ExportFormat = Literal["json", "csv", "c"]
EXPORT_FORMATS: tuple[ExportFormat, ...] = get_args(ExportFormat)
UNSAFE_IN_FILENAME = re.compile(r"[^0-9A-Za-z_.-]")


@dataclass(frozen=True)
class ExportDocument:
    """One exported version: its text, its media type and the file name to save it as."""

    text: str
    media_type: str
    filename: str


def _json_text(record: CalibrationRecord, unit: Mapping[str, Any]) -> str:
    return json.dumps(calibration_json(record, unit), indent=2, allow_nan=False) + "\n"


WRITERS: dict[ExportFormat, tuple[Callable[[CalibrationRecord, Mapping[str, Any]], str], str, str]]
WRITERS = {
    "json": (_json_text, "application/json", "json"),
    "csv": (calibration_csv, "text/csv", "csv"),
    "c": (calibration_c_header, "text/x-c", "h"),
}


def export_document(
    record: CalibrationRecord, unit: Mapping[str, Any], export_format: ExportFormat
) -> ExportDocument:
    """The version in ``export_format``, named ``SERIAL-vVERSION.EXT`` (unsafe characters: _)."""
    write, media_type, extension = WRITERS[export_format]
    stem = UNSAFE_IN_FILENAME.sub("_", f"{record.serial}-v{record.version}")
    return ExportDocument(write(record, unit), media_type, f"{stem}.{extension}")
