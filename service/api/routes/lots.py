"""Lots: counts over each lot's units, a lot's units with their calibration state, its report."""

from __future__ import annotations

from typing import Annotated, Any

from fastapi import APIRouter, Path, Query, Request
from fastapi.responses import Response

from turncal.service.api import API_PREFIX, EngineDep
from turncal.service.api.auth import StationKey
from turncal.service.api.models import LotSummary, LotUnit
from turncal.service.api.paging import Cursor, Limit, link_next, page_of, text_cursor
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


@router.get("/lots", response_model=list[LotSummary], responses=problem_responses(401, 403, 422))
def list_lots(
    request: Request,
    response: Response,
    engine: EngineDep,
    _: StationKey,
    part: Annotated[str | None, Query(min_length=1, max_length=64)] = None,
    cursor: Cursor = None,
    limit: Limit = 100,
) -> list[dict[str, Any]]:
    """Lots by name: units, calibrated, passed, failed, awaiting approval (``Link``: next)."""
    names = engine.store.lot_names(part, text_cursor(cursor), limit + 1)
    page = page_of(names, limit, str)
    link_next(request, response, page.next_key)
    if not page.items:
        return []
    return lot_summaries(engine.store.unit_summaries(page.items))


@router.get(
    "/lots/{lot:path}/units",
    response_model=list[LotUnit],
    responses=problem_responses(401, 403, 404, 422),
)
def lot_units(
    lot: Lot,
    request: Request,
    response: Response,
    engine: EngineDep,
    _: StationKey,
    cursor: Cursor = None,
    limit: Limit = 1000,
) -> list[dict[str, Any]]:
    """The lot's units by serial: active and newest version, verdict, approval (404: none)."""
    after = text_cursor(cursor)
    units = engine.store.unit_summaries(lot, after=after, limit=limit + 1)
    if not units and after is None:
        raise ApiProblem(404, "not-found", f"unknown lot {lot}", lot=lot)
    page = page_of(units, limit, lambda unit: str(unit["serial"]))
    link_next(request, response, page.next_key)
    return [{name: unit[name] for name in LOT_UNIT_FIELDS} for unit in page.items]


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
