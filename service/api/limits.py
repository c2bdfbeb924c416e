"""Bad input is cheap to refuse: the key is checked before any body is read, bodies are bounded.

``RequestLimits`` is an ASGI middleware in front of the routes. For every
``/api/`` path but the public ones (an unknown one included: it answers 404 only
to a key), and for ``/metrics``, it authenticates the bearer key first and
answers 401 without reading the body; the route's role check then uses the
principal it found. It refuses a declared ``Content-Length`` above the
station's ``[service] max_body_bytes`` with 413 at once, counts the bytes of a
body as they stream in (413 as soon as they pass the limit), and answers 408
when the next part of a body takes longer than ``body_timeout_s``.
It answers 431 when the request line and headers together pass
``max_header_bytes`` (the server itself refuses a head that trickles in beyond
it, before it is complete). ``EventStreamSlots`` bounds the event streams one key holds open.
"""

from __future__ import annotations

import asyncio
import json
from collections import Counter
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

from starlette.datastructures import Headers
from starlette.exceptions import HTTPException
from starlette.types import ASGIApp, Message, Receive, Scope, Send

from turncal.service.api.problems import PROBLEM_MEDIA_TYPE, ApiProblem, problem_body
from turncal.service.plans.station_file import ServiceConfig
from turncal.service.store import Store
from turncal.service.store.keys import Principal, authenticate

PUBLIC_PATHS = frozenset({"/api/v1/health"})
"""``/api/`` paths that need no key."""
KEYED_PATHS = frozenset({"/metrics"})
"""Paths outside ``/api/`` that need a key."""
PRINCIPAL = "principal"
"""The request-state entry holding the authenticated key's principal."""


def unauthenticated(presented: bool) -> ApiProblem:
    """The 401 for a request without a key (``presented`` False) or with a bad one."""
    if not presented:
        return ApiProblem(
            401,
            "unauthenticated",
            "an API key is required: Authorization: Bearer <key>",
            {"WWW-Authenticate": "Bearer"},
        )
    return ApiProblem(
        401,
        "unauthenticated",
        "the API key is not valid: malformed, unknown or revoked",
        {"WWW-Authenticate": 'Bearer error="invalid_token"'},
    )


def bearer_token(headers: Headers) -> str | None:
    """The key of an ``Authorization: Bearer <key>`` header, or None."""
    scheme, _, token = headers.get("authorization", "").partition(" ")
    token = token.strip()
    return token if scheme.lower() == "bearer" and token else None


async def send_problem(scope: Scope, send: Send, problem: ApiProblem) -> None:
    """Answer ``problem`` as RFC 9457 JSON, straight on the ASGI channel."""
    body = problem_body(
        problem.status, problem.kind, problem.detail, scope["path"], problem.extensions
    )
    encoded = json.dumps(body).encode()
    headers = [
        (b"content-type", PROBLEM_MEDIA_TYPE.encode()),
        (b"content-length", str(len(encoded)).encode()),
        (b"connection", b"close"),  # the unread body must not be taken for the next request
    ]
    headers += [(k.lower().encode(), v.encode()) for k, v in (problem.headers or {}).items()]
    await send({"type": "http.response.start", "status": problem.status, "headers": headers})
    await send({"type": "http.response.body", "body": encoded})


def too_large(limit: int) -> ApiProblem:
    return ApiProblem(
        413,
        "body-too-large",
        f"the request body exceeds the station's limit of {limit} bytes ([service] max_body_bytes)",
        limit_bytes=limit,
    )


class RequestLimits:
    """The key before the body, and a bounded body (see the module docstring)."""

    def __init__(self, app: ASGIApp, store: Store, limits: ServiceConfig) -> None:
        self.app = app
        self.store = store
        self.limits = limits

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        head_bytes = len(scope["raw_path"] or b"") + len(scope["query_string"])
        head_bytes += sum(len(name) + len(value) for name, value in scope["headers"])
        if head_bytes > self.limits.max_header_bytes:
            detail = (
                f"the request line and headers take {head_bytes} bytes, beyond the station's "
                f"limit of {self.limits.max_header_bytes} ([service] max_header_bytes)"
            )
            await send_problem(scope, send, ApiProblem(431, "headers-too-large", detail))
            return
        headers = Headers(scope=scope)
        state: dict[str, Any] = scope.setdefault("state", {})
        path: str = scope["path"]
        if (path.startswith("/api/") and path not in PUBLIC_PATHS) or path in KEYED_PATHS:
            token = bearer_token(headers)
            principal = await asyncio.to_thread(authenticate, self.store, token) if token else None
            if principal is None:
                await send_problem(scope, send, unauthenticated(token is not None))
                return
            state[PRINCIPAL] = principal
        declared = headers.get("content-length")
        limit = self.limits.max_body_bytes
        if declared is not None and (not declared.isdigit() or int(declared) > limit):
            problem = (
                too_large(limit)
                if declared.isdigit()
                else ApiProblem(
                    400, "bad-request", f"Content-Length is not a byte count: {declared!r}"
                )
            )
            await send_problem(scope, send, problem)
            return
        await self.app(scope, self._bounded(receive), send)

    def _bounded(self, receive: Receive) -> Receive:
        """``receive`` that counts body bytes and, until the body is complete, waits at most
        ``body_timeout_s`` for each part (afterwards it waits for the disconnect freely)."""
        received = 0
        complete = False
        limit, timeout = self.limits.max_body_bytes, self.limits.body_timeout_s

        async def bounded() -> Message:
            nonlocal received, complete
            if complete:
                return await receive()
            try:
                message = await asyncio.wait_for(receive(), timeout)
            except TimeoutError:
                raise HTTPException(
                    408, f"no part of the request body for {timeout:g} s ([service] body_timeout_s)"
                ) from None
            if message["type"] == "http.request":
                received += len(message.get("body", b""))
                complete = not message.get("more_body", False)
                if received > limit:
                    raise HTTPException(413, too_large(limit).detail)
            return message

        return bounded


class EventStreamSlots:
    """How many event streams each key holds open, bounded by ``[service] max_event_streams``."""

    def __init__(self, limit: int) -> None:
        self.limit = limit
        self._open: Counter[int] = Counter()

    @contextmanager
    def held(self, principal: Principal) -> Iterator[None]:
        """Count one open stream of ``principal`` while the block runs; a 429 problem when
        the key already holds ``limit`` (checked and counted in one step, so that streams
        opened at once cannot all pass the check)."""
        if self._open[principal.key_id] >= self.limit:
            raise ApiProblem(
                429,
                "too-many-streams",
                f"key {principal.name!r} already holds {self.limit} open event streams "
                "([service] max_event_streams); close one first",
                limit=self.limit,
            )
        self._open[principal.key_id] += 1
        try:
            yield
        finally:
            self._open[principal.key_id] -= 1
