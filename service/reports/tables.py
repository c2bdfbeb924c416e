"""The report's tables as rows of text, shared by the HTML and PDF renderers.

Numbers are formatted here once, so that both documents show the same figures.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from datetime import UTC, datetime

import numpy as np

from turncal.service.calibration.units import report_scale
from turncal.service.plans.parts import TRIADS
from turncal.service.reports.lot import LotReport
from turncal.service.reports.members import STATUSES, ReportedCalibration
from turncal.service.reports.statistics import FloatArray

MISSING = "—"
KEY_PARAMETERS = tuple(f"{triad}.b.{axis}" for triad in TRIADS for axis in "xyz")


@dataclass(frozen=True)
class TextTable:
    """A titled table: column headings and rows of cells, all text.

    The first ``text_columns`` columns are words (aligned left), the rest numbers
    (aligned right). A heading may break its line at a newline. ``wrapped`` is a
    column of free text, wrapped on paper at that share of the text width.
    """

    title: str
    columns: list[str]
    rows: list[list[str]]
    text_columns: int = 1
    wrapped: tuple[int, float] | None = None


def number(value: float | None, digits: int = 4) -> str:
    """``value`` to about ``digits`` significant figures in fixed point; the dash for None.

    Report units keep lot values between 1e-4 and 1e7, so no exponents are needed
    there; values outside that range (or not finite) use the general format.
    """
    if value is None:
        return MISSING
    size = abs(value)
    if not math.isfinite(value) or not 1e-4 <= size < 1e7:
        return f"{value:.{digits}g}"
    decimals = max(0, digits - 1 - math.floor(math.log10(size)))
    return f"{value:.{decimals}f}"


def index(value: float | None) -> str:
    """A capability index to two decimals; the dash for None."""
    return MISSING if value is None else f"{value:.2f}"


def moment(timestamp: str) -> str:
    """A stored UTC ISO-8601 timestamp to the second, for people."""
    return datetime.fromisoformat(timestamp).astimezone(UTC).strftime("%Y-%m-%d %H:%M:%S UTC")


def moved_units(report: LotReport, shown: int = 10) -> str:
    """The units calibrated here whose home version is in another lot (the first few)."""
    if not report.moved:
        return "none"
    listed = "; ".join(f"{serial} to {lot}" for serial, lot in report.moved[:shown])
    more = f"; and {len(report.moved) - shown} more" if len(report.moved) > shown else ""
    return f"{len(report.moved)} ({listed}{more})"


def header_fields(report: LotReport) -> list[tuple[str, str]]:
    """(label, value) pairs of the report's header."""
    verdicts = ", ".join(str(version) for version in report.verdict_limits_versions) or MISSING
    profiles = "; ".join(f"{name} (sha256 {digest[:16]}…)" for name, digest in report.profiles)
    scope = "every version made in the lot" if report.include_superseded else "one per unit"
    return [
        ("Lot", report.lot),
        ("Part", report.part),
        ("Limits", report.limits_note),
        ("Verdicts made against limits version", verdicts),
        ("Stations", ", ".join(report.stations)),
        ("Profiles", profiles or MISSING),
        ("Solver", ", ".join(report.solver_versions)),
        ("Software", f"turncal {report.software_version}"),
        ("Calibrated", f"{moment(report.first_calibration)} to {moment(report.last_calibration)}"),
        ("Approved by", ", ".join(report.approvers) or "nobody yet"),
        ("Calibrations in the statistics", f"{len(report.calibrations)} ({scope})"),
        ("Moved to other lots", moved_units(report)),
        ("Generated", moment(report.generated_at)),
    ]


def yield_table(report: LotReport) -> TextTable:
    """Units by status, with the share of the lot."""
    total = len(report.units)
    rows = [["units", str(total), "100 %"]]
    rows += [
        [status, str(report.counts[status]), f"{100.0 * report.counts[status] / total:.1f} %"]
        for status in STATUSES
    ]
    return TextTable("Yield", ["", "Units", "Share"], rows)


def pareto_table(report: LotReport) -> TextTable:
    rows = [
        [bar.reason, str(bar.count), f"{bar.cumulative_percent:.1f} %"]
        for bar in report.failure_reasons
    ]
    return TextTable("Failure reasons", ["Reason", "Units", "Cumulative"], rows)


