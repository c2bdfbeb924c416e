"""How a simulated IMU streams: the bench link's samples handed on in blocks."""

from __future__ import annotations

import asyncio
from collections.abc import Callable
from typing import Protocol

from turncal.drivers.imu.base import Imu, ImuTimeout, SampleBlock
from turncal.drivers.sim.bench import MAX_BLOCK_S

STREAM_PERIOD_S = 0.005
"""Shortest wall time between two blocks of samples, while the stream keeps up."""
READ_TIMEOUT_S = 0.5
"""Wall seconds the streaming loop waits for a sample before it looks again."""


class StreamingLink(Imu, Protocol):
    """An IMU link that says how far behind it is (``SimImuLink``)."""

    def overdue_s(self) -> float:
        """Sample-clock seconds since the oldest undelivered sample fell due."""


async def stream_blocks(link: StreamingLink, emit: Callable[[SampleBlock], None]) -> None:
    """Hand every block of the streaming ``link`` to ``emit`` until cancelled: at most every
    ``STREAM_PERIOD_S`` wall seconds while it keeps up, at once while it is behind.

    A unit sends each sample when it is taken; the simulator makes them when its loop
    gets to it, at most ``MAX_BLOCK_S`` of them a block. A loop that fell behind (its
    process short of CPU) catches up at once, as a reader that stalled does; the link
    drops samples more than ``MAX_LATE_S`` overdue (the counters show the gap), as a
    link drops what it cannot carry. A stream that stayed behind would
    make every arrival late by the same amount, which looks exactly like a clock offset
    to the receiver's clock map (docs/design.md section 2).
    """
    loop = asyncio.get_running_loop()
    while True:
        started = loop.time()
        try:
            block = await link.read_block(READ_TIMEOUT_S)
        except ImuTimeout:
            continue
        emit(block)
        behind = link.overdue_s() > MAX_BLOCK_S
        await asyncio.sleep(0.0 if behind else started + STREAM_PERIOD_S - loop.time())
