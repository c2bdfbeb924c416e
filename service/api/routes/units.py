"""Units: every unit with its calibration state, a page at a time; one serial's record and
its thermal model."""

from __future__ import annotations

from typing import Annotated, Any

from fastapi import APIRouter, Path, Query, Request, Response

from turncal.service.api import API_PREFIX, EngineDep
from turncal.service.api.auth import StationKey
from turncal.service.api.models import ThermalModelView, UnitSummary, UnitView
from turncal.service.api.paging import Cursor, Limit, link_next, page_of, text_cursor
from turncal.service.api.problems import ApiProblem, problem_responses
from turncal.service.calibration.thermal_model import ThermalModelError
from turncal.service.reports.unit_thermal import thermal_model_json, unit_thermal_model
from turncal.service.store import Store

router = APIRouter(prefix=API_PREFIX, tags=["units"])

Serial = Annotated[str, Path(min_length=1, max_length=64, description="Unit serial.")]
Text = Annotated[str | None, Query(min_length=1, max_length=64)]
UNIT_SUMMARY_FIELDS = tuple(UnitSummary.model_fields)


def known_unit(store: Store, serial: str) -> dict[str, Any]:
    """The unit's row; 404 when no run has registered it."""
    unit = store.unit(serial)
    if unit is None:
        raise ApiProblem(404, "not-found", f"unknown unit serial {serial}", serial=serial)
    return unit


@router.get(
    "/units/{serial}", response_model=UnitView, responses=problem_responses(401, 403, 404, 422)
)
def get_unit(serial: Serial, engine: EngineDep, _: StationKey) -> dict[str, Any]:
    """A unit and its active calibration version (null when none is active)."""
    unit = known_unit(engine.store, serial)
    return unit | {"active_version": engine.store.active_version(serial)}


@router.get(
    "/units/{serial}/thermal-model",
    response_model=ThermalModelView,
    responses=problem_responses(401, 403, 404, 409, 422),
)
def get_thermal_model(serial: Serial, engine: EngineDep, _: StationKey) -> dict[str, Any]:
    """Each parameter over the temperatures of the unit's calibrations (one per run; 409
    ``no-thermal-model`` when they do not span two temperatures)."""
    known_unit(engine.store, serial)
    try:
        return thermal_model_json(unit_thermal_model(engine.store, serial))
    except ThermalModelError as error:
        raise ApiProblem(409, "no-thermal-model", str(error), serial=serial) from None


@router.get("/units", response_model=list[UnitSummary], responses=problem_responses(401, 403, 422))
def list_units(
    request: Request,
    response: Response,
    engine: EngineDep,
    _: StationKey,
    lot: Text = None,
    part: Text = None,
    cursor: Cursor = None,
    limit: Limit = 100,
) -> list[dict[str, Any]]:
    """Units by serial with active and newest version, verdict and approval (``Link``: next)."""
    found = engine.store.unit_summaries(lot, part=part, after=text_cursor(cursor), limit=limit + 1)
    page = page_of(found, limit, lambda unit: str(unit["serial"]))
    link_next(request, response, page.next_key)
    return [{name: unit[name] for name in UNIT_SUMMARY_FIELDS} for unit in page.items]
