"""The station service's REST API (``/api/v1``): a thin layer over the run engine.

The engine lives on the event loop with the drivers, so routes that call it
are coroutines; routes that only read or write the store are plain functions,
which FastAPI runs on worker threads, keeping the loop free for the drivers.
"""

from __future__ import annotations

from typing import Annotated, cast

from fastapi import Depends, Request

from turncal.service.station.engine import RunEngine

API_PREFIX = "/api/v1"


async def current_engine(request: Request) -> RunEngine:
    """The engine the app was created for (async: no worker thread needed to read it)."""
    return cast(RunEngine, request.app.state.engine)


EngineDep = Annotated[RunEngine, Depends(current_engine)]
