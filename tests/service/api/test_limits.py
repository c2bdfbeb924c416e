"""Bad input is cheap to refuse: the key before the body, bounded bodies, headers and streams.

A service of its own, with small limits in its station file's ``[service]``
section, over raw sockets where a client library would not misbehave enough:
bodies declared at 300 MB, bodies that never end, bodies that stall, headers
of 100 kB, with and without keys, while a run is going on. Its resident memory
stays within 50 MB of its level before, and the run completes within 4 sigma.
"""

from __future__ import annotations

import contextlib
import resource
import socket
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from urllib.parse import urlsplit

import numpy as np
import pytest

from tests.support.service import (
    LiveService,
    assert_problem,
    running_service,
    start_body,
)
from turncal.service.plans.station_file import load_station
from turncal.service.serve import SIM_SERIALS
from turncal.service.sim.demo import SimulatorProcess, demo_station
from turncal.service.station.connections import apply_overrides
from turncal.service.station.simulated_bench import file_truths
from turncal.service.store.runs import SlotRequest

pytestmark = pytest.mark.system  # whole calibrations, processes or the browser

SPEED = 100.0
MAX_BODY = 65_536
LIMITS = f"""
[service]
max_body_bytes = {MAX_BODY}
body_timeout_s = 1.0
max_event_streams = 2
max_header_bytes = 8192
"""
HUGE = 300_000_000  # bytes declared, never sent


def resident_mb() -> float:
    """This process's resident memory now (MB); the service runs on one of its threads."""
    with open("/proc/self/statm") as statm:
        return int(statm.read().split()[1]) * resource.getpagesize() / 1e6


@contextmanager
def guarded_service(folder: Path) -> Iterator[tuple[LiveService, SimulatorProcess]]:
    """``turncal sim`` and the service with the small limits, for the block."""
    requests = [SlotRequest(slot, serial) for slot, serial in SIM_SERIALS.items()]
    station_file = folder / "station.toml"
    station_file.write_text(demo_station(SPEED, requests) + LIMITS, encoding="utf-8")
    simulator = SimulatorProcess(station_file, folder / "truth.json")
    try:
        where = simulator.where
        imus = [f"{slot}={target}" for slot, target in where["imu"].items()]
        station = apply_overrides(load_station(station_file), where["turntable"], imus)
        with running_service(station, folder) as live:
            yield live, simulator
    finally:
        if simulator.process.poll() is None:
            simulator.stop()


@pytest.fixture(scope="module")
def guarded(tmp_path_factory: pytest.TempPathFactory) -> Iterator[LiveService]:
    with guarded_service(tmp_path_factory.mktemp("limits")) as (live, _):
        yield live


def raw_request(url: str, head: str, body: bytes = b"", wait_s: float = 5.0) -> tuple[int, float]:
    """Send ``head`` (and ``body``) on a new connection; the answer's status and how long it
    took (s) from the end of the head. The connection closes after the answer."""
    parts = urlsplit(url)
    with socket.create_connection((parts.hostname, parts.port), timeout=wait_s) as connection:
        connection.sendall(head.encode("latin-1"))
        started = time.monotonic()
        if body:  # the server may answer and close while the body is going out
            with contextlib.suppress(OSError):
                connection.sendall(body)
        answer = b""
        while b"\r\n" not in answer:
            chunk = connection.recv(4096)
            if not chunk:
                break
            answer += chunk
    status = int(answer.split(b" ", 2)[1]) if answer else 0
    return status, time.monotonic() - started


def head(path: str, key: str | None, **headers: str) -> str:
    lines = [f"POST {path} HTTP/1.1", "Host: 127.0.0.1", "Content-Type: application/json"]
    if key:
        lines.append(f"Authorization: Bearer {key}")
    lines += [f"{name.replace('_', '-')}: {value}" for name, value in headers.items()]
    return "\r\n".join(lines) + "\r\n\r\n"


def test_no_key_is_refused_before_the_body(guarded: LiveService) -> None:
    """A declared 300 MB body without a key: 401 at once, nothing of the body read."""
    url = guarded.url
    status, took = raw_request(url, head("/api/v1/runs", None, Content_Length=str(HUGE)))
    assert status == 401 and took < 2.0, (status, took)
    status, _ = raw_request(url, head("/api/v1/runs", "tc_00000000_bad", Content_Length="10"))
    assert status == 401


def test_bodies_beyond_the_limit_are_refused_while_they_stream(guarded: LiveService) -> None:
    key = guarded.keys["station"]
    url = guarded.url
    status, took = raw_request(url, head("/api/v1/runs", key, Content_Length=str(HUGE)))
    assert status == 413 and took < 2.0, (status, took)
    chunk = b"%x\r\n%s\r\n" % (32_768, b" " * 32_768)
    endless = head("/api/v1/runs", key, Transfer_Encoding="chunked")
    status, _ = raw_request(url, endless, chunk * 64)  # 2 MB, no final chunk
    assert status == 413
    status, _ = raw_request(url, head("/api/v1/runs", key, Content_Length="many"))
    assert status == 400


