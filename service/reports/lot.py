"""A lot report's content, computed once from the store and rendered as HTML, PDF or CSV.

Each unit of the lot is reported with its home version (service/reports/members.py:
the active version, else the newest, made in this lot). Yield and failure
reasons count units by that version; a unit whose home version was revoked
counts as "revoked". The parameter statistics run over the same versions, or
over every version of the lot's units made in the lot when
``include_superseded``, leaving out revoked versions (a reviewer withdrew them).
Outliers are scored from ``MIN_OUTLIER_COUNT`` values on. All values are in
report units (service/units.py).
"""

from __future__ import annotations

from dataclasses import dataclass
from datetime import UTC, datetime
from importlib.metadata import PackageNotFoundError, version

import numpy as np

from turncal.service.calibration.units import report_scale
from turncal.service.plans.parts import PARAMETER_NAMES, PartError, PartLimits
from turncal.service.plans.search_path import SearchPath
from turncal.service.reports.members import (
    STATUSES,
    ReportedCalibration,
    UnitLine,
    UnitStatus,
    lot_membership,
)
from turncal.service.reports.statistics import (
    OUTLIER_SCORE,
    Capability,
    FloatArray,
    ParetoBar,
    capability,
    pareto,
    robust_scores,
)
from turncal.service.store import Store

MIN_OUTLIER_COUNT = 8
"""Fewest values of a parameter for its outliers to be scored."""


class LotReportError(LookupError):
    """The lot is unknown or has nothing to report."""


class MixedPartsError(LotReportError):
    """The lot's units have more than one part number (limits differ: one part per report)."""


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
    moved: list[tuple[str, str]]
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


def _limits(part: str, search: SearchPath | None) -> tuple[PartLimits | None, str]:
    try:
        limits = (search or SearchPath.of()).part(part)
    except PartError as error:
        return None, f"no limits for part {part}: capability is not computed ({error})"
    return limits, f"{part} limits version {limits.limits_version}"


def build_lot_report(
    store: Store,
    lot: str,
    include_superseded: bool = False,
    search: SearchPath | None = None,
) -> LotReport:
    """The report of ``lot``; LotReportError if it is unknown or uncalibrated, MixedPartsError
    if it mixes part numbers."""
    members = lot_membership(store.lot_contents(lot), lot)
    lines, everything = members.units, members.lot_versions
    if not lines:
        moved = f" ({len(members.moved)} units moved to other lots)" if members.moved else ""
        raise LotReportError(f"unknown lot {lot!r}: no unit belongs to it{moved}")
    parts = sorted({line.part for line in lines})
    if len(parts) > 1:
        raise MixedPartsError(f"lot {lot!r} mixes part numbers {', '.join(parts)}: one per report")
    if not everything:
        raise LotReportError(
            f"lot {lot!r} has {len(lines)} units and no calibration yet: nothing to report"
        )
    chosen = [line.calibration for line in lines if line.calibration is not None]
    included = [
        entry
        for entry in (everything if include_superseded else chosen)
        if entry.approval != "revoked"
    ]
    if not included:
        raise LotReportError(
            f"lot {lot!r}: every calibration of its {len(lines)} units was revoked: "
            "nothing to report"
        )
    limits, limits_note = _limits(parts[0], search)
    included = sorted(included, key=lambda entry: (entry.record.created_at, entry.record.id or 0))
    parameters = _parameters(included, limits)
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
        stations=sorted({entry.station for entry in everything}),
        profiles=sorted({profile for entry in everything for profile in entry.profiles}),
        solver_versions=sorted({entry.record.solver_version for entry in everything}),
        software_version=software_version(),
        first_calibration=min(entry.record.created_at for entry in everything),
        last_calibration=max(entry.record.created_at for entry in everything),
        approvers=sorted({entry.reviewed_by for entry in chosen if entry.approval == "approved"}),
        moved=members.moved,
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
    """Values beyond OUTLIER_SCORE robust sigmas of their parameter's median, worst first.

    None below MIN_OUTLIER_COUNT values: with so few, the median absolute deviation is
    one of a couple of gaps, and ordinary values would be flagged.
    """
    found: list[Outlier] = []
    if len(included) < MIN_OUTLIER_COUNT:
        return found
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