def parameter_table(report: LotReport) -> TextTable:
    """Per parameter: n, mean, std, min, max, the within-lot sigma behind Cpk, the limits,
    Cpk and Ppk, outliers."""
    outliers: dict[str, int] = {}
    for outlier in report.outliers:
        outliers[outlier.parameter] = outliers.get(outlier.parameter, 0) + 1
    rows = []
    for summary in report.parameters:
        stats, limits = summary.capability, summary.limits
        rows.append(
            [
                summary.name,
                summary.unit,
                str(stats.count),
                number(stats.mean),
                number(stats.std),
                number(stats.minimum),
                number(stats.maximum),
                number(stats.sigma_within),
                MISSING if limits is None else f"{limits[0]:g}",
                MISSING if limits is None else f"{limits[1]:g}",
                index(stats.cpk),
                index(stats.ppk),
                str(outliers.get(summary.name, 0)),
            ]
        )
    columns = ["Parameter", "Unit", "n", "Mean", "Std", "Min", "Max", "Sigma within"]
    columns += ["Low limit", "High limit", "Cpk", "Ppk", "Outliers"]
    return TextTable("Parameters", columns, rows, text_columns=2)


@dataclass(frozen=True)
class QualitySeries:
    """Residual RMS or condition number of one triad, one value per calibration, in order."""

    name: str
    unit: str
    values: FloatArray
    limit: float | None


def quality_series(report: LotReport) -> list[QualitySeries]:
    """Residual RMS (report units) then condition number, accel then gyro."""
    series = []
    for quantity, name in (("residual_rms", "residual RMS"), ("condition", "condition number")):
        for triad in TRIADS:
            values = [getattr(entry, quantity)[triad] for entry in report.calibrations]
            unit = report_scale(f"{triad}.b.x")[1] if quantity == "residual_rms" else ""
            limit = report.quality_limits.get(f"{quantity}.{triad}")
            series.append(
                QualitySeries(f"{triad} {name}", unit, np.array(values, dtype=np.float64), limit)
            )
    return series


def quality_table(report: LotReport) -> TextTable:
    """Residual RMS and condition number per triad: median, worst, the part's maximum."""
    rows = [
        [
            series.name,
            series.unit,
            number(float(np.median(series.values))),
            number(float(np.max(series.values))),
            number(series.limit),
            MISSING if series.limit is None else str(int(np.sum(series.values > series.limit))),
        ]
        for series in quality_series(report)
    ]
    return TextTable(
        "Data quality", ["Quantity", "Unit", "Median", "Worst", "Maximum", "Above"], rows, 2
    )


def outlier_table(report: LotReport) -> TextTable:
    rows = [
        [o.serial, str(o.version), o.parameter, number(o.value), o.unit, f"{o.score:+.1f}"]
        for o in report.outliers
    ]
    columns = ["Serial", "Version", "Parameter", "Value", "Unit", "Robust score"]
    return TextTable("Outliers (robust score beyond 3.5)", columns, rows, text_columns=3)


def attention_table(report: LotReport) -> TextTable:
    """The units that did not pass, with why."""
    rows = [
        [line.serial, line.status, line.note or MISSING]
        for line in report.units
        if line.status != "passed"
    ]
    columns = ["Serial", "Status", "Reason"]
    return TextTable("Units that did not pass", columns, rows, 3, wrapped=(2, 0.7))


def _calibration_cells(entry: ReportedCalibration | None) -> list[str]:
    if entry is None:
        return [MISSING] * (4 + 4 + len(KEY_PARAMETERS))
    record = entry.record
    return [
        str(record.version),
        entry.approval + (f" ({entry.reviewed_by})" if entry.reviewed_by else ""),
        entry.station,
        record.created_at[:10],
        *(number(entry.residual_rms[triad], 3) for triad in TRIADS),
        *(number(entry.condition[triad], 3) for triad in TRIADS),
        *(number(entry.values[name]) for name in KEY_PARAMETERS),
    ]


def unit_table(report: LotReport) -> TextTable:
    """One row per unit: its reported version, verdict, data quality and biases."""
    columns = ["Serial", "Status", "Version", "Approval", "Station", "Date"]
    columns += [f"{triad} RMS\n({report_scale(f'{triad}.b.x')[1]})" for triad in TRIADS]
    columns += [f"{triad}\ncondition" for triad in TRIADS]
    columns += [f"{name}\n({report_scale(name)[1]})" for name in KEY_PARAMETERS]
    rows = [
        [line.serial, line.status, *_calibration_cells(line.calibration)] for line in report.units
    ]
    return TextTable("Units", columns, rows, text_columns=6, wrapped=(3, 0.12))
