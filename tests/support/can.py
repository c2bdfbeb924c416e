"""A CanHub on its own event loop thread, for tests whose python-can clients block."""

from __future__ import annotations

import asyncio
import threading
from collections.abc import Callable, Coroutine, Iterator
from contextlib import contextmanager
from typing import Any, TypeVar

import can

from turncal.drivers.sim.can_hub import CanHub

T = TypeVar("T")
WAIT_S = 2.0
"""How long a call on the hub's loop may take, s."""


class HubThread:
    """A CanHub serving from its own event loop thread (python-can clients block)."""

    def __init__(self) -> None:
        self.hub = CanHub()
        self.loop = asyncio.new_event_loop()
        self._thread = threading.Thread(target=self.loop.run_forever, daemon=True)
        self._thread.start()
        self.port = self.wait(self.hub.start)

    def wait(self, make: Callable[[], Coroutine[Any, Any, T]]) -> T:
        """Run the coroutine ``make()`` on the hub's loop; its result."""
        return asyncio.run_coroutine_threadsafe(make(), self.loop).result(WAIT_S)

    def call(self, function: Callable[[], T]) -> T:
        """Call ``function`` on the hub's loop thread; its result."""

        async def call() -> T:
            return function()

        return self.wait(call)

    def bus(self, channel: str = "can0") -> can.BusABC:
        """A stock python-can socketcand client of the hub on ``channel``."""
        return can.Bus(interface="socketcand", host="127.0.0.1", port=self.port, channel=channel)

    def close(self) -> None:
        self.wait(self.hub.stop)
        self.loop.call_soon_threadsafe(self.loop.stop)
        self._thread.join(WAIT_S)
        self.loop.close()


@contextmanager
def hub_thread() -> Iterator[HubThread]:
    """A HubThread, closed on exit."""
    hub = HubThread()
    try:
        yield hub
    finally:
        hub.close()
