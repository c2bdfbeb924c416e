"""A lot report's content, computed once from the store and rendered as HTML, PDF or CSV.

Each unit of the lot is reported with one calibration version: its active one
when that was made in the lot, otherwise its newest version made in the lot.
Yield and failure reasons count units by that version; a unit whose reported
version was revoked counts as "revoked". The parameter statistics run over the
same versions, or over every version made in the lot when ``include_superseded``,
leaving out revoked versions (a reviewer withdrew them). All values are in
report units (service/units.py).
"""

from __future__ import annotations

from dataclasses import dataclass
from datetime import UTC, datetime
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path
from typing import Any, Literal

import numpy as np

from service.parts import PARAMETER_NAMES, TRIADS, PartError, PartLimits, load_part
from service.records import CalibrationRecord
from service.reports.statistics import (
    OUTLIER_SCORE,
    Capability,
    FloatArray,
    ParetoBar,
    capability,
    pareto,
    robust_scores,
)
from service.store import Store
from service.store.lots import LotContents
from service.store.reviews import approval
from service.units import report_scale, report_value

UnitStatus = Literal["passed", "failed", "no verdict", "revoked", "not calibrated"]
STATUSES: tuple[UnitStatus, ...] = ("passed", "failed", "no verdict", "revoked", "not calibrated")


class LotReportError(LookupError):
    """The lot is unknown or has nothing to report."""


class MixedPartsError(LotReportError):
    """The lot's units have more than one part number (limits differ: one part per report)."""


@dataclass(frozen=True)
class ReportedCalibration:
    """One calibration version in report units, with where and how it was made."""

    record: CalibrationRecord
    active: bool
    approval: str
    approved_by: str
    station: str
    values: dict[str, float]
    sigmas: dict[str, float]
    residual_rms: dict[str, float]
    condition: dict[str, float]


@dataclass(frozen=True)
class UnitLine:
    """One unit of the lot: its status and the version it is reported with (if any)."""

    serial: str
    part: str
    status: UnitStatus
    calibration: ReportedCalibration | None
    note: str


@dataclass(frozen=True)
class Outlier:
    """A value whose robust score is beyond ``OUTLIER_SCORE``."""

    serial: str
    version: int
    parameter: str
    value: float
    unit: str
    score: float


@dataclass(frozen=True)
class ParameterSummary:
    """One of the 24 parameters across the lot (report units)."""

    name: str
    unit: str
    values: FloatArray
    limits: tuple[float, float] | None
    capability: Capability


@dataclass(frozen=True)
class LotReport:
    """Everything a lot report shows; see the module docstring for which versions count."""

    lot: str
    part: str
    limits: PartLimits | None
    limits_note: str
    verdict_limits_versions: list[int]
    stations: list[str]
    profiles: list[tuple[str, str]]
    solver_versions: list[str]
    software_version: str
    first_calibration: str
    last_calibration: str
    approvers: list[str]
    generated_at: str
    include_superseded: bool
    units: list[UnitLine]
    calibrations: list[ReportedCalibration]
    counts: dict[UnitStatus, int]
    failure_reasons: list[ParetoBar]
    parameters: list[ParameterSummary]
    quality_limits: dict[str, float]
    outliers: list[Outlier]


def software_version() -> str:
    """The installed turncal version, or "unknown" when run from a bare source tree."""
    try:
        return version("turncal")
    except PackageNotFoundError:
        return "unknown"


def failure_reason(check: str) -> str:
    """A failure's check name as a Pareto category."""
    kind, _, subject = check.partition(":")
    if not subject:
        return f"{check} outside limits"
    if kind == "sigma":
        return f"sigma of {subject} above maximum"
    what = "residual RMS" if kind == "residual_rms" else "condition number"
    return f"{subject} {what} above maximum"


def _reported(
    record: CalibrationRecord, contents: LotContents, active: bool
) -> ReportedCalibration:
    reviews = [review for review in contents.reviews if review["serial"] == record.serial]
    approvals = [
        review["actor"]
        for review in reviews
        if (review["version"], review["action"]) == (record.version, "approve")
    ]
    factors = {triad: report_scale(f"{triad}.b.x")[0] for triad in TRIADS}
    return ReportedCalibration(
        record=record,
        active=active,
        approval=approval(reviews, record.version),
        approved_by=approvals[-1] if approvals else "",
        station=contents.runs[record.run_id]["station"],
        values={name: report_value(name, record.params[name].estimate) for name in PARAMETER_NAMES},
        sigmas={
            name: record.params[name].sigma * report_scale(name)[0] for name in PARAMETER_NAMES
        },
        residual_rms={triad: record.residual_rms[triad] * factors[triad] for triad in TRIADS},
        condition={triad: record.condition[triad] for triad in TRIADS},
    )


def _status(entry: ReportedCalibration) -> UnitStatus:
    if entry.approval == "revoked":
        return "revoked"
    if entry.record.passed is None:
        return "no verdict"
    return "passed" if entry.record.passed else "failed"


def _unit_line(
    unit: dict[str, Any], reported: list[ReportedCalibration], slot_reason: str
) -> UnitLine:
    """The unit with its active version, else its newest; the note says why it failed or waits."""
    chosen = next((entry for entry in reported if entry.active), reported[-1] if reported else None)
    if chosen is None:
        note = slot_reason or "no run of this lot yet"
        return UnitLine(unit["serial"], unit["part"], "not calibrated", None, note)
    note = "; ".join(str(failure["message"]) for failure in chosen.record.failures)
    return UnitLine(unit["serial"], unit["part"], _status(chosen), chosen, note)