def test_a_stalled_body_times_out(guarded: LiveService) -> None:
    key = guarded.keys["station"]
    status, took = raw_request(
        guarded.url, head("/api/v1/runs", key, Content_Length="100"), b'{"slots"'
    )
    assert status == 408 and 0.9 < took < 5.0, (status, took)


def test_oversized_headers_are_refused(guarded: LiveService) -> None:
    """Whole (431 from the limits) or trickling in beyond the limit (400 from the server)."""
    status, _ = raw_request(guarded.url, head("/api/v1/runs", None, X_Padding="x" * 100_000))
    assert status == 431
    parts = urlsplit(guarded.url)
    with socket.create_connection((parts.hostname, parts.port), timeout=5.0) as connection:
        connection.sendall(b"GET /api/v1/health HTTP/1.1\r\nHost: 127.0.0.1\r\n")
        answer = b""
        with contextlib.suppress(OSError):
            for _ in range(100):  # a header that never ends, 1 kB at a time
                connection.sendall(b"X-Padding: " + b"x" * 1000 + b"\r\n")
                time.sleep(0.002)
        with contextlib.suppress(OSError):
            answer = connection.recv(4096)
    assert answer.startswith(b"HTTP/1.1 400"), answer[:80]


def test_each_key_holds_a_bounded_number_of_event_streams(guarded: LiveService) -> None:
    with (
        guarded.client("station") as first,
        guarded.client("station") as second,
        first.stream("GET", "/api/v1/events") as one,
        second.stream("GET", "/api/v1/events") as two,
    ):
        assert one.status_code == two.status_code == 200
        with guarded.client("station") as third:
            assert_problem(third.get("/api/v1/events"), 429)
        with (
            guarded.client("technician") as other_key,
            other_key.stream("GET", "/api/v1/events") as own,
        ):
            assert own.status_code == 200
    deadline = time.monotonic() + 10.0  # the closed streams end on the server's side too
    with guarded.client("station") as again:
        while True:
            with again.stream("GET", "/api/v1/events") as reopened:
                if reopened.status_code == 200 or time.monotonic() > deadline:
                    assert reopened.status_code == 200
                    break
            time.sleep(0.2)


def test_streams_opened_at_once_cannot_all_pass_the_bound(guarded: LiveService) -> None:
    """Eight streams of one key opened at the same moment: the check and the count are
    one step, so exactly the limit (2) are admitted and the others get 429."""
    opened = threading.Barrier(8)
    statuses: list[int] = []

    def open_one() -> None:
        with guarded.client("station") as client:
            opened.wait(10.0)
            with client.stream("GET", "/api/v1/events") as stream:
                statuses.append(stream.status_code)
                time.sleep(1.0)  # held while the others are asked

    threads = [threading.Thread(target=open_one) for _ in range(8)]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join(30.0)
    assert sorted(statuses) == [200, 200] + [429] * 6, statuses


def test_a_run_goes_on_through_hostile_requests_and_memory_stays(tmp_path: Path) -> None:
    with guarded_service(tmp_path) as (live, simulator):
        url, key = live.url, live.keys["station"]
        with live.client("station") as line:
            started = line.post("/api/v1/runs", json=start_body(lot="L-HOSTILE"))
            assert started.status_code == 201, started.text
            run_id = started.json()["id"]
            before = resident_mb()
            body = b" " * 1_000_000
            for _ in range(20):
                raw_request(url, head("/api/v1/runs", None, Content_Length=str(HUGE)), body)
                raw_request(url, head("/api/v1/runs", key, Content_Length=str(HUGE)), body)
                raw_request(url, head("/api/v1/runs", key, Content_Length=str(len(body))), body)
                raw_request(url, head("/api/v1/runs", key, Content_Length="100"), b"{")
            during = resident_mb()
            grown = during - before
            deadline = time.monotonic() + 300.0
            while (view := line.get(f"/api/v1/runs/{run_id}").json())["status"] == "running":
                assert time.monotonic() < deadline, view
                time.sleep(0.5)
            after = resident_mb()
        print(f"resident memory {before:.1f} MB before, {during:.1f} during, {after:.1f} after")
        truth = simulator.stop()
        assert grown < 50.0, f"resident memory grew {grown:.0f} MB"
        assert view["status"] == "completed", view
        truths = file_truths(truth, live.store, run_id)
        for slot, serial in SIM_SERIALS.items():
            record = live.store.calibration(serial)
            errors = [
                (value.estimate - truths[slot][name]) / value.sigma
                for name, value in record.params.items()
            ]
            print(f"slot {slot}: worst |error|/sigma {np.max(np.abs(errors)):.2f}")
            assert np.max(np.abs(errors)) < 4.0, (slot, np.round(errors, 1))
