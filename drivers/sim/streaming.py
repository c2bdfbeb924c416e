"""How a simulated IMU streams: the bench link's samples handed on in blocks."""

from __future__ import annotations

import asyncio
from collections.abc import Callable

from turncal.drivers.imu.base import Imu, ImuTimeout, SampleBlock

STREAM_PERIOD_S = 0.005
"""Shortest wall time between two blocks of samples."""
READ_TIMEOUT_S = 0.5
"""Wall seconds the streaming loop waits for a sample before it looks again."""


async def stream_blocks(link: Imu, emit: Callable[[SampleBlock], None]) -> None:
    """Hand every block of the streaming ``link`` to ``emit``, at most every
    ``STREAM_PERIOD_S`` wall seconds, until cancelled."""
    loop = asyncio.get_running_loop()
    while True:
        started = loop.time()
        try:
            block = await link.read_block(READ_TIMEOUT_S)
        except ImuTimeout:
            continue
        emit(block)
        await asyncio.sleep(started + STREAM_PERIOD_S - loop.time())
