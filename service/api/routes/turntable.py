"""The turntable: its state, a stop for anyone with a key, a jog for technicians."""

from __future__ import annotations

from typing import Any

from fastapi import APIRouter

from turncal.service.api import API_PREFIX, EngineDep
from turncal.service.api.auth import StationKey, TechnicianKey
from turncal.service.api.models import Jog, TableState
from turncal.service.api.problems import problem_responses

router = APIRouter(prefix=API_PREFIX, tags=["turntable"])


@router.get("/turntable", response_model=TableState, responses=problem_responses(401, 403))
async def table_state(engine: EngineDep, _: StationKey) -> dict[str, Any]:
    """Angles (deg), rates (deg/s), interlock and mode as last seen."""
    return engine.table_state()


@router.post(
    "/turntable/stop", response_model=TableState, responses=problem_responses(401, 403, 503)
)
async def stop_table(engine: EngineDep, principal: StationKey) -> dict[str, Any]:
    """Bring every axis to rest and open the interlock; a live run is aborted (503: no answer)."""
    return await engine.stop_table(principal.name)


@router.post(
    "/turntable/jog",
    response_model=TableState,
    responses=problem_responses(401, 403, 409, 422, 503),
)
async def jog_table(body: Jog, engine: EngineDep, principal: TechnicianKey) -> dict[str, Any]:
    """Move one axis by ``delta_deg`` degrees (409 while a run holds the table)."""
    return await engine.jog(body.axis, body.delta_deg, principal.name)
