"""Health (no key needed), Prometheus metrics and the audit log."""

from __future__ import annotations

from importlib.metadata import PackageNotFoundError, version
from typing import Annotated, Any

from fastapi import APIRouter, Query, Request
from fastapi.responses import Response
from prometheus_client import CONTENT_TYPE_LATEST, generate_latest

from turncal.service.api import API_PREFIX, EngineDep
from turncal.service.api.auth import AdminKey, StationKey
from turncal.service.api.models import AuditEntry, Health, WebhookStatus
from turncal.service.api.paging import (
    Before,
    Cursor,
    From,
    Limit,
    id_cursor,
    link_next,
    page_of,
    stored_time,
)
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
async def get_health(engine: EngineDep) -> dict[str, Any]:
    """Whether the table and the IMUs answer; the run in progress, if any. No key needed."""
    return {"version": service_version(), "station": engine.station.name} | engine.health()


@router.get("/audit", response_model=list[AuditEntry], responses=problem_responses(401, 403, 422))
def list_audit(
    request: Request,
    response: Response,
    engine: EngineDep,
    _: AdminKey,
    actor: Annotated[
        str | None, Query(min_length=1, max_length=64, description="A key name.")
    ] = None,
    at_from: From = None,
    at_before: Before = None,
    cursor: Cursor = None,
    limit: Limit = 100,
) -> list[dict[str, Any]]:
    """Mutating requests, newest first: who, role, method, path, status (``Link``: next)."""
    found = engine.store.audit(
        limit + 1,
        before_id=id_cursor(cursor),
        actor=actor,
        at_from=stored_time(at_from),
        at_before=stored_time(at_before),
    )
    page = page_of(found, limit, lambda entry: int(entry["id"]))
    link_next(request, response, page.next_key)
    return page.items


@router.get("/webhooks", response_model=list[WebhookStatus], responses=problem_responses(401, 403))
def list_webhooks(engine: EngineDep, _: AdminKey) -> list[dict[str, Any]]:
    """Each webhook: what it delivered last, its failed tries and the last error."""
    return [
        {
            "name": hook.config.name,
            "url": hook.config.url,
            "events": list(hook.config.events),
            "delivered_event_id": hook.state.delivered_event_id,
            "failures": hook.state.failures,
            "last_error": hook.state.last_error,
        }
        for hook in engine.webhooks
    ]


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
def get_metrics(engine: EngineDep, _: StationKey) -> Response:
    """The engine's metrics and the HTTP request counts and latencies."""
    return Response(generate_latest(engine.registry), media_type=CONTENT_TYPE_LATEST)
