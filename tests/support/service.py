"""The station service on a thread (uvicorn on 127.0.0.1, a free port), and its clients' helpers."""

from __future__ import annotations

import asyncio
import threading
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import httpx

from turncal.client.events import parse_stream
from turncal.client.results import Event
from turncal.service.api.app import create_app
from turncal.service.api.problems import PROBLEM_MEDIA_TYPE
from turncal.service.plans.station_file import StationConfig
from turncal.service.serve import SIM_SERIALS, Service, build_engine
from turncal.service.store import Store
from turncal.service.store.keys import ROLES, issue_key

SPEED = 200.0  # simulated bench speed-up: fast, and light enough for the drivers' event loop
PROFILES = ["accel-24", "gyro-quick"]  # the shortest plan that calibrates both triads
PART = "SIM-IMU"
STREAM_TIMEOUT_S = 120.0  # a stream silent this long has hung: fail instead of waiting on


@dataclass
class LiveService:
    """A running service: its url, its store (shared with the engine), a key per role."""

    url: str
    store: Store
    keys: dict[str, str]

    def client(self, role: str | None = None, key: str | None = None) -> httpx.Client:
        """A client sending the key of ``role`` (or ``key``; neither: no key)."""
        key = key or (self.keys[role] if role else None)
        headers = {"Authorization": f"Bearer {key}"} if key else {}
        return httpx.Client(base_url=self.url, headers=headers, timeout=STREAM_TIMEOUT_S)


@contextmanager
def running_service(station: StationConfig, folder: Path) -> Iterator[LiveService]:
    """The service for ``station`` on a thread with its own event loop, until the block ends."""
    store = Store.open(folder / "turncal.sqlite")
    service = Service(create_app(build_engine(station, store, folder / "raw")), "127.0.0.1", 0)
    ready = threading.Event()
    failures: list[BaseException] = []

    def serve() -> None:
        try:
            asyncio.run(service.run(lambda _line: ready.set()))
        except BaseException as error:  # reported by the fixture; uvicorn exits on start failure
            failures.append(error)
        finally:
            ready.set()

    thread = threading.Thread(target=serve, name="station-service")
    thread.start()
    ready.wait()
    try:
        if failures or not service.url:
            raise RuntimeError(f"the service did not start: {failures!r}")
        keys = {role: issue_key(store, role, f"test-{role}")[1] for role in ROLES}
        yield LiveService(service.url, store, keys)
    finally:
        service.stop()
        thread.join()
        store.close()
    if failures:
        raise failures[0]


def start_body(serials: dict[int, str] | None = None, lot: str = "L-API") -> dict[str, Any]:
    """A start request for the simulated units (or the given serials per slot)."""
    chosen = SIM_SERIALS if serials is None else serials
    return {
        "slots": [{"slot": slot, "serial": serial} for slot, serial in sorted(chosen.items())],
        "lot": lot,
        "part": PART,
        "profiles": PROFILES,
    }


Message = Event
"""One Server-Sent Event, as the client parses it (``turncal.client.events``)."""


@contextmanager
def run_events(client: httpx.Client, run_id: int) -> Iterator[Iterator[Message]]:
    """The run's stream, open for the block."""
    with client.stream("GET", f"/api/v1/runs/{run_id}/events") as response:
        assert response.status_code == 200, response.read()
        assert response.headers["content-type"].startswith("text/event-stream")
        yield parse_stream(response.iter_lines())


def follow(client: httpx.Client, run_id: int) -> list[Message]:
    """Every message of a run's stream, to its end (the run's terminal state)."""
    with run_events(client, run_id) as messages:
        return list(messages)


def run_to_end(client: httpx.Client, body: dict[str, Any]) -> dict[str, Any]:
    """Start a run and follow it to its end; its final view."""
    started = client.post("/api/v1/runs", json=body)
    assert started.status_code == 201, started.text
    last = follow(client, started.json()["id"])[-1]
    assert last.name == "state"
    return last.data


def assert_problem(response: httpx.Response, status: int) -> dict[str, object]:
    assert response.status_code == status, response.text
    assert response.headers["content-type"] == PROBLEM_MEDIA_TYPE
    problem: dict[str, object] = response.json()
    assert problem["status"] == status
    assert {"type", "title", "detail", "instance"} <= set(problem)
    return problem
