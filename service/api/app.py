"""The FastAPI application of the station service: routers, errors, audit, metrics, dashboard."""

from __future__ import annotations

import logging
from collections.abc import AsyncIterator
from contextlib import asynccontextmanager
from importlib.resources import files
from pathlib import Path
from typing import Any

from fastapi import FastAPI
from fastapi.routing import APIRoute
from fastapi.staticfiles import StaticFiles

from turncal.service.api.auth import AuditMiddleware
from turncal.service.api.caching import ConditionalGet
from turncal.service.api.limits import EventStreamSlots, RequestLimits
from turncal.service.api.metrics import HttpMetrics, MetricsMiddleware
from turncal.service.api.models import Problem
from turncal.service.api.problems import PROBLEM_MEDIA_TYPE, install_problem_handlers
from turncal.service.api.routes import calibrations, keys, lots, runs, system, turntable, units
from turncal.service.station.engine import RunEngine

ROUTERS = (
    runs.router,
    units.router,
    calibrations.router,
    lots.router,
    turntable.router,
    keys.router,
    system.router,
    system.metrics_router,
)
WEB_DIR = Path(str(files("turncal.web")))  # the dashboard's static files, package data
PROBLEM_CONTENT = {PROBLEM_MEDIA_TYPE: {"schema": {"$ref": "#/components/schemas/Problem"}}}
DESCRIPTION = """\
Calibration runs on a 3-axis turntable for the production line. Every route but
`/api/v1/health` needs an API key (`Authorization: Bearer tc_...`, made with
`turncal keys create --role station|technician|admin`); every error is an RFC 9457
problem (`application/problem+json`).
"""

log = logging.getLogger(__name__)


class StationApi(FastAPI):
    """FastAPI whose OpenAPI document says what it does: every error is a problem."""

    def openapi(self) -> dict[str, Any]:
        if self.openapi_schema is None:
            schema = super().openapi()
            schemas = schema.setdefault("components", {}).setdefault("schemas", {})
            schemas["Problem"] = Problem.model_json_schema(
                ref_template="#/components/schemas/{model}"
            )
            for path in schema["paths"].values():
                for operation in path.values():
                    responses = operation["responses"]
                    if "requestBody" in operation:  # a body that is not JSON at all
                        responses.setdefault("400", {"description": "Bad Request"})
                    for status, response in responses.items():
                        if int(status) >= 400:
                            response["content"] = PROBLEM_CONTENT
            for unused in ("HTTPValidationError", "ValidationError"):  # FastAPI's own 422 body
                schemas.pop(unused, None)
        return super().openapi()


def operation_id(route: APIRoute) -> str:
    """A route's OpenAPI operation id: its function's name (``start_run``, ``list_units``),
    the method name a generated client gives it; stable while the function keeps its name."""
    return route.name


def mount_dashboard(app: FastAPI, web_dir: Path) -> None:
    """Serve ``web_dir`` at ``/`` (``index.html`` for directories) behind every other route.

    The files are public page code and need no key; a missing directory is
    skipped with a warning, so the API still serves.
    """
    if not web_dir.is_dir():
        log.warning("no dashboard: %s is not a directory", web_dir)
        return
    app.mount("/", StaticFiles(directory=web_dir, html=True), name="dashboard")


def create_app(engine: RunEngine, web_dir: Path | None = None) -> FastAPI:
    """The app serving ``engine`` (one app per engine: its metrics join the engine's registry).

    ``web_dir`` is the dashboard's directory (default: the packaged ``web/``).
    The app's lifespan opens the engine and closes it at shutdown;
    ``app.state.interrupted`` holds the runs found interrupted when it opened.
    Middleware, outermost first: metrics, audit, request limits (the key before the body),
    conditional GET.
    """

    @asynccontextmanager
    async def lifespan(app: FastAPI) -> AsyncIterator[None]:
        app.state.interrupted = await engine.open()
        try:
            yield
        finally:
            await engine.close()

    app = StationApi(
        title="turncal station service",
        version=system.service_version(),
        description=DESCRIPTION,
        lifespan=lifespan,
        generate_unique_id_function=operation_id,
    )
    app.state.engine = engine
    app.state.interrupted = []
    app.state.event_streams = EventStreamSlots(engine.station.service.max_event_streams)
    for router in ROUTERS:  # each carries its full paths, the metrics' route templates
        app.include_router(router)
    mount_dashboard(app, WEB_DIR if web_dir is None else web_dir)  # last: it takes any path
    install_problem_handlers(app)
    app.add_middleware(ConditionalGet)
    app.add_middleware(RequestLimits, store=engine.store, limits=engine.station.service)
    app.add_middleware(AuditMiddleware, store=engine.store)
    app.add_middleware(MetricsMiddleware, metrics=HttpMetrics(engine.registry))
    return app
