"""Live events of the station service, fanned out to every subscriber (the SSE streams).

Journaled events (state changes, windows) carry the id of their journal row;
live-only events (progress, table readings) have no id.
"""

from __future__ import annotations

import asyncio
from collections.abc import AsyncIterator
from contextlib import asynccontextmanager
from dataclasses import dataclass
from typing import Any

QUEUE_LENGTH = 1000


@dataclass(frozen=True)
class Event:
    """One thing that happened: ``kind`` is state, slot, window, progress, table or calibration."""

    id: int | None
    run_id: int | None
    kind: str
    at: str
    data: dict[str, Any]


class EventHub:
    """Fan-out to subscribers; a subscriber that falls behind loses its oldest events."""

    def __init__(self) -> None:
        self._queues: set[asyncio.Queue[Event]] = set()

    @property
    def subscribers(self) -> int:
        """How many streams are listening."""
        return len(self._queues)

    def publish(self, event: Event) -> None:
        """Hand ``event`` to every subscriber without waiting (call from the event loop)."""
        for queue in self._queues:
            if queue.full():
                queue.get_nowait()
            queue.put_nowait(event)

    @asynccontextmanager
    async def subscribe(self) -> AsyncIterator[AsyncIterator[Event]]:
        """``async with hub.subscribe() as events: async for event in events``."""
        queue: asyncio.Queue[Event] = asyncio.Queue(QUEUE_LENGTH)
        self._queues.add(queue)

        async def events() -> AsyncIterator[Event]:
            while True:
                yield await queue.get()

        try:
            yield events()
        finally:
            self._queues.discard(queue)
