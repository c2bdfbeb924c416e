"""Lists a page at a time: cursors, ``Link: rel="next"``, filters; operation ids.

The service here has a store of its own, filled directly with hundreds of
units, runs, windows and audit entries, so that every list has many pages.
Each list, paged to its end, must give exactly what one store query gives.
"""

from __future__ import annotations

import re
from collections.abc import Iterator
from datetime import datetime
from typing import Any

import httpx
import pytest
from sqlalchemy import event

from tests.support.service import SPEED, LiveService, assert_problem, running_service
from tests.support.store import PROFILES, window
from turncal.service.serve import simulated_bench
from turncal.service.store import Store
from turncal.service.store.runs import RunRecord, SlotRequest

UNITS = 230
RUNS = 230
WINDOW_STEPS = 40  # two slots each: 80 windows in the paged run
NEXT = re.compile(r'<([^>]+)>; rel="next"')
ELSEWHERE = "another-station"


@pytest.fixture(scope="module")
def filled(tmp_path_factory: pytest.TempPathFactory) -> Iterator[LiveService]:
    """A service whose store holds many units in three lots, runs, windows and audit entries."""
    folder = tmp_path_factory.mktemp("paging")
    with simulated_bench(SPEED) as station, running_service(station, folder) as service:
        fill(service.store, station.name)
        yield service


def fill(store: Store, station: str) -> None:
    for number in range(UNITS):
        part = "PART-A" if number % 2 else "PART-B"
        store.add_unit(f"P{number:04d}", part, f"L-PAGE-{number % 3}")
    for number in range(RUNS):
        unit = store.unit(f"P{number % UNITS:04d}")
        assert unit is not None
        slot = SlotRequest(1, unit["serial"], unit["lot"], unit["part"])
        run_id = store.create_run(station, PROFILES, "ab12", {}, [slot])
        store.set_run_status(run_id, "running")
        store.set_run_status(run_id, "failed" if number % 5 == 0 else "completed")
    paged_run = store.create_run(
        station,
        PROFILES,
        "ab12",
        {},
        [SlotRequest(1, "P0000", "L-PAGE-0", "PART-B"), SlotRequest(2, "P0001", "L-PAGE-1")],
    )
    for sequence in range(WINDOW_STEPS):
        kind = "rate" if sequence % 4 == 3 else "static"
        store.add_windows([window(paged_run, slot, sequence, kind=kind) for slot in (1, 2)])
    store.set_run_status(paged_run, "running")
    store.set_run_status(paged_run, "completed")
    for number in range(150):
        store.add_audit(f"actor-{number % 3}", None, "admin", "POST", "/api/v1/keys", 201)


def every_page(client: httpx.Client, path: str, **params: Any) -> list[list[dict[str, Any]]]:
    """Each page of a list, following its next links to the end."""
    pages: list[list[dict[str, Any]]] = []
    response = client.get(path, params=params)
    while True:
        assert response.status_code == 200, response.text
        pages.append(response.json())
        found = NEXT.search(response.headers.get("link", ""))
        if found is None:
            return pages
        assert len(pages) < 1000, "the next links never end"
        response = client.get(found.group(1))


def assert_pages(pages: list[list[dict[str, Any]]], limit: int, key: str) -> list[Any]:
    """Full pages but the last, none empty but a lone first; the keys in page order."""
    assert all(len(page) == limit for page in pages[:-1]), [len(page) for page in pages]
    assert 0 < len(pages[-1]) <= limit or len(pages) == 1
    return [item[key] for page in pages for item in page]


def own_runs(store: Store) -> list[RunRecord]:
    """The runs of the service's own station (the runs listed without a station filter)."""
    return [run for run in store.runs() if run.station != ELSEWHERE]


def paged_run_id(store: Store) -> int:
    return max(run.id for run in store.runs() if len(run.slots) == 2)


