"""A run's Server-Sent Events, read through every lost connection until the run ends."""

from __future__ import annotations

import json
import time
from collections.abc import Iterator

import httpx

from turncal.client.errors import error_for
from turncal.client.results import Event

RECONNECT_FIRST_S = 0.5
RECONNECT_MAX_S = 10.0
LOST = (httpx.TransportError,)  # a cut, refused or timed-out connection: try again


def parse_stream(lines: Iterator[str]) -> Iterator[Event]:
    """The events of an ``text/event-stream`` body, line by line (comments skipped)."""
    fields: dict[str, list[str]] = {}
    for line in lines:
        if not line:
            if "data" in fields:
                name = fields.get("event", ["message"])[-1]
                ids = fields.get("id")
                data = json.loads("\n".join(fields["data"]))
                yield Event(name, data, int(ids[-1]) if ids else None)
            fields = {}
        elif not line.startswith(":"):
            name, _, value = line.partition(":")
            fields.setdefault(name, []).append(value.removeprefix(" "))


def follow_events(
    client: httpx.Client, run_id: int, give_up_after_s: float = 300.0
) -> Iterator[Event]:
    """Every event of run ``run_id`` until its stream ends (the run is over).

    A lost connection is opened again after 0.5, 1, 2, ... s (at most 10 s
    apart), with ``Last-Event-ID``: the journaled events missed meanwhile come
    first, none twice. Each new stream starts with a ``state`` event. Raises the
    last transport error after ``give_up_after_s`` without a connection.
    """
    last_id: int | None = None
    wait_s, lost_since = RECONNECT_FIRST_S, None
    while True:
        headers = {} if last_id is None else {"Last-Event-ID": str(last_id)}
        try:
            with client.stream("GET", f"/api/v1/runs/{run_id}/events", headers=headers) as answer:
                if answer.status_code != 200:
                    answer.read()
                    raise error_for(answer.status_code, answer.json())
                wait_s, lost_since = RECONNECT_FIRST_S, None
                for event in parse_stream(answer.iter_lines()):
                    if event.id is not None:
                        last_id = event.id
                    yield event
            return  # the service ended the stream: the run is over
        except LOST:
            now = time.monotonic()
            lost_since = lost_since or now
            if now - lost_since > give_up_after_s:
                raise
            time.sleep(wait_s)
            wait_s = min(wait_s * 2.0, RECONNECT_MAX_S)
