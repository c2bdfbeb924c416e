"""The IMU streams of a run: one reader per slot, each riding through its link's faults.

Each reader appends every block to its slot's stream and to the raw sample
file. When a read fails (no samples within the block timeout, the connection
lost) it reconnects its IMU within the grace period (``recovery.py``), checks
the unit's serial and streams again on a fresh stream (a new clock context),
marking the slot ``cut``: the window being recorded then is taken again. A
reader whose IMU does not come back within its slot's grace keeps its error for
the sequencer's next check (the run fails); one whose IMU comes back as another
unit ends, its slot in ``failed`` (the slot fails alone).
"""

from __future__ import annotations

import asyncio
from collections.abc import Callable, Sequence
from typing import Protocol

from turncal.drivers.imu import Imu, ImuError
from turncal.service.station.raw_file import RawWriter
from turncal.service.station.recovery import ImuIdentityError, reconnect_imu
from turncal.service.station.streams import SlotStream


class ReaderSlot(Protocol):
    """What a reader needs of a slot: its number, unit serial, IMU, output rate (Hz) and
    how long its link may be down (host s)."""

    @property
    def slot(self) -> int: ...
    @property
    def serial(self) -> str: ...
    @property
    def imu(self) -> Imu: ...
    @property
    def rate_hz(self) -> float: ...
    @property
    def link_grace_s(self) -> float: ...


class ImuReaders:
    """The readers of ``slots``: ``streams`` per slot, ``samples`` read so far.

    Each slot's ``link_grace_s`` bounds its reconnects, ``block_s`` each read and
    ``command_s`` each exchange of a reconnect (host-clock seconds);
    ``recovered(slot, fault, down_s)`` is told of each link that came back.
    """

    def __init__(
        self,
        slots: Sequence[ReaderSlot],
        raw: RawWriter | None,
        block_s: float,
        command_s: float,
        recovered: Callable[[int, str, float], None] | None = None,
    ) -> None:
        self.slots = list(slots)
        self.raw = raw
        self.block_s, self.command_s = block_s, command_s
        self.recovered = recovered
        self.streams = {setup.slot: SlotStream() for setup in self.slots}
        self.samples = 0
        self.down: set[int] = set()  # slots whose IMU link is being reconnected
        self.cut: set[int] = set()  # slots reconnected since the window began
        self.error: ImuError | None = None
        self.failed: dict[int, str] = {}  # slots whose IMU came back as another unit
        self._tasks: list[asyncio.Task[None]] = []

    async def start(self) -> None:
        """Start every IMU streaming and a reader for each."""
        for setup in self.slots:
            await setup.imu.start(setup.rate_hz)
            self._tasks.append(asyncio.create_task(self._read(setup)))

    async def stop(self) -> None:
        """End the readers (the IMUs' streams are stopped by the sequencer's safe stop)."""
        for task in self._tasks:
            task.cancel()
        await asyncio.gather(*self._tasks, return_exceptions=True)
        self._tasks.clear()

    def interrupted(self) -> list[int]:
        """The slots whose stream a reconnect broke since ``cut`` was last cleared."""
        return sorted(self.down | self.cut)

    async def _read(self, setup: ReaderSlot) -> None:
        try:
            while True:
                try:
                    block = await setup.imu.read_block(self.block_s)
                except ImuError as fault:
                    await self._reconnect(setup, fault)
                    continue
                self.streams[setup.slot].add(block)
                if self.raw is not None:
                    self.raw.append(setup.slot, block)
                self.samples += len(block)
        except asyncio.CancelledError:
            raise
        except ImuIdentityError as error:
            self.failed[setup.slot] = str(error)
        except ImuError as error:
            self.error = ImuError(f"slot {setup.slot} IMU: {error}")

    async def _reconnect(self, setup: ReaderSlot, fault: ImuError) -> None:
        self.down.add(setup.slot)
        try:
            down_s = await reconnect_imu(
                setup.imu, setup.serial, setup.rate_hz, fault, setup.link_grace_s, self.command_s
            )
            self.streams[setup.slot] = SlotStream()
            self.cut.add(setup.slot)
        finally:
            self.down.discard(setup.slot)
        if self.recovered is not None:
            self.recovered(setup.slot, str(fault), down_s)
