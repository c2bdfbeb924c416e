"""Runs over HTTP on the simulated bench: start to export, pause/resume, abort, 409, idempotency."""

from __future__ import annotations

import csv
import dataclasses
import io
import json
import select
import signal
import subprocess
import sys
from pathlib import Path
from typing import Any

import httpx
import pytest

from tests.support.service import (
    LiveService,
    Message,
    assert_problem,
    follow,
    run_events,
    run_to_end,
    start_body,
)
from turncal.client.events import parse_stream
from turncal.service.calibration.records import WindowRecord
from turncal.service.serve import SIM_SERIALS

pytestmark = pytest.mark.system  # whole calibrations, processes or the browser
TRIADS = ("accel", "gyro")
AXES = "xyz"


def statuses(messages: list[Message]) -> list[str]:
    """The run's states in the order the stream told them, repeats dropped."""
    seen: list[str] = []
    for message in messages:
        if message.name == "state" and (not seen or seen[-1] != message.data["status"]):
            seen.append(message.data["status"])
    return seen


def messages_named(messages: list[Message], name: str) -> list[Message]:
    return [message for message in messages if message.name == name]


def in_order(wanted: list[str], seen: list[str]) -> bool:
    remaining = iter(seen)
    return all(status in remaining for status in wanted)


def start(client: httpx.Client, body: dict[str, Any], **headers: str) -> httpx.Response:
    return client.post("/api/v1/runs", json=body, headers=headers)


def abort_to_end(live: LiveService, run_id: int) -> dict[str, Any]:
    """Abort the run as a technician and follow it to its end; its final view."""
    with live.client("technician") as technician:
        aborted = technician.post(f"/api/v1/runs/{run_id}/abort")
        assert aborted.status_code == 200, aborted.text
        assert aborted.json()["status"] in ("aborting", "aborted")
        return follow(technician, run_id)[-1].data


def test_a_completed_run_as_the_station_sees_it(
    live: LiveService, completed_run: dict[str, Any]
) -> None:
    run_id = completed_run["id"]
    with live.client("station") as client:
        view = client.get(f"/api/v1/runs/{run_id}").json()
        windows = client.get(f"/api/v1/runs/{run_id}/windows").json()
        listed = client.get("/api/v1/runs", params={"lot": "L-COMPLETED"}).json()
    assert (view["status"], view["created_by"], view["lot"]) == (
        "completed",
        "test-station",
        "L-COMPLETED",
    )
    assert [p["name"] for p in view["profiles"]] == ["accel-24", "gyro-quick"]
    assert view["progress"]["fraction"] == 1.0 and view["ended_at"] is not None
    assert [r["id"] for r in listed] == [run_id]
    for slot in view["slots"]:
        assert (slot["status"], slot["serial"]) == ("completed", SIM_SERIALS[slot["slot"]])
        assert slot["windows"] == sum(1 for w in windows if w["slot"] == slot["slot"])
        assert slot["calibration"]["passed"] is True and slot["calibration"]["failures"] == []
    stored = live.store.windows(run_id)
    assert [w["id"] for w in windows] == [w.id for w in stored]
    moments = {"rate_moments", "force_moments"}
    served = {field.name for field in dataclasses.fields(WindowRecord)} - moments
    assert set(windows[0]) == served


def test_the_calibration_exports_as_json_csv_and_c(
    live: LiveService, completed_run: dict[str, Any]
) -> None:
    slot = completed_run["slots"][0]
    serial, version = slot["serial"], slot["calibration"]["version"]
    record = live.store.calibration(serial, version)
    path = f"/api/v1/units/{serial}/calibrations/{version}/export"
    with live.client("station") as client:
        as_json = client.get(path)
        as_csv = client.get(path, params={"format": "csv"})
        as_c = client.get(path, params={"format": "c"})
    exported = as_json.json()
    assert (exported["serial"], exported["version"], exported["run_id"]) == (
        serial,
        version,
        record.run_id,
    )
    for triad in TRIADS:
        bias = [record.params[f"{triad}.b.{axis}"].estimate for axis in AXES]
        K = [[record.params[f"{triad}.K.{r}{c}"].estimate for c in AXES] for r in AXES]
        assert (exported[triad]["b"], exported[triad]["K"]) == (bias, K)
    assert exported["verdict"]["passed"] is record.passed
    assert as_csv.headers["content-type"].startswith("text/csv")
    assert (
        as_csv.headers["content-disposition"] == f'attachment; filename="{serial}-v{version}.csv"'
    )
    rows = {row["parameter"]: row for row in csv.DictReader(io.StringIO(as_csv.text))}
    assert list(rows) == list(record.params)
    for name, value in record.params.items():
        assert (float(rows[name]["estimate"]), float(rows[name]["sigma"])) == (
            value.estimate,
            value.sigma,
        )
    assert as_c.headers["content-type"].startswith("text/x-c")
    assert as_c.headers["content-disposition"] == f'attachment; filename="{serial}-v{version}.h"'
    assert "TURNCAL_ACCEL_K_INV[3][3]" in as_c.text and f"{version}" in as_c.text


