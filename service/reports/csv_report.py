"""The lot report as CSV: one row per unit (and per superseded version when asked for).

Columns: the unit, its status and the version's role (reported; with superseded
versions asked for, also superseded or newer: a later version that is not the
unit's active one), the version and its verdict, then each of the 24
parameters and its 1-sigma in report units (the unit in the heading), then
residual RMS and condition numbers. Numbers are written in full precision;
cells of a unit without a calibration are empty.
"""

from __future__ import annotations

import csv
import io

from turncal.service.calibration.units import report_scale
from turncal.service.plans.parts import PARAMETER_NAMES, TRIADS
from turncal.service.reports.lot import LotReport
from turncal.service.reports.members import ReportedCalibration

FORMULA_STARTS = ("=", "+", "-", "@", "\t", "\r")
UNIT_COLUMNS = ("lot", "serial", "part", "status", "version_role")
CALIBRATION_COLUMNS = (
    "version",
    "verdict",
    "active",
    "approval",
    "reviewed_by",
    "station",
    "run_id",
    "calibrated_at",
    "limits_version",
    "failures",
    "outliers",
)


def csv_columns() -> list[str]:
    """Every column heading, in order."""
    columns = [*UNIT_COLUMNS, *CALIBRATION_COLUMNS]
    for name in PARAMETER_NAMES:
        unit = report_scale(name)[1]
        columns += [f"{name} [{unit}]", f"{name} sigma [{unit}]"]
    columns += [f"residual_rms.{triad} [{report_scale(f'{triad}.b.x')[1]}]" for triad in TRIADS]
    columns += [f"condition.{triad}" for triad in TRIADS]
    return columns


def text(value: str) -> str:
    """A text cell that a spreadsheet will not run: a leading ``= + - @`` (or tab, CR)
    is escaped with an apostrophe, as OWASP advises against CSV formula injection."""
    return f"'{value}" if value[:1] in FORMULA_STARTS else value


def _calibration_cells(entry: ReportedCalibration, outliers: list[str]) -> list[object]:
    record = entry.record
    cells: list[object] = [
        record.version,
        {True: "passed", False: "failed", None: ""}[record.passed],
        "yes" if entry.active else "no",
        entry.approval,
        text(entry.reviewed_by),
        text(entry.station),
        record.run_id,
        record.created_at,
        "" if record.limits_version is None else record.limits_version,
        "; ".join(str(failure["message"]) for failure in record.failures),
        " ".join(outliers),
    ]
    for name in PARAMETER_NAMES:
        cells += [repr(entry.values[name]), repr(entry.sigmas[name])]
    cells += [repr(entry.residual_rms[triad]) for triad in TRIADS]
    cells += [repr(entry.condition[triad]) for triad in TRIADS]
    return cells


def render_csv(report: LotReport) -> bytes:
    """The report's per-unit table as UTF-8 CSV with a heading row."""
    flagged: dict[tuple[str, int], list[str]] = {}
    for outlier in report.outliers:
        flagged.setdefault((outlier.serial, outlier.version), []).append(outlier.parameter)
    units = {line.serial: line for line in report.units}
    reported_version = {
        line.serial: line.calibration.record.version
        for line in report.units
        if line.calibration is not None
    }
    reported = set(reported_version.items())
    buffer = io.StringIO()
    writer = csv.writer(buffer, lineterminator="\n")
    writer.writerow(csv_columns())
    blank = [""] * (len(csv_columns()) - len(UNIT_COLUMNS))
    for line in report.units:
        head = [text(report.lot), text(line.serial), text(line.part), line.status]
        entry = line.calibration
        if entry is None:
            writer.writerow([*head, "", *blank])
            continue
        own = flagged.get((line.serial, entry.record.version), [])
        writer.writerow([*head, "reported", *_calibration_cells(entry, own)])
    for entry in report.calibrations:
        record = entry.record
        if (record.serial, record.version) not in reported:
            own = flagged.get((record.serial, record.version), [])
            unit = units[record.serial]
            role = "superseded" if record.version < reported_version[record.serial] else "newer"
            head = [text(report.lot), text(record.serial), text(unit.part), unit.status, role]
            writer.writerow([*head, *_calibration_cells(entry, own)])
    return buffer.getvalue().encode("utf-8")
