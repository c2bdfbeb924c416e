"""Results pushed to the line: a signed POST per ended run and per calibration verdict.

Each webhook of the station file reads the run journal in order (the outbox,
``store/outbox.py``), so an event is persisted before its first try. It is
POSTed until the receiver answers 2xx, after 1, 2, 4, ... seconds (at most
``max_backoff_s`` apart). Only then does the webhook's cursor move past it. The
receiver may get an event twice (its answer was lost, or the service stopped
in between), never out of order. It de-duplicates by the event's id.

Signing follows the Standard Webhooks convention (standardwebhooks.com). The
headers are ``webhook-id`` (``STATION:EVENT_ID``), ``webhook-timestamp``
(Unix seconds) and ``webhook-signature`` = ``v1,`` + base64 of the
HMAC-SHA256 of ``id.timestamp.body``. The key is a ``whsec_<base64>``
secret decoded, any other secret as its UTF-8 bytes.
"""

from __future__ import annotations

import asyncio
import base64
import hashlib
import hmac
import json
import logging
import os
import time
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any
from urllib.parse import quote

import httpx
from prometheus_client import CollectorRegistry, Counter

from turncal.service.plans.station_file import StationConfigError, WebhookConfig
from turncal.service.store import Store, StoreError
from turncal.service.store.lifecycle import TERMINAL_STATUSES

JOURNAL_KINDS = {"run": "state", "calibration": "calibration"}  # webhook event -> journal kind
POLL_S = 0.5  # how often an idle webhook looks for new journal events
FIRST_BACKOFF_S = 1.0
SECRET_PREFIX = "whsec_"

log = logging.getLogger(__name__)


def webhook_secret(config: WebhookConfig, environ: Mapping[str, str] | None = None) -> bytes:
    """The signing key of a webhook, from its environment variable; refused when unset."""
    value = (os.environ if environ is None else environ).get(config.secret_env, "")
    if not value:
        raise StationConfigError(
            f"webhook {config.name!r}: environment variable {config.secret_env} "
            "(its signing secret) is not set"
        )
    if value.startswith(SECRET_PREFIX):
        try:
            return base64.b64decode(value.removeprefix(SECRET_PREFIX), validate=True)
        except ValueError:
            raise StationConfigError(
                f"webhook {config.name!r}: {config.secret_env} starts with {SECRET_PREFIX} "
                "but the rest is not base64"
            ) from None
    return value.encode()


def signature(key: bytes, webhook_id: str, timestamp: int, body: bytes) -> str:
    """The ``webhook-signature`` header of a body: ``v1,`` + base64 HMAC-SHA256."""
    signed = f"{webhook_id}.{timestamp}.".encode() + body
    digest = hmac.new(key, signed, hashlib.sha256).digest()
    return "v1," + base64.b64encode(digest).decode()


def webhook_payload(event: Mapping[str, Any], station: str) -> dict[str, Any] | None:
    """The body pushed for a journal event, or None when it is not one to push (a run
    moving to a state that is not final: queued, running, paused ...)."""
    data, run_id = dict(event["data"]), int(event["run_id"])
    links = {"run": f"/api/v1/runs/{run_id}"}
    if event["kind"] == "state":
        if data.get("status") not in TERMINAL_STATUSES:
            return None
        kind = f"run.{data['status']}"
    elif event["kind"] == "calibration":
        kind = "calibration.created"
        version = f"/api/v1/units/{quote(str(data['serial']), safe='')}/calibrations/"
        version += str(data["version"])
        links |= {"calibration": version, "export": f"{version}/export"}
    else:
        return None
    return {
        "id": f"{station}:{event['id']}",
        "type": kind,
        "at": event["at"],
        "station": station,
        "run_id": run_id,
        "data": data,
        "links": links,
    }


@dataclass
class WebhookState:
    """Where a webhook stands, for the metrics and the logs."""

    delivered_event_id: int = 0
    failures: int = 0
    last_error: str | None = None


class WebhookMetrics:
    def __init__(self, registry: CollectorRegistry) -> None:
        self.deliveries = Counter(
            "turncal_webhook_deliveries",
            "Webhook POSTs, by webhook and outcome (delivered, failed).",
            ["webhook", "outcome"],
            registry=registry,
        )


class WebhookSender:
    """One webhook's delivery loop, ``start``-ed by the engine and cancelled at its close."""

    def __init__(
        self,
        config: WebhookConfig,
        key: bytes,
        store: Store,
        station: str,
        metrics: WebhookMetrics,
    ) -> None:
        self.config = config
        self.key = key
        self.store = store
        self.station = station
        self.metrics = metrics
        self.state = WebhookState()
        self._kinds = [JOURNAL_KINDS[name] for name in config.events]

    def start(self) -> asyncio.Task[None]:
        """Read the webhook's cursor now (a new webhook's starts here, at the journal's end),
        then deliver from it in a task."""
        self.state.delivered_event_id = self.store.webhook_cursor(self.config.name)
        return asyncio.create_task(self._run(self.state.delivered_event_id))

    async def _run(self, cursor: int) -> None:
        """Deliver the journal's events after ``cursor``, in order, until cancelled."""
        async with httpx.AsyncClient(timeout=self.config.timeout_s) as client:
            while True:
                try:
                    cursor = await self._deliver_after(client, cursor)
                except StoreError as error:  # the store is busy or away: try again soon
                    log.warning("webhook %s: cannot read the journal (%s)", self.config.name, error)
                    await asyncio.sleep(FIRST_BACKOFF_S)

    async def _deliver_after(self, client: httpx.AsyncClient, cursor: int) -> int:
        """Deliver the pending events after ``cursor`` (or wait for some); the new cursor."""
        events = self.store.journal_after(cursor, self._kinds)
        if not events:
            await asyncio.sleep(POLL_S)
        for event in events:
            payload = webhook_payload(event, self.station)
            if payload is not None and event["station"] == self.station:
                await self._deliver(client, payload)
            cursor = int(event["id"])
            self.store.advance_webhook(self.config.name, cursor)
            self.state.delivered_event_id = cursor
        return cursor

    async def _deliver(self, client: httpx.AsyncClient, payload: dict[str, Any]) -> None:
        """POST until a 2xx answer, backing off between tries."""
        body = json.dumps(payload, allow_nan=False).encode()
        backoff = FIRST_BACKOFF_S
        while True:
            timestamp = int(time.time())
            headers = {
                "content-type": "application/json",
                "webhook-id": payload["id"],
                "webhook-timestamp": str(timestamp),
                "webhook-signature": signature(self.key, payload["id"], timestamp, body),
            }
            try:
                response = await client.post(self.config.url, content=body, headers=headers)
                if response.is_success:
                    self.metrics.deliveries.labels(self.config.name, "delivered").inc()
                    self.state.last_error = None
                    return
                error = f"HTTP {response.status_code}"
            except httpx.HTTPError as failure:
                error = f"{type(failure).__name__}: {failure}" if str(failure) else repr(failure)
            self.metrics.deliveries.labels(self.config.name, "failed").inc()
            self.state.failures += 1
            self.state.last_error = error
            log.warning(
                "webhook %s: %s not delivered (%s); next try in %.0f s",
                self.config.name,
                payload["id"],
                error,
                backoff,
            )
            await asyncio.sleep(backoff)
            backoff = min(backoff * 2.0, self.config.max_backoff_s)