def test_pause_then_resume_goes_through_paused_and_completes(live: LiveService) -> None:
    with live.client("station") as station, live.client("technician") as technician:
        started = start(station, start_body(lot="L-PAUSE"))
        assert started.status_code == 201, started.text
        run_id = started.json()["id"]
        messages: list[Message] = []
        with run_events(station, run_id) as stream:
            for message in stream:
                messages.append(message)
                if message.name == "window" and len(messages_named(messages, "window")) == 1:
                    paused = technician.post(f"/api/v1/runs/{run_id}/pause")
                    assert paused.status_code == 200 and paused.json()["status"] == "pausing"
                    assert_problem(technician.post(f"/api/v1/runs/{run_id}/pause"), 409)
                if message.name == "state" and message.data["status"] == "paused":
                    assert station.get(f"/api/v1/runs/{run_id}").json()["status"] == "paused"
                    resumed = technician.post(f"/api/v1/runs/{run_id}/resume")
                    assert resumed.status_code == 200, resumed.text
    seen = statuses(messages)
    assert in_order(["running", "pausing", "paused", "running", "completed"], seen), messages[-1]
    assert messages[0].name == "state" and "slots" in messages[0].data
    assert messages[-1].name == "state" and messages[-1].data["status"] == "completed"
    windows = messages_named(messages, "window")
    assert windows and all(m.data["run_id"] == run_id and m.id is not None for m in windows)
    assert len(windows) == len(live.store.windows(run_id))
    with live.client("technician") as technician:
        assert_problem(technician.post(f"/api/v1/runs/{run_id}/pause"), 409)


def test_a_busy_table_refuses_a_second_start_and_abort_stops_it(live: LiveService) -> None:
    with live.client("station") as station:
        first = start(station, start_body(lot="L-BUSY"))
        assert first.status_code == 201, first.text
        run_id = first.json()["id"]
        second = start(station, start_body({1: SIM_SERIALS[1]}, lot="L-BUSY-2"))
    with live.client("technician") as technician:
        jog = technician.post("/api/v1/turntable/jog", json={"axis": "outer", "delta_deg": 5})
    assert assert_problem(second, 409)["run_id"] == run_id
    assert assert_problem(jog, 409)["run_id"] == run_id
    final = abort_to_end(live, run_id)
    assert final["status"] == "aborted"
    with live.client("station") as station:
        table = station.get("/api/v1/turntable").json()
    assert table["rate_deg_s"] == [0.0, 0.0, 0.0]
    assert table["interlock_closed"] is False


def test_an_idempotent_retry_returns_the_same_run(live: LiveService) -> None:
    body = start_body(lot="L-IDEMPOTENT")
    with live.client("station") as station:
        first = start(station, body, **{"Idempotency-Key": "line-7-batch-42"})
        retry = start(station, body, **{"Idempotency-Key": "line-7-batch-42"})
        other = start(station, body | {"lot": "L-OTHER"}, **{"Idempotency-Key": "line-7-batch-42"})
    assert first.status_code == 201, first.text
    assert first.headers["location"] == f"/api/v1/runs/{first.json()['id']}"
    assert retry.status_code == 200 and retry.json()["id"] == first.json()["id"]
    problem = assert_problem(other, 422)
    assert (problem["field"], problem["value"]) == ("Idempotency-Key", "line-7-batch-42")
    assert abort_to_end(live, first.json()["id"])["status"] == "aborted"
    with live.client("admin") as admin:
        audit = admin.get("/api/v1/audit", params={"limit": 10}).json()
    starts = [e for e in audit if e["path"] == "/api/v1/runs" and e["status"] in (200, 201)]
    assert starts[0]["detail"] == {"run_id": first.json()["id"]}


