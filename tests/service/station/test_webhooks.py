"""Results pushed: a receiver that is down, then slow, then up, and a service restart.

The station service delivers the journal's ended runs and calibration verdicts
to a receiver on loopback. Each one arrives at least once and in journal
order, is signed (Standard Webhooks), and nothing is lost while the receiver
is down or the service is stopped.
"""

from __future__ import annotations

import base64
import json
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path
from typing import Any

import pytest

from tests.support.service import SPEED, running_service
from tests.support.store import PROFILES
from turncal.service.plans.station_file import StationConfig, StationConfigError, WebhookConfig
from turncal.service.serve import simulated_bench
from turncal.service.station.webhooks import (
    signature,
    webhook_payload,
    webhook_secret,
)
from turncal.service.store import Store
from turncal.service.store.runs import SlotRequest

KEY = b"line-7 webhook key, 32 bytes...."
SECRET = "whsec_" + base64.b64encode(KEY).decode()
WAIT_S = 60.0  # a delivery not made by then has hung


@pytest.fixture
def free_port() -> int:
    """A loopback port nothing listens on yet (the receiver starts there later)."""
    with ThreadingHTTPServer(("127.0.0.1", 0), BaseHTTPRequestHandler) as probe:
        return int(probe.server_address[1])


class Receiver:
    """The MES end: records every POST; answers after ``delay_s``, with ``status``."""

    def __init__(self) -> None:
        self.requests: list[tuple[dict[str, str], bytes]] = []
        self.delay_s = 0.0
        self.status = 200
        self.lock = threading.Lock()

    def handler(self) -> type[BaseHTTPRequestHandler]:
        receiver = self

        class Handler(BaseHTTPRequestHandler):
            def do_POST(self) -> None:
                body = self.rfile.read(int(self.headers["content-length"]))
                with receiver.lock:
                    receiver.requests.append(
                        ({k.lower(): v for k, v in self.headers.items()}, body)
                    )
                time.sleep(receiver.delay_s)
                self.send_response(receiver.status)
                self.send_header("content-length", "0")
                self.end_headers()

            def log_message(self, format: str, *args: Any) -> None:
                pass

        return Handler

    @contextmanager
    def listening(self, port: int) -> Iterator[None]:
        server = ThreadingHTTPServer(("127.0.0.1", port), self.handler())
        thread = threading.Thread(target=server.serve_forever, daemon=True)
        thread.start()
        try:
            yield
        finally:
            server.shutdown()
            server.server_close()

    def first_arrivals(self) -> list[dict[str, Any]]:
        """Each event's body the first time it came, in order of arrival."""
        seen: dict[str, dict[str, Any]] = {}
        with self.lock:
            for headers, body in self.requests:
                seen.setdefault(headers["webhook-id"], json.loads(body))
        return list(seen.values())


def wait_until(done: Callable[[], bool], what: str) -> None:
    deadline = time.monotonic() + WAIT_S
    while not done():
        if time.monotonic() > deadline:
            raise AssertionError(f"not within {WAIT_S} s: {what}")
        time.sleep(0.05)


def hooked(station: StationConfig, port: int) -> StationConfig:
    hook = WebhookConfig(
        name="mes",
        url=f"http://127.0.0.1:{port}/hook",
        secret_env="TURNCAL_TEST_HOOK_SECRET",
        timeout_s=0.5,
        max_backoff_s=1.0,
    )
    return station.model_copy(update={"webhook": [hook]})


def journal_run(store: Store, station: str, serial: str, final: str) -> list[int]:
    """A run that ran to its final state, with its events in the journal: running, that
    state, a calibration; their ids."""
    store.add_unit(serial, "PART-W", "L-W")
    run_id = store.create_run(station, PROFILES, "ab12", {}, [SlotRequest(1, serial, "L-W")])
    store.set_run_status(run_id, "running")
    store.set_run_status(run_id, final)
    return [
        store.add_event(run_id, "state", {"status": "running", "reason": None})[0],
        store.add_event(run_id, "state", {"status": final, "reason": None})[0],
        store.add_event(run_id, "calibration", {"serial": serial, "version": 1, "passed": True})[0],
    ]


