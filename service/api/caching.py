"""Strong ETags and conditional GET for the responses a route declares cacheable.

A route declares its policy with a ``Cache-Control`` header: ``IMMUTABLE`` for
what never changes once made (a calibration version's export and residuals),
``REVALIDATE`` for what may change and is worth asking about again (a version
with its approval state). ``ConditionalGet`` gives each such 200 response a
strong ETag, the SHA-256 of its body, and answers a GET whose
``If-None-Match`` holds that tag with 304 and no body (RFC 9110, 13.1.2).
Responses without one of these policies (event streams, lists) pass untouched.
"""

from __future__ import annotations

import hashlib

from fastapi import Response
from starlette.datastructures import Headers, MutableHeaders
from starlette.types import ASGIApp, Message, Receive, Scope, Send

IMMUTABLE = "private, max-age=31536000, immutable"
REVALIDATE = "private, no-cache"
POLICIES = (IMMUTABLE, REVALIDATE)
ETAG_HEX_CHARS = 32  # 128 bits of the SHA-256


def strong_etag(body: bytes) -> str:
    """The strong entity tag of a body: a quoted prefix of its SHA-256."""
    return f'"{hashlib.sha256(body).hexdigest()[:ETAG_HEX_CHARS]}"'


def none_match(if_none_match: str, etag: str) -> bool:
    """Whether an ``If-None-Match`` value names ``etag`` (weak comparison, as RFC 9110 asks)."""
    if if_none_match.strip() == "*":
        return True
    tags = (tag.strip().removeprefix("W/") for tag in if_none_match.split(","))
    return etag in tags


def revalidate(response: Response) -> None:
    """A route dependency: the response may change; caches ask again with its ETag."""
    response.headers["Cache-Control"] = REVALIDATE


def immutable(response: Response) -> None:
    """A route dependency: the response never changes; caches keep it."""
    response.headers["Cache-Control"] = IMMUTABLE


class ConditionalGet:
    """ASGI middleware: ETag on cacheable GET responses, 304 when the client has that body."""

    def __init__(self, app: ASGIApp) -> None:
        self.app = app

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http" or scope["method"] not in ("GET", "HEAD"):
            await self.app(scope, receive, send)
            return
        asked = Headers(scope=scope).get("if-none-match")
        start: Message | None = None
        chunks: list[bytes] = []

        async def tagged(message: Message) -> None:
            nonlocal start
            if message["type"] == "http.response.start":
                headers = Headers(raw=message["headers"])
                if message["status"] == 200 and headers.get("cache-control") in POLICIES:
                    start = message  # held until the whole body is known
                    return
            elif message["type"] == "http.response.body" and start is not None:
                chunks.append(message.get("body", b""))
                if message.get("more_body", False):
                    return
                await self._send_tagged(start, b"".join(chunks), asked, send)
                return
            await send(message)

        await self.app(scope, receive, tagged)

    @staticmethod
    async def _send_tagged(start: Message, body: bytes, asked: str | None, send: Send) -> None:
        etag = strong_etag(body)
        headers = MutableHeaders(scope=start)
        headers["ETag"] = etag
        if asked is not None and none_match(asked, etag):
            start["status"] = 304
            for name in ("content-length", "content-type", "content-disposition"):
                del headers[name]
            body = b""
        await send(start)
        await send({"type": "http.response.body", "body": body, "more_body": False})