def test_runs_page_newest_first_to_what_one_query_gives(filled: LiveService) -> None:
    with filled.client("station") as client:
        pages = every_page(client, "/api/v1/runs", limit=37)
    ids = assert_pages(pages, 37, "id")
    assert ids == sorted((run.id for run in own_runs(filled.store)), reverse=True)
    assert len(pages) == -(-(RUNS + 1) // 37)


def test_units_lots_windows_and_audit_page_to_what_one_query_gives(filled: LiveService) -> None:
    store = filled.store
    run_id = paged_run_id(store)
    with filled.client("admin") as client:
        serials = assert_pages(every_page(client, "/api/v1/units", limit=50), 50, "serial")
        lots = assert_pages(every_page(client, "/api/v1/lots", limit=2), 2, "lot")
        lot_units = every_page(client, "/api/v1/lots/L-PAGE-1/units", limit=20)
        windows = every_page(client, f"/api/v1/runs/{run_id}/windows", limit=33)
        audit = assert_pages(every_page(client, "/api/v1/audit", limit=40), 40, "id")
    assert serials == [unit["serial"] for unit in store.units()]
    assert lots == sorted({unit["lot"] for unit in store.units()})
    assert assert_pages(lot_units, 20, "serial") == [
        unit["serial"] for unit in store.units("L-PAGE-1")
    ]
    order = [(item["sequence"], item["slot"]) for page in windows for item in page]
    assert order == [(w.sequence, w.slot) for w in store.windows(run_id)]
    assert assert_pages(windows, 33, "id") == [w.id for w in store.windows(run_id)]
    assert audit == [entry["id"] for entry in store.audit(limit=100_000)]


def test_filters_keep_what_they_name(filled: LiveService) -> None:
    store = filled.store
    run_id = paged_run_id(store)
    every_run = own_runs(store)
    middle = every_run[len(every_run) // 2].created_at
    with filled.client("admin") as client:

        def ids(path: str, key: str = "id", **params: Any) -> list[Any]:
            pages = every_page(client, path, limit=45, **params)
            return [item[key] for page in pages for item in page]

        failed = ids("/api/v1/runs", status="failed")
        of_lot = ids("/api/v1/runs", lot="L-PAGE-2")
        of_part = ids("/api/v1/runs", part="PART-A")
        of_serial = ids("/api/v1/runs", serial="P0007")
        since = ids("/api/v1/runs", created_from=middle)
        until = ids("/api/v1/runs", created_before=middle)
        elsewhere = ids("/api/v1/runs", station="no-such-station")
        units = ids("/api/v1/units", "serial", lot="L-PAGE-0", part="PART-A")
        lots = ids("/api/v1/lots", "lot", part="PART-A")
        rates = ids(f"/api/v1/runs/{run_id}/windows", kind="rate", slot=2)
        actor = ids("/api/v1/audit", actor="actor-1")
    newest_first = list(reversed(every_run))
    assert failed == [run.id for run in newest_first if run.status == "failed"]
    assert len(failed) == RUNS // 5
    assert of_lot == [run.id for run in newest_first if run.slots[0].lot == "L-PAGE-2"]
    assert of_part == [run.id for run in newest_first if any(s.part == "PART-A" for s in run.slots)]
    assert of_serial == [run.id for run in newest_first if run.slots[0].serial == "P0007"]
    assert since + until == [run.id for run in newest_first]
    assert {run.created_at >= middle for run in every_run if run.id in since} == {True}
    assert elsewhere == []
    assert units == [unit["serial"] for unit in store.units("L-PAGE-0") if unit["part"] == "PART-A"]
    assert lots == ["L-PAGE-0", "L-PAGE-1", "L-PAGE-2"]
    assert rates == [w.id for w in store.windows(run_id, 2) if w.kind == "rate"]
    assert len(actor) == 50


def test_a_page_is_not_shifted_by_a_run_added_in_front(filled: LiveService) -> None:
    store = filled.store
    with filled.client("station") as client:
        first = client.get("/api/v1/runs", params={"limit": 10})
        newer = store.create_run(
            ELSEWHERE, PROFILES, "ab12", {}, [SlotRequest(1, "P0003", "L-PAGE-0")]
        )
        found = NEXT.search(first.headers["link"])
        assert found is not None
        second = client.get(found.group(1)).json()
        elsewhere = client.get("/api/v1/runs", params={"station": ELSEWHERE}).json()
    seen = [run["id"] for run in first.json()] + [run["id"] for run in second]
    assert seen == sorted({*seen}, reverse=True)
    assert seen[10] == seen[9] - 1  # no run skipped, none repeated
    assert [run["id"] for run in elsewhere] == [newer]


@pytest.mark.parametrize(
    ("path", "cursor"),
    [
        ("/api/v1/runs", "not a cursor!"),
        ("/api/v1/runs", "IlAwMDAxIg"),  # a serial's cursor ("P0001") where an id is wanted
        ("/api/v1/units", "MTI"),  # an id's cursor where a serial is wanted
        ("/api/v1/audit", "W3RydWVd"),  # [true]
        ("/api/v1/lots", "e30"),  # {}
    ],
)
def test_a_cursor_not_of_the_list_is_refused_naming_it(
    filled: LiveService, path: str, cursor: str
) -> None:
    with filled.client("admin") as client:
        problem = assert_problem(client.get(path, params={"cursor": cursor}), 422)
    assert problem["errors"] == [
        {"field": "query.cursor", "message": "not a cursor of this list", "value": cursor}
    ]


def test_a_window_cursor_needs_a_pair(filled: LiveService) -> None:
    run_id = paged_run_id(filled.store)
    with filled.client("station") as client:
        response = client.get(f"/api/v1/runs/{run_id}/windows", params={"cursor": "WzFd"})  # [1]
    assert_problem(response, 422)


def test_a_time_without_its_offset_is_refused(filled: LiveService) -> None:
    with filled.client("station") as client:
        problem = assert_problem(
            client.get("/api/v1/runs", params={"created_from": "2026-01-01T00:00:00"}), 422
        )
    assert "query.created_from" in str(problem["detail"])


def test_runs_are_listed_in_queries_whatever_their_number(filled: LiveService) -> None:
    """A page of runs takes the same few queries for 10 runs as for 200: the key's, two of
    runs and their slots, two of window counts, one of calibrations."""
    statements: list[str] = []

    def count(*args: Any) -> None:
        if str(args[2]).startswith("SELECT"):
            statements.append(str(args[2]))

    engine = filled.store._engine
    with filled.client("station") as client:
        event.listen(engine, "before_cursor_execute", count)
        try:
            client.get("/api/v1/runs", params={"limit": 10}).raise_for_status()
            few = len(statements)
            statements.clear()
            client.get("/api/v1/runs", params={"limit": 200}).raise_for_status()
            many = len(statements)
        finally:
            event.remove(engine, "before_cursor_execute", count)
    assert many == few
    assert many <= 6, statements


def test_operation_ids_are_the_route_names_and_every_operation_is_tagged(
    filled: LiveService,
) -> None:
    with filled.client() as client:
        schema = client.get("/openapi.json").json()
    operations = [op for item in schema["paths"].values() for op in item.values()]
    ids = [op["operationId"] for op in operations]
    assert len(ids) == len(set(ids))
    assert all(re.fullmatch(r"[a-z]+(_[a-z]+)*", op_id) for op_id in ids), ids
    assert {"start_run", "list_runs", "list_units", "export_calibration"} <= set(ids)
    assert all(op.get("tags") for op in operations)


def test_times_in_a_filter_may_have_any_offset(filled: LiveService) -> None:
    every_run = own_runs(filled.store)
    middle = datetime.fromisoformat(every_run[len(every_run) // 2].created_at)
    shifted = middle.astimezone(datetime.fromisoformat("2026-01-01T00:00:00+05:30").tzinfo)
    with filled.client("station") as client:
        utc = client.get("/api/v1/runs", params={"created_from": middle.isoformat()}).json()
        local = client.get("/api/v1/runs", params={"created_from": shifted.isoformat()}).json()
    assert [run["id"] for run in utc] == [run["id"] for run in local]
