"""Cursor paging of the API's lists: an opaque cursor and a ``Link: <...>; rel="next"`` header.

A list answers with a JSON array, as it always did, in a stable order (each
list says which). When more items follow, the response carries a ``Link``
header (RFC 8288) whose ``next`` URL is the same request with ``cursor`` set
to the position after the last item sent; the last page has no ``next``.
Cursors are keys of the order (an id, a serial, a lot), not offsets, so a
page is never shifted by rows added in front of it while a client pages.
"""

from __future__ import annotations

import base64
import binascii
import json
from collections.abc import Callable
from dataclasses import dataclass
from datetime import UTC, datetime
from typing import Annotated, Generic, TypeVar

from fastapi import Query, Request, Response
from pydantic import AwareDatetime

from turncal.service.api.problems import ApiProblem

Item = TypeVar("Item")
OrderKey = str | int | tuple[int, int]
PAGE_MAX = 1000
CURSOR_MAX_CHARS = 512

Limit = Annotated[int, Query(ge=1, le=PAGE_MAX, description="Items per page (at most 1000).")]
Cursor = Annotated[
    str | None,
    Query(
        max_length=CURSOR_MAX_CHARS,
        description='Where the page starts: the cursor of the previous page\'s "next" link.',
    ),
]

From = Annotated[
    AwareDatetime | None,
    Query(description="Only those at or after this time (ISO-8601 with its UTC offset)."),
]
Before = Annotated[
    AwareDatetime | None, Query(description="Only those before this time (ISO-8601, offset).")
]


def stored_time(moment: datetime | None) -> str | None:
    """A time filter as the store writes its times: UTC ISO-8601 with microseconds."""
    return None if moment is None else moment.astimezone(UTC).isoformat(timespec="microseconds")


def encode_cursor(key: OrderKey) -> str:
    """The opaque cursor of an order key: base64url of its JSON, no padding."""
    text = json.dumps(key)
    return base64.urlsafe_b64encode(text.encode()).decode().rstrip("=")


def _cursor_problem(cursor: str, message: str) -> ApiProblem:
    detail = f"query.cursor: {message} (got {cursor!r})"
    error = {"field": "query.cursor", "message": message, "value": cursor}
    return ApiProblem(422, "validation", detail, errors=[error])


def _decoded(cursor: str) -> object:
    try:
        return json.loads(base64.urlsafe_b64decode(cursor + "=" * (-len(cursor) % 4)))
    except (binascii.Error, ValueError):
        raise _cursor_problem(cursor, "not a cursor of this list") from None


def id_cursor(cursor: str | None) -> int | None:
    """The id a cursor of a list ordered by id holds (None: the first page)."""
    if cursor is None:
        return None
    key = _decoded(cursor)
    if type(key) is not int:
        raise _cursor_problem(cursor, "not a cursor of this list")
    return key


def text_cursor(cursor: str | None) -> str | None:
    """The name a cursor of a list ordered by name (serial, lot) holds."""
    if cursor is None:
        return None
    key = _decoded(cursor)
    if not isinstance(key, str):
        raise _cursor_problem(cursor, "not a cursor of this list")
    return key


def pair_cursor(cursor: str | None) -> tuple[int, int] | None:
    """The (sequence, slot) a cursor of a list of windows holds."""
    if cursor is None:
        return None
    key = _decoded(cursor)
    if not (isinstance(key, list) and len(key) == 2 and all(type(part) is int for part in key)):
        raise _cursor_problem(cursor, "not a cursor of this list")
    return key[0], key[1]


@dataclass(frozen=True)
class Page(Generic[Item]):
    """One page of a list: its items and the order key of its last item when more follow."""

    items: list[Item]
    next_key: OrderKey | None


def page_of(rows: list[Item], limit: int, key: Callable[[Item], OrderKey]) -> Page[Item]:
    """The page of ``rows`` fetched as ``limit + 1`` rows; ``key(row)`` is a row's order key."""
    if len(rows) <= limit:
        return Page(rows, None)
    kept = rows[:limit]
    return Page(kept, key(kept[-1]))


def link_next(request: Request, response: Response, next_key: OrderKey | None) -> None:
    """Set ``Link: <next page>; rel="next"`` when another page follows ``response``'s."""
    if next_key is None:
        return
    cursor = encode_cursor(next_key)
    url = request.url.include_query_params(cursor=cursor)
    response.headers["Link"] = f'<{url.path}?{url.query}>; rel="next"'
