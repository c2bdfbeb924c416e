"""Health (no key needed), Prometheus metrics and the audit log."""

from __future__ import annotations

from importlib.metadata import PackageNotFoundError, version
from typing import Annotated, Any

from fastapi import APIRouter, Query
from fastapi.responses import Response
from prometheus_client import CONTENT_TYPE_LATEST, generate_latest

from turncal.service.api import API_PREFIX, EngineDep
from turncal.service.api.auth import AdminKey, StationKey
from turncal.service.api.models import AuditEntry, Health
from turncal.service.api.problems import problem_responses

router = APIRouter(prefix=API_PREFIX, tags=["system"])
metrics_router = APIRouter(tags=["system"])


def service_version() -> str:
    """The installed turncal version ("unknown" when run from a source tree not installed)."""
    try:
        return version("turncal")
    except PackageNotFoundError:
        return "unknown"


@router.get("/health", response_model=Health)
async def health(engine: EngineDep) -> dict[str, Any]:
    """Whether the table and the IMUs answer; the run in progress, if any. No key needed."""
    return {"version": service_version(), "station": engine.station.name} | engine.health()


@router.get("/audit", response_model=list[AuditEntry], responses=problem_responses(401, 403, 422))
def audit(
    engine: EngineDep, _: AdminKey, limit: Annotated[int, Query(ge=1, le=1000)] = 100
) -> list[dict[str, Any]]:
    """Mutating requests, newest first: who, role, method, path, status."""
    return engine.store.audit(limit)


@metrics_router.get(
    "/metrics",
    response_class=Response,
    responses={
        200: {
            "description": "Prometheus text exposition format.",
            "content": {"text/plain": {"schema": {"type": "string"}}},
        },
        **problem_responses(401, 403),
    },
)
def metrics(engine: EngineDep, _: StationKey) -> Response:
    """The engine's metrics and the HTTP request counts and latencies."""
    return Response(generate_latest(engine.registry), media_type=CONTENT_TYPE_LATEST)
