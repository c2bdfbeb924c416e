"""``turncal serve``'s logs: the access log and ``--log-level``, on standard error only."""

from __future__ import annotations

import json
import re
from pathlib import Path

import httpx

from tests.support.processes import bearer, demo_bench, serve
from turncal.service.sim.demo import SimulatorProcess

SERIALS = {1: "0000D001"}
ACCESS_LINE = re.compile(
    r'^\d{4}-\d\d-\d\d \d\d:\d\d:\d\d,\d{3} 127\.0\.0\.1:\d+ "GET (\S+) HTTP/1\.1" (\d{3})'
)


def served_logs(folder: Path, options: tuple[str, ...]) -> list[str]:
    """What ``turncal serve`` with ``options`` wrote on stderr for three requests."""
    station, db, keys = demo_bench(folder, SERIALS, 50.0)
    simulator = SimulatorProcess(station, folder / "truth.json")
    log = folder / "stderr.txt"
    try:
        with (
            log.open("w") as stderr,
            serve(station, db, simulator.where, options, stderr) as (
                process,
                ready,
            ),
        ):
            assert set(ready) == {"url", "station", "interrupted"}  # stdout's first line: JSON
            with httpx.Client(base_url=ready["url"], headers=bearer(keys["station"])) as client:
                assert client.get("/api/v1/health").status_code == 200
                assert client.get("/api/v1/runs", params={"limit": 2}).status_code == 200
                assert client.get("/api/v1/runs/999").status_code == 404
            process.terminate()
            process.wait(60)
    finally:
        simulator.stop()
    return log.read_text().splitlines()


def test_the_access_log_has_a_line_per_request_on_stderr(tmp_path: Path) -> None:
    lines = served_logs(tmp_path, ())
    requests = [found.groups() for found in map(ACCESS_LINE.match, lines) if found]
    assert requests == [
        ("/api/v1/health", "200"),
        ("/api/v1/runs?limit=2", "200"),
        ("/api/v1/runs/999", "404"),
    ], lines


def test_without_the_access_log_and_at_warning_nothing_routine_is_logged(tmp_path: Path) -> None:
    lines = served_logs(tmp_path, ("--no-access-log", "--log-level", "warning"))
    assert not any(ACCESS_LINE.match(line) for line in lines), lines
    assert not any(" INFO " in line for line in lines), lines


def test_at_info_the_service_says_it_started(tmp_path: Path) -> None:
    lines = served_logs(tmp_path, ("--no-access-log", "--log-level", "info"))
    assert any("INFO uvicorn.error: Application startup complete" in line for line in lines), lines


def test_an_unknown_level_is_refused_naming_the_choices(tmp_path: Path) -> None:
    from typer.testing import CliRunner

    from turncal.service.cli import app

    result = CliRunner().invoke(app, ["serve", "--sim", "--log-level", "loud"])
    assert result.exit_code == 2
    assert "loud" in result.output and "warning" in result.output


def test_json_logs_are_one_object_per_line(tmp_path: Path) -> None:
    lines = served_logs(tmp_path, ("--log-format", "json", "--log-level", "info"))
    entries = [json.loads(line) for line in lines]  # every line is JSON
    access = [
        (e["method"], e["path"], e["status"]) for e in entries if e["logger"] == "uvicorn.access"
    ]
    assert access == [
        ("GET", "/api/v1/health", 200),
        ("GET", "/api/v1/runs?limit=2", 200),
        ("GET", "/api/v1/runs/999", 404),
    ], lines
    started = [e for e in entries if e["message"] == "Application startup complete."]
    assert started and started[0]["level"] == "INFO" and started[0]["at"].endswith("+00:00")
