"""Lots: counts over each lot's units, and a lot's units with their calibration state."""

from __future__ import annotations

from typing import Annotated, Any

from fastapi import APIRouter, Path

from service.api import API_PREFIX, EngineDep
from service.api.auth import StationKey
from service.api.models import LotSummary, LotUnit
from service.api.problems import ApiProblem, problem_responses

router = APIRouter(prefix=API_PREFIX, tags=["lots"])

Lot = Annotated[str, Path(min_length=1, max_length=64, description="Lot name.")]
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
    "/lots/{lot}/units",
    response_model=list[LotUnit],
    responses=problem_responses(401, 403, 404, 422),
)
def lot_units(lot: Lot, engine: EngineDep, _: StationKey) -> list[dict[str, Any]]:
    """The lot's units by serial: active and newest version, verdict, approval (404: no units)."""
    units = engine.store.unit_summaries(lot)
    if not units:
        raise ApiProblem(404, "not-found", f"unknown lot {lot}", lot=lot)
    return [{name: unit[name] for name in LOT_UNIT_FIELDS} for unit in units]