def _unit_lines(contents: LotContents) -> tuple[list[UnitLine], list[ReportedCalibration]]:
    """One line per unit, and every version of the lot as ReportedCalibration, by serial."""
    versions: dict[str, list[CalibrationRecord]] = {}
    for record in contents.calibrations:
        versions.setdefault(record.serial, []).append(record)
    slot_reasons: dict[str, str] = {}
    for slot in contents.slots:  # oldest run first: the newest reason wins
        if slot["reason"]:
            slot_reasons[slot["serial"]] = f"run {slot['run_id']}: {slot['reason']}"
        else:
            slot_reasons.setdefault(slot["serial"], f"run {slot['run_id']}: slot {slot['status']}")
    lines, everything = [], []
    for unit in contents.units:
        serial = unit["serial"]
        active_id = contents.active_ids.get(serial)
        reported = [
            _reported(record, contents, record.id == active_id)
            for record in versions.get(serial, [])
        ]
        everything += reported
        lines.append(_unit_line(unit, reported, slot_reasons.get(serial, "")))
    return lines, everything


def _limits(part: str, parts_dir: Path | None) -> tuple[PartLimits | None, str]:
    try:
        limits = load_part(part, parts_dir)
    except PartError as error:
        return None, f"no limits for part {part}: capability is not computed ({error})"
    return limits, f"{part} limits version {limits.limits_version}"


def build_lot_report(
    store: Store,
    lot: str,
    include_superseded: bool = False,
    parts_dir: Path | None = None,
) -> LotReport:
    """The report of ``lot``; LotReportError if it is unknown or uncalibrated, MixedPartsError
    if it mixes part numbers."""
    contents = store.lot_contents(lot)
    if not contents.units:
        raise LotReportError(f"unknown lot {lot!r}: no unit was ever registered in it")
    parts = sorted({unit["part"] for unit in contents.units})
    if len(parts) > 1:
        raise MixedPartsError(f"lot {lot!r} mixes part numbers {', '.join(parts)}: one per report")
    if not contents.calibrations:
        raise LotReportError(
            f"lot {lot!r} has {len(contents.units)} units and no calibration yet: nothing to report"
        )
    limits, limits_note = _limits(parts[0], parts_dir)
    lines, everything = _unit_lines(contents)
    chosen = [line.calibration for line in lines if line.calibration is not None]
    included = [
        entry
        for entry in (everything if include_superseded else chosen)
        if entry.approval != "revoked"
    ]
    included = sorted(included, key=lambda entry: (entry.record.created_at, entry.record.id or 0))
    parameters = _parameters(included, limits)
    runs = [contents.runs[entry.record.run_id] for entry in everything]
    failed = [
        line.calibration.record for line in lines if line.status == "failed" and line.calibration
    ]
    return LotReport(
        lot=lot,
        part=parts[0],
        limits=limits,
        limits_note=limits_note,
        verdict_limits_versions=sorted(
            {entry.record.limits_version for entry in included if entry.record.limits_version}
        ),
        stations=sorted({run["station"] for run in runs}),
        profiles=sorted({(p["name"], p["hash"]) for run in runs for p in run["profiles"]}),
        solver_versions=sorted({entry.record.solver_version for entry in everything}),
        software_version=software_version(),
        first_calibration=min(entry.record.created_at for entry in everything),
        last_calibration=max(entry.record.created_at for entry in everything),
        approvers=sorted({entry.approved_by for entry in chosen if entry.approved_by}),
        generated_at=datetime.now(UTC).isoformat(timespec="seconds"),
        include_superseded=include_superseded,
        units=lines,
        calibrations=included,
        counts={status: sum(line.status == status for line in lines) for status in STATUSES},
        failure_reasons=pareto(
            failure_reason(str(failure["check"]))
            for record in failed
            for failure in record.failures
        ),
        parameters=parameters,
        quality_limits=_quality_limits(limits),
        outliers=_outliers(included, parameters),
    )


def _parameters(
    included: list[ReportedCalibration], limits: PartLimits | None
) -> list[ParameterSummary]:
    summaries = []
    for name in PARAMETER_NAMES:
        values = np.array([entry.values[name] for entry in included], dtype=np.float64)
        interval = None if limits is None else limits.params[name]
        summaries.append(
            ParameterSummary(
                name, report_scale(name)[1], values, interval, capability(values, interval)
            )
        )
    return summaries


def _quality_limits(limits: PartLimits | None) -> dict[str, float]:
    """``residual_rms.<triad>`` (report units) and ``condition.<triad>`` maxima of the part."""
    if limits is None:
        return {}
    found = {f"residual_rms.{triad}": high for triad, high in limits.residual_rms_max.items()}
    return found | {f"condition.{triad}": high for triad, high in limits.condition_max.items()}


def _outliers(
    included: list[ReportedCalibration], parameters: list[ParameterSummary]
) -> list[Outlier]:
    """Values beyond OUTLIER_SCORE robust sigmas of their parameter's median, worst first."""
    found = []
    for summary in parameters:
        scores = robust_scores(summary.values)
        for entry, value, score in zip(included, summary.values, scores, strict=True):
            if abs(score) > OUTLIER_SCORE:
                record = entry.record
                found.append(
                    Outlier(
                        record.serial,
                        record.version,
                        summary.name,
                        float(value),
                        summary.unit,
                        float(score),
                    )
                )
    return sorted(found, key=lambda outlier: -abs(outlier.score))
