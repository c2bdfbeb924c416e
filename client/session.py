"""``TurncalClient``: the station service's REST API for line programs, over httpx.

Every method sends the key; refusals raise the ``errors`` classes; lists are
iterators that follow the ``Link: rel="next"`` pages to the end.
"""

from __future__ import annotations

import re
import uuid
from collections.abc import Iterator, Mapping
from types import TracebackType
from typing import Any
from urllib.parse import quote

import httpx

from turncal.client.errors import error_for
from turncal.client.events import follow_events
from turncal.client.results import Calibration, Event, Run, Unit, WriteReport

NEXT = re.compile(r'<([^>]+)>;\s*rel="next"')


class TurncalClient:
    """A session with one station service: ``TurncalClient(url, key)``, a context manager."""

    def __init__(
        self,
        base_url: str,
        key: str,
        timeout_s: float = 30.0,
        transport: httpx.BaseTransport | None = None,
    ) -> None:
        self._http = httpx.Client(
            base_url=base_url,
            headers={"Authorization": f"Bearer {key}"},
            timeout=timeout_s,
            transport=transport,
        )

    def __enter__(self) -> TurncalClient:
        return self

    def __exit__(
        self,
        kind: type[BaseException] | None,
        error: BaseException | None,
        trace: TracebackType | None,
    ) -> None:
        self.close()

    def close(self) -> None:
        self._http.close()

    # -- plumbing ----------------------------------------------------------------

    def _answer(self, response: httpx.Response) -> httpx.Response:
        if response.is_success:
            return response
        try:
            problem = response.json()
        except ValueError:
            problem = {"title": response.reason_phrase, "status": response.status_code}
        raise error_for(response.status_code, problem)

    def _get(self, path: str, params: Mapping[str, Any] | None = None) -> Any:
        return self._answer(self._http.get(path, params=_present(params))).json()

    def _pages(self, path: str, params: Mapping[str, Any]) -> Iterator[dict[str, Any]]:
        response = self._answer(self._http.get(path, params=_present(params)))
        while True:
            yield from response.json()
            found = NEXT.search(response.headers.get("link", ""))
            if found is None:
                return
            response = self._answer(self._http.get(found.group(1)))

    # -- runs ----------------------------------------------------------------------

    def start_run(
        self,
        serials: Mapping[int, str],
        lot: str,
        part: str,
        profiles: list[str],
        mode: str | None = None,
        idempotency_key: str | None = None,
        verify: bool = False,
    ) -> Run:
        """Start a run of the units ``serials`` (slot -> serial). A retry with the same
        ``idempotency_key`` (default: a new one) returns the same run. ``verify``: check
        the calibrations written into the units (K = I, b = 0; profile "verify") instead
        of calibrating them: each unit's check is its run's ``verification`` event."""
        body: dict[str, Any] = {
            "slots": [{"slot": slot, "serial": serial} for slot, serial in sorted(serials.items())],
            "lot": lot,
            "part": part,
            "profiles": profiles,
        }
        if mode is not None:
            body["mode"] = mode
        if verify:
            body["verify"] = True
        key = idempotency_key or str(uuid.uuid4())
        response = self._http.post("/api/v1/runs", json=body, headers={"Idempotency-Key": key})
        return Run.from_json(self._answer(response).json())

    def run(self, run_id: int) -> Run:
        return Run.from_json(self._get(f"/api/v1/runs/{run_id}"))

    def runs(self, page_size: int = 100, **filters: Any) -> Iterator[Run]:
        """Runs, newest first; filters: status, lot, part, serial, station, created_from,
        created_before (ISO-8601 with offset)."""
        for item in self._pages("/api/v1/runs", {"limit": page_size, **filters}):
            yield Run.from_json(item)

    def events(self, run_id: int) -> Iterator[Event]:
        """The run's events until it ends, through lost connections (``events.py``)."""
        return follow_events(self._http, run_id)

    def follow(self, run_id: int) -> Run:
        """Wait for the run to end, reading its events; its final state."""
        for _ in self.events(run_id):
            pass
        return self.run(run_id)

    def abort(self, run_id: int) -> Run:
        """Abort the run: the table is brought to a safe stop (a technician key)."""
        return Run.from_json(self._answer(self._http.post(f"/api/v1/runs/{run_id}/abort")).json())

    # -- units and calibrations ------------------------------------------------------

    def units(self, page_size: int = 100, **filters: Any) -> Iterator[Unit]:
        """Units by serial; filters: lot, part."""
        for item in self._pages("/api/v1/units", {"limit": page_size, **filters}):
            yield Unit.from_json(item)

    def calibration(self, serial: str, version: int | None = None) -> Calibration:
        """A calibration version of the unit (None: the active one)."""
        base = f"/api/v1/units/{_segment(serial)}/calibration"
        path = base if version is None else f"{base}s/{version}"
        return Calibration.from_json(self._get(path))

    def export(self, serial: str, version: int, export_format: str = "json") -> bytes:
        """A version exported (json, csv or c): the bytes ``turncal export`` writes."""
        path = f"/api/v1/units/{_segment(serial)}/calibrations/{version}/export"
        response = self._http.get(path, params={"format": export_format})
        return self._answer(response).content

    def write_compensation(self, serial: str, slot: int, version: int | None = None) -> WriteReport:
        """Write an approved version (None: the active one) into the unit in ``slot``, saved
        and read back (refused, as a TurncalError, when it is not approved, another unit is
        in the slot or the unit takes no user calibration)."""
        body: dict[str, Any] = {"slot": slot}
        if version is not None:
            body["version"] = version
        path = f"/api/v1/units/{_segment(serial)}/compensation"
        return WriteReport.from_json(self._answer(self._http.post(path, json=body)).json())


def _segment(text: str) -> str:
    """A path segment: a serial may hold any character, "/" included."""
    return quote(text, safe="")


def _present(params: Mapping[str, Any] | None) -> dict[str, Any] | None:
    return None if params is None else {k: v for k, v in params.items() if v is not None}
