"""Units: a serial's part, lot and active calibration version."""

from __future__ import annotations

from typing import Annotated, Any

from fastapi import APIRouter, Path

from turncal.service.api import API_PREFIX, EngineDep
from turncal.service.api.auth import StationKey
from turncal.service.api.models import UnitView
from turncal.service.api.problems import ApiProblem, problem_responses
from turncal.service.store import Store

router = APIRouter(prefix=API_PREFIX, tags=["units"])

Serial = Annotated[str, Path(min_length=1, max_length=64, description="Unit serial.")]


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
