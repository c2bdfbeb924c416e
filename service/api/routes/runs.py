"""Runs: start, list, follow (views and Server-Sent Events), pause, resume, abort."""

from __future__ import annotations

import asyncio
import dataclasses
from collections.abc import AsyncIterator
from typing import Annotated, Any

from fastapi import APIRouter, Depends, Header, Path, Query, Request, Response
from fastapi.sse import EventSourceResponse, ServerSentEvent

from turncal.service.api import API_PREFIX, EngineDep
from turncal.service.api.auth import StationKey, TechnicianKey, note_audit
from turncal.service.api.limits import EventStreamSlots
from turncal.service.api.models import ROW_ID_MAX, StartRun, WindowView
from turncal.service.api.paging import (
    Before,
    Cursor,
    From,
    Limit,
    id_cursor,
    link_next,
    page_of,
    pair_cursor,
    stored_time,
)
from turncal.service.api.problems import problem_responses
from turncal.service.calibration.records import WindowKind
from turncal.service.station.engine import Event, RunEngine
from turncal.service.station.run_view import RunView
from turncal.service.store.lifecycle import TERMINAL_STATUSES, RunStatus
from turncal.service.store.runs import RunFilters, RunRequest, SlotRequest

router = APIRouter(prefix=API_PREFIX, tags=["runs"])

RunId = Annotated[int, Path(ge=1, le=ROW_ID_MAX, description="Run id.")]
TERMINAL_CHECK_S = 1.0  # how often a run's stream looks for a terminal state between events


def event_message(event: Event) -> ServerSentEvent:
    """An engine event on the wire: id, kind as the event name, run id and time in the data."""
    return ServerSentEvent(
        id=None if event.id is None else str(event.id),
        event=event.kind,
        data={"run_id": event.run_id, "at": event.at, **event.data},
    )


def state_message(view: RunView) -> ServerSentEvent:
    return ServerSentEvent(event="state", data=dataclasses.asdict(view))


@router.post(
    "/runs",
    status_code=201,
    response_model=RunView,
    responses={
        200: {"model": RunView, "description": "An idempotent retry: the run it started."},
        **problem_responses(401, 403, 409, 422),
    },
)
async def start_run(
    body: StartRun,
    request: Request,
    response: Response,
    engine: EngineDep,
    principal: StationKey,
    idempotency_key: Annotated[
        str | None,
        Header(
            alias="Idempotency-Key",
            min_length=1,
            max_length=128,
            description="A retry with the same key and body returns the same run.",
        ),
    ] = None,
) -> RunView:
    """Start a run on the table (409 while another run holds it)."""
    start = RunRequest(
        slots=tuple(SlotRequest(s.slot, s.serial, body.lot, body.part) for s in body.slots),
        profiles=tuple(body.profiles),
        lot=body.lot,
        part=body.part,
        mode=body.mode,
        verify=body.verify,
    )
    view, created = await engine.start_run(start, principal.name, idempotency_key)
    note_audit(request, run_id=view.id)
    response.status_code = 201 if created else 200
    response.headers["Location"] = request.url_for("get_run", run_id=view.id).path
    return view


Text = Annotated[str | None, Query(min_length=1, max_length=64)]


@router.get("/runs", response_model=list[RunView], responses=problem_responses(401, 403, 422))
async def list_runs(
    request: Request,
    response: Response,
    engine: EngineDep,
    _: StationKey,
    status: RunStatus | None = None,
    lot: Text = None,
    part: Text = None,
    serial: Annotated[
        str | None, Query(min_length=1, max_length=64, description="A unit in it.")
    ] = None,
    station: Annotated[
        str | None, Query(min_length=1, max_length=64, description="Default: this one.")
    ] = None,
    created_from: From = None,
    created_before: Before = None,
    cursor: Cursor = None,
    limit: Limit = 100,
) -> list[RunView]:
    """Runs, newest first (by id), a page at a time (``Link: <...>; rel="next"``)."""
    filters = RunFilters(
        station=station,
        status=status,
        lot=lot,
        part=part,
        serial=serial,
        created_from=stored_time(created_from),
        created_before=stored_time(created_before),
        before_id=id_cursor(cursor),
    )
    page = page_of(engine.list_runs(filters, limit + 1), limit, lambda view: view.id)
    link_next(request, response, page.next_key)
    return page.items


@router.get(
    "/runs/{run_id}", response_model=RunView, responses=problem_responses(401, 403, 404, 422)
)
async def get_run(run_id: RunId, engine: EngineDep, _: StationKey) -> RunView:
    """A run's state, step, progress, ETA and per-slot status."""
    return engine.describe_run(run_id)


@router.get(
    "/runs/{run_id}/windows",
    response_model=list[WindowView],
    responses=problem_responses(401, 403, 404, 422),
)
async def list_windows(
    run_id: RunId,
    request: Request,
    response: Response,
    engine: EngineDep,
    _: StationKey,
    slot: Annotated[int | None, Query(ge=0, le=ROW_ID_MAX)] = None,
    kind: WindowKind | None = None,
    cursor: Cursor = None,
    limit: Limit = 1000,
) -> list[dict[str, Any]]:
    """The run's committed windows by sequence, then slot, a page at a time (``Link``)."""
    engine.describe_run(run_id)
    after = pair_cursor(cursor)
    found = engine.store.windows(run_id, slot, kind=kind, after=after, limit=limit + 1)
    page = page_of(found, limit, lambda window: (window.sequence, window.slot))
    link_next(request, response, page.next_key)
    return [dataclasses.asdict(window) for window in page.items]


