"""Lots: counts over each lot's units, a lot's units with their calibration state, its report."""

from __future__ import annotations

from typing import Annotated, Any

from fastapi import APIRouter, Path, Query
from fastapi.responses import Response

from turncal.service.api import API_PREFIX, EngineDep
from turncal.service.api.auth import StationKey
from turncal.service.api.models import LotSummary, LotUnit
from turncal.service.api.problems import ApiProblem, problem_responses
from turncal.service.reports import MEDIA_TYPES, ReportFormat, report_filename

router = APIRouter(prefix=API_PREFIX, tags=["lots"])

Lot = Annotated[
    str, Path(min_length=1, max_length=64, description="Lot name; may hold '/' (sent as %2F).")
]
"""A path parameter: a run may name its lot with a slash, which plain ``{lot}`` never matches."""
LOT_UNIT_FIELDS = tuple(LotUnit.model_fields)


def lot_summaries(units: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """One summary per lot of ``store.unit_summaries()`` rows, sorted by lot."""
    lots: dict[str, list[dict[str, Any]]] = {}
    for unit in units:
        lots.setdefault(unit["lot"], []).append(unit)
    return [
        {
            "lot": lot,
            "part": ", ".join(sorted({unit["part"] for unit in members})),
            "units": len(members),
            "calibrated": sum(unit["active_version"] is not None for unit in members),
            "passed": sum(unit["passed"] is True for unit in members),
            "failed": sum(unit["passed"] is False for unit in members),
            "pending_approval": sum(unit["approval"] == "pending" for unit in members),
        }
        for lot, members in sorted(lots.items())
    ]


@router.get("/lots", response_model=list[LotSummary], responses=problem_responses(401, 403))
def list_lots(engine: EngineDep, _: StationKey) -> list[dict[str, Any]]:
    """Every lot: its units, how many are calibrated, passed, failed, awaiting approval."""
    return lot_summaries(engine.store.unit_summaries())


@router.get(
    "/lots/{lot:path}/units",
    response_model=list[LotUnit],
    responses=problem_responses(401, 403, 404, 422),
)
def lot_units(lot: Lot, engine: EngineDep, _: StationKey) -> list[dict[str, Any]]:
    """The lot's units by serial: active and newest version, verdict, approval (404: no units)."""
    units = engine.store.unit_summaries(lot)
    if not units:
        raise ApiProblem(404, "not-found", f"unknown lot {lot}", lot=lot)
    return [{name: unit[name] for name in LOT_UNIT_FIELDS} for unit in units]


@router.get(
    "/lots/{lot:path}/report",
    response_class=Response,
    responses={
        200: {
            "description": "The lot's batch report: self-contained HTML, paginated PDF, or CSV.",
            "content": {
                MEDIA_TYPES["html"]: {"schema": {"type": "string"}},
                MEDIA_TYPES["pdf"]: {"schema": {"type": "string", "format": "binary"}},
                MEDIA_TYPES["csv"]: {"schema": {"type": "string"}},
            },
        },
        **problem_responses(401, 403, 404, 409, 422),
    },
)
def lot_report(
    lot: Lot,
    engine: EngineDep,
    _: StationKey,
    report_format: Annotated[
        ReportFormat, Query(alias="format", description="html, pdf or csv.")
    ] = "html",
    include_superseded: Annotated[
        bool, Query(description="Count every calibration version made in the lot.")
    ] = False,
) -> Response:
    """The lot's report (404: unknown lot, or no calibration in it yet; 409: mixed parts)."""
    # Imported here: the plotting and PDF stack loads on the first report, not at start-up.
    from turncal.service.reports.lot import LotReportError, MixedPartsError
    from turncal.service.reports.render import lot_report as render_lot_report

    try:
        document = render_lot_report(engine.store, lot, report_format, include_superseded)
    except MixedPartsError as error:
        raise ApiProblem(409, "refused", str(error), lot=lot) from None
    except LotReportError as error:
        raise ApiProblem(404, "not-found", str(error), lot=lot) from None
    filename = report_filename(lot, report_format)
    disposition = "inline" if report_format == "html" else "attachment"
    headers = {"Content-Disposition": f'{disposition}; filename="{filename}"'}
    return Response(document, media_type=MEDIA_TYPES[report_format], headers=headers)