def test_a_receiver_down_then_slow_then_up_gets_everything_once_in_order(
    tmp_path: Path, free_port: int, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setenv("TURNCAL_TEST_HOOK_SECRET", SECRET)
    receiver = Receiver()
    with simulated_bench(SPEED) as bench:
        station = hooked(bench, free_port)
        with running_service(station, tmp_path) as service:
            store = service.store
            first = journal_run(store, station.name, "W0001", "completed")
            time.sleep(2.5)  # the receiver is down: every try fails, the cursor stays
            assert store.webhook_cursor("mes") < first[1]
            with service.client("station") as client:
                metrics = client.get("/metrics").text
            assert 'turncal_webhook_deliveries_total{outcome="failed",webhook="mes"}' in metrics
            with service.client("admin") as admin:
                (status,) = admin.get("/api/v1/webhooks").json()
            assert (status["name"], status["events"]) == ("mes", ["run", "calibration"]), status
            assert status["failures"] >= 1 and "ConnectError" in status["last_error"], status
            assert status["delivered_event_id"] < first[1]
            receiver.delay_s = 1.5  # slow: the tries time out, the receiver got them all the same
            with receiver.listening(free_port):
                wait_until(lambda: len(receiver.requests) >= 2, "two slow deliveries")
                assert store.webhook_cursor("mes") < first[1]
                receiver.delay_s = 0.0
                wait_until(lambda: store.webhook_cursor("mes") >= first[2], "delivery when up")
                with service.client("admin") as admin:
                    (status,) = admin.get("/api/v1/webhooks").json()
                assert status["last_error"] is None and status["delivered_event_id"] >= first[2]
        with Store.open(tmp_path / "turncal.sqlite") as stopped:  # the service is stopped
            second = journal_run(stopped, station.name, "W0002", "aborted")
        with running_service(station, tmp_path) as service, receiver.listening(free_port):
            wait_until(lambda: service.store.webhook_cursor("mes") >= second[2], "after restart")
    arrived = receiver.first_arrivals()
    assert [body["id"] for body in arrived] == [
        f"{station.name}:{event}" for event in (first[1], first[2], second[1], second[2])
    ]
    assert [body["type"] for body in arrived] == [
        "run.completed",
        "calibration.created",
        "run.aborted",
        "calibration.created",
    ]
    assert arrived[1]["links"]["export"] == "/api/v1/units/W0001/calibrations/1/export"
    assert len(receiver.requests) > len(arrived)  # the slow tries were sent again: at least once
    for headers, body in receiver.requests:
        stamp = int(headers["webhook-timestamp"])
        assert headers["webhook-signature"] == signature(KEY, headers["webhook-id"], stamp, body)
        assert json.loads(body)["id"] == headers["webhook-id"]


def test_a_webhook_without_its_secret_stops_the_service_from_starting(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    monkeypatch.delenv("TURNCAL_TEST_HOOK_SECRET", raising=False)
    config = WebhookConfig(
        name="mes", url="http://127.0.0.1:9/", secret_env="TURNCAL_TEST_HOOK_SECRET"
    )
    with pytest.raises(StationConfigError, match="TURNCAL_TEST_HOOK_SECRET"):
        webhook_secret(config)
    with pytest.raises(StationConfigError, match="not base64"):
        webhook_secret(config, {"TURNCAL_TEST_HOOK_SECRET": "whsec_***"})
    assert webhook_secret(config, {"TURNCAL_TEST_HOOK_SECRET": "plain"}) == b"plain"


def test_the_signature_is_the_standard_webhooks_one() -> None:
    """The example of the Standard Webhooks specification, its secret and its signature."""
    key = base64.b64decode("MfKQ9r8GKYqrTwjUPD8ILPZIo2LaLaSw")
    body = b'{"test": 2432232314}'
    expected = "v1,g0hM9SsE+OTPJTGt/tmIKtSyZlE3uFJELVlNIOLJ1OE="
    assert signature(key, "msg_p5jXN8AQM9LWM0D4loKWxJek", 1614265330, body) == expected


@pytest.mark.parametrize(
    ("kind", "data", "pushed"),
    [
        ("state", {"status": "running"}, None),
        ("state", {"status": "paused"}, None),
        ("state", {"status": "failed", "reason": "table fault"}, "run.failed"),
        ("state", {"status": "interrupted"}, "run.interrupted"),
        ("calibration", {"serial": "A/1", "version": 2, "passed": False}, "calibration.created"),
        ("window", {"slot": 1}, None),
    ],
)
def test_only_ended_runs_and_verdicts_are_pushed(
    kind: str, data: dict[str, Any], pushed: str | None
) -> None:
    event = {"id": 9, "run_id": 4, "at": "2026-12-17T00:00:00+00:00", "kind": kind, "data": data}
    payload = webhook_payload(event, "st-1")
    assert (payload and payload["type"]) == pushed
    if payload is not None and kind == "calibration":
        assert payload["links"]["calibration"] == "/api/v1/units/A%2F1/calibrations/2"
        assert payload["data"] == data and payload["id"] == "st-1:9"


def test_webhook_names_are_unique_in_a_station_file() -> None:
    hook = {"name": "mes", "url": "http://mes.example/hook", "secret_env": "S"}
    with pytest.raises(ValueError, match="webhook names must be unique"):
        StationConfig.model_validate({"site": {"latitude_deg": 45.0}, "webhook": [hook, hook]})