COMMAND_RESPONSES = problem_responses(401, 403, 404, 409, 422)


@router.post("/runs/{run_id}/pause", response_model=RunView, responses=COMMAND_RESPONSES)
async def pause_run(run_id: RunId, engine: EngineDep, principal: TechnicianKey) -> RunView:
    """Pause at the next window boundary."""
    return await engine.pause(run_id, principal.name)


@router.post("/runs/{run_id}/resume", response_model=RunView, responses=COMMAND_RESPONSES)
async def resume_run(run_id: RunId, engine: EngineDep, principal: TechnicianKey) -> RunView:
    """Continue a paused run, or a failed or interrupted one after its last committed window."""
    return await engine.resume(run_id, principal.name)


@router.post("/runs/{run_id}/abort", response_model=RunView, responses=COMMAND_RESPONSES)
async def abort_run(run_id: RunId, engine: EngineDep, principal: TechnicianKey) -> RunView:
    """Abort: the table is brought to a safe stop."""
    return await engine.abort(run_id, principal.name)


async def known_run(run_id: RunId, engine: EngineDep) -> int:
    """404 before a stream starts when the run does not exist."""
    engine.describe_run(run_id)
    return run_id


def released(engine: RunEngine, run_id: int) -> bool:
    """The engine no longer holds the run: its last events (calibrations) are out."""
    held: int | None = engine.health()["run_id"]
    return held != run_id


async def next_event(pending: asyncio.Queue[Event]) -> Event | None:
    """The next event, or None after ``TERMINAL_CHECK_S`` without one."""
    try:
        async with asyncio.timeout(TERMINAL_CHECK_S):
            return await pending.get()
    except TimeoutError:
        return None


def journaled_event(row: dict[str, Any]) -> Event:
    """A row of the run journal as the event it was published as."""
    return Event(int(row["id"]), int(row["run_id"]), str(row["kind"]), str(row["at"]), row["data"])


async def run_stream(
    engine: RunEngine, run_id: int, last_event_id: int | None = None
) -> AsyncIterator[ServerSentEvent]:
    """The run's state, its events, and its state again once it is over.

    A client that lost its stream reconnects with the id of the last event it
    got (``Last-Event-ID``): the journaled events after it are sent again first,
    then the live ones, none twice.

    The run is read again only on its state events (not on every window or
    progress event: the drivers share this event loop) and when the stream
    has been quiet for ``TERMINAL_CHECK_S``, since the run's last event and
    its terminal status may reach the store in either order.
    """
    async with engine.subscribe() as events:
        view = engine.describe_run(run_id)
        yield state_message(view)
        pending = asyncio.Queue[Event]()

        async def forward() -> None:
            async for event in events:
                if event.run_id == run_id:
                    await pending.put(event)

        forwarder = asyncio.create_task(forward())
        try:
            terminal = view.status in TERMINAL_STATUSES
            replayed = last_event_id or 0
            if last_event_id is not None:
                for row in engine.store.events(run_id, last_event_id):
                    replayed = int(row["id"])
                    yield event_message(journaled_event(row))
                    if row["kind"] == "state":
                        terminal = row["data"]["status"] in TERMINAL_STATUSES
            while not (terminal and released(engine, run_id)):
                event = await next_event(pending)
                if event is None:
                    terminal = engine.describe_run(run_id).status in TERMINAL_STATUSES
                    continue
                if event.id is not None and event.id <= replayed:
                    continue  # sent from the journal already
                yield event_message(event)
                if event.kind == "state":
                    terminal = event.data["status"] in TERMINAL_STATUSES
            while not pending.empty():
                yield event_message(pending.get_nowait())
            yield state_message(engine.describe_run(run_id))
        finally:
            forwarder.cancel()


async def stream_slot(request: Request, principal: StationKey) -> AsyncIterator[None]:
    """One of the key's event streams, held until the response has been sent (FastAPI runs
    a dependency's exit after a streamed response; async, so counted on the event loop);
    429 when it holds its limit already."""
    slots: EventStreamSlots = request.app.state.event_streams
    with slots.held(principal):
        yield


@router.get(
    "/runs/{run_id}/events",
    response_class=EventSourceResponse,
    responses=problem_responses(401, 403, 404, 422, 429),
    dependencies=[Depends(stream_slot)],
)
async def run_events(
    engine: EngineDep,
    run_id: Annotated[int, Depends(known_run)],
    last_event_id: Annotated[
        int | None,
        Header(
            alias="Last-Event-ID",
            ge=0,
            le=ROW_ID_MAX,
            description="Resume: the journaled events after this id come first.",
        ),
    ] = None,
) -> AsyncIterator[ServerSentEvent]:
    """Server-Sent Events of one run: ``state`` first, then its events; ends when it ends."""
    async for message in run_stream(engine, run_id, last_event_id):
        yield message


@router.get(
    "/events",
    response_class=EventSourceResponse,
    responses=problem_responses(401, 403, 429),
    dependencies=[Depends(stream_slot)],
)
async def all_events(engine: EngineDep) -> AsyncIterator[ServerSentEvent]:
    """Server-Sent Events of the whole station; never ends (keep-alive comments between)."""
    async with engine.subscribe() as events:
        async for event in events:
            yield event_message(event)
