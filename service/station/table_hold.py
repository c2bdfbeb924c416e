"""The station service's hold on the turntable: one user at a time, its last known state,
idle polling, stop and jog.

While a run holds the table, its sequencer is the only one talking to it and
feeds the state here from its own readings; between runs a monitor polls it.
Angles in degrees, rates in deg/s, axes in the order outer, middle, inner.
"""

from __future__ import annotations

import asyncio
import contextlib
import time
from collections.abc import Callable
from typing import Any

from turncal.drivers.turntable import AxesReading, TableStatus, Turntable, TurntableError
from turncal.service.store.schema import utc_now

AXES = ("outer", "middle", "inner")
IDLE_POLL_S = 0.5
RECONNECT_S = 2.0
READING_EVERY_S = 0.2  # at most this often a reading becomes a published table event


class TableUnavailable(RuntimeError):
    """The table did not answer; the message says what failed."""


class TableHold:
    """The table behind one lock, with its last known state for the API."""

    def __init__(
        self,
        table: Turntable,
        timeout_s: float,
        publish: Callable[[dict[str, Any]], None],
    ) -> None:
        self.table = table
        self.timeout_s = timeout_s
        self.lock = asyncio.Lock()
        self._publish = publish
        self._connected = False
        self._source = "monitor"
        self._at: str | None = None
        self._position: list[float] | None = None
        self._rate: list[float] | None = None
        self._status: TableStatus | None = None
        self._error: str | None = None
        self._last_published = 0.0
        self._monitor: asyncio.Task[None] | None = None

    # -- state ---------------------------------------------------------------

    def state(self) -> dict[str, Any]:
        """Angles, rates, interlock, mode, and whether the table answers."""
        status = self._status
        return {
            "connected": self._connected,
            "source": self._source,
            "at": self._at,
            "position_deg": self._position,
            "rate_deg_s": self._rate,
            "interlock_closed": None if status is None else status.interlock_closed,
            "interlock_fault": None if status is None else status.interlock_fault,
            "mode": None if status is None else list(status.mode),
            "error": self._error,
        }

    def note_reading(self, reading: AxesReading, source: str = "run") -> None:
        """A reading taken by whoever holds the table (the run's sequencer)."""
        self._connected, self._source, self._error = True, source, None
        self._at = utc_now()
        self._position = [float(v) for v in reading.position_deg]
        self._rate = [float(v) for v in reading.rate_deg_s]
        now = time.monotonic()
        if now - self._last_published >= READING_EVERY_S:
            self._last_published = now
            self._publish(self.state())

    def note_status(self, status: TableStatus) -> None:
        """A status read by whoever holds the table."""
        self._status = status

    def _note_error(self, error: BaseException) -> None:
        self._connected = False
        self._error = f"{type(error).__name__}: {error}" if str(error) else type(error).__name__
        self._publish(self.state())

    # -- connection and polling ------------------------------------------------

    async def connect(self) -> None:
        """Connect (or reconnect) and read the state once; TableUnavailable if it fails."""
        try:
            with contextlib.suppress(TurntableError, OSError, TimeoutError):
                await self.table.close()
            async with asyncio.timeout(self.timeout_s * 5):
                await self.table.connect()
            await self.poll()
        except (TurntableError, OSError, TimeoutError) as error:
            self._note_error(error)
            raise TableUnavailable(f"turntable: {self._error}") from error

    async def poll(self) -> None:
        """Read angles, rates and status now (the caller holds the lock or nobody else runs)."""
        async with asyncio.timeout(self.timeout_s * 5):
            reading = await self.table.read_axes()
            status = await self.table.status()
        self.note_status(status)
        self.note_reading(reading, "monitor")

    async def check(self) -> None:
        """Before a run: the table answers, reconnecting once if not."""
        try:
            await self.poll()
        except (TurntableError, OSError, TimeoutError):
            await self.connect()

    def start_monitor(self) -> None:
        """Poll the table whenever no run holds it."""
        self._monitor = asyncio.create_task(self._watch())

    async def stop_monitor(self) -> None:
        if self._monitor is not None:
            self._monitor.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await self._monitor

    async def _watch(self) -> None:
        while True:
            await asyncio.sleep(IDLE_POLL_S)
            if self.lock.locked():
                continue
            async with self.lock:
                try:
                    if self._connected:
                        await self.poll()
                    else:
                        await self.connect()
                except (TurntableError, TableUnavailable, OSError, TimeoutError) as error:
                    self._note_error(error)
                    await asyncio.sleep(RECONNECT_S)

    # -- commands between runs -----------------------------------------------

    async def safe_stop(self) -> None:
        """Stop every axis and open the interlock (the caller holds the lock)."""
        try:
            async with asyncio.timeout(self.timeout_s * 10):
                await self.table.safe_stop()
            await self.poll()
        except (TurntableError, OSError, TimeoutError) as error:
            self._note_error(error)
            raise TableUnavailable(f"safe stop failed: {self._error}") from error

    async def jog(self, axis: str, delta_deg: float, timeout_s: float) -> None:
        """Move one axis by ``delta_deg`` and wait until it is there (the caller holds the lock)."""
        index = AXES.index(axis)
        try:
            async with asyncio.timeout(self.timeout_s * 5):
                reading = await self.table.read_axes()
                await self.table.close_interlock()
            target = list(reading.position_deg)
            target[index] += delta_deg
            await self.table.move_to(target)
            async with asyncio.timeout(timeout_s):
                while True:
                    await asyncio.sleep(0.05)
                    status = await self.table.status()
                    if status.interlock_fault:
                        raise TurntableError("interlock fault during the jog")
                    if status.profiles_complete:
                        break
            await self.poll()
        except (TurntableError, OSError, TimeoutError) as error:
            self._note_error(error)
            with contextlib.suppress(TurntableError, OSError, TimeoutError):
                async with asyncio.timeout(self.timeout_s * 10):
                    await self.table.safe_stop()
            raise TableUnavailable(f"jog of the {axis} axis failed: {self._error}") from error