def test_a_unit_reporting_another_serial_fails_its_slot(live: LiveService) -> None:
    wrong = "0BADC0DE"
    with live.client("station") as station:
        final = run_to_end(station, start_body({1: SIM_SERIALS[1], 2: wrong}, lot="L-WRONG"))
    by_slot = {slot["slot"]: slot for slot in final["slots"]}
    assert by_slot[2]["status"] == "failed"
    assert wrong in by_slot[2]["reason"] and SIM_SERIALS[2] in by_slot[2]["reason"]
    assert by_slot[1]["status"] == "completed"


def test_refused_starts_name_the_field_and_value(live: LiveService) -> None:
    with live.client("station") as station:
        before = len(station.get("/api/v1/runs").json())
        bad_serial = start(station, start_body({1: "not a serial"}))
        unknown_slot = start(station, start_body({9: SIM_SERIALS[1]}))
        unknown_profile = start(station, start_body() | {"profiles": ["no-such-plan"]})
        unknown_part = start(station, start_body() | {"part": "NO-SUCH-PART"})
        extra_field = start(station, start_body() | {"speed": 1000})
        after = len(station.get("/api/v1/runs").json())
    first_error = assert_problem(bad_serial, 422)["errors"][0]
    assert (first_error["field"], first_error["value"]) == ("body.slots.0.serial", "not a serial")
    assert assert_problem(unknown_slot, 422)["value"] == 9
    assert assert_problem(unknown_profile, 422)["value"] == "no-such-plan"
    assert assert_problem(unknown_part, 422)["value"] == "NO-SUCH-PART"
    assert assert_problem(extra_field, 422)["errors"][0]["field"] == "body.speed"
    assert before == after


def test_unknown_runs_are_404(live: LiveService) -> None:
    with live.client("technician") as client:
        for path in (
            "/api/v1/runs/999999",
            "/api/v1/runs/999999/windows",
            "/api/v1/runs/999999/events",
        ):
            assert assert_problem(client.get(path), 404)["run_id"] == 999999
        assert_problem(client.post("/api/v1/runs/999999/abort"), 404)


def test_the_station_stream_carries_table_events(live: LiveService) -> None:
    with live.client("station") as station, station.stream("GET", "/api/v1/events") as response:
        assert response.status_code == 200
        lines = response.iter_lines()
        first_table = next(m for m in parse_stream(lines) if m.name == "table")
    assert len(first_table.data["position_deg"]) == 3 and first_table.data["run_id"] is None


def test_metrics_count_requests_by_route_template(
    live: LiveService, completed_run: dict[str, Any]
) -> None:
    with live.client("station") as station:
        station.get(f"/api/v1/runs/{completed_run['id']}")
        text = station.get("/metrics").text
    assert (
        'turncal_http_requests_total{method="GET",route="/api/v1/runs/{run_id}",status="200"}'
        in text
    )
    assert (
        'turncal_http_request_duration_seconds_count{method="GET",route="/api/v1/runs/{run_id}"}'
        in text
    )
    assert "turncal_runs_started_total" in text


def test_turncal_serve_serves_the_simulated_bench_until_sigterm(tmp_path: Path) -> None:
    command = [
        sys.executable,
        "-m",
        "turncal.service.cli",
        "serve",
        "--sim",
        "--port",
        "0",
        "--speed",
        "200",
    ]
    process = subprocess.Popen(
        [*command, "--db", str(tmp_path / "serve.sqlite")], stdout=subprocess.PIPE, text=True
    )
    assert process.stdout is not None
    try:
        ready, _, _ = select.select([process.stdout], [], [], 60.0)  # bound, not a measurement
        line = json.loads(process.stdout.readline() if ready else "{}")
        assert (line.get("station"), line.get("interrupted")) == ("sim-demo", [])
        assert line["url"].startswith("http://127.0.0.1:")
        health = httpx.get(f"{line['url']}/api/v1/health").json()
    finally:
        process.terminate()
        returncode = process.wait(60)
    assert health["status"] == "ok" and set(health["imus"]) == {"1", "2"}
    assert returncode == 128 + signal.SIGTERM  # left through SystemExit: clean-up ran
