"""The streaming loop of the simulated IMUs on the wire: a stall is caught up or dropped,
never sent late for minutes of sample clock (a clock map fitted to such arrivals is off
by that much: windows were placed hundreds of seconds early at 200x)."""

from __future__ import annotations

import asyncio
import time

import numpy as np

from turncal.drivers.imu import SampleBlock
from turncal.drivers.sim.bench import MAX_LATE_S, SimBench
from turncal.drivers.sim.imu_model import ImuTruth, Site
from turncal.drivers.sim.streaming import stream_blocks

SPEED = 200.0
RATE_HZ = 100.0


def stream_with_a_stall(stall_wall_s: float, blocks: int) -> list[tuple[SampleBlock, float]]:
    """Stream one unit at 200x; the third ``emit`` blocks the loop for ``stall_wall_s``
    (the simulator's process short of CPU). Each block with the IMU clock at its emit."""
    bench = SimBench(
        Site(latitude_deg=44.82, gravity_m_s2=9.80605),
        imus={1: ImuTruth.random(7, "0388A1F2")},
        speed=SPEED,
    )
    truth = bench.truth(1)
    emitted: list[tuple[SampleBlock, float]] = []

    def emit(block: SampleBlock) -> None:
        emitted.append((block, float(truth.sample_clock_s(bench.now()))))
        if len(emitted) == 3:
            time.sleep(stall_wall_s)

    async def scenario() -> None:
        link = bench.imu(1)
        await link.connect()
        await link.start(RATE_HZ)
        task = asyncio.create_task(stream_blocks(link, emit))
        while len(emitted) < blocks:
            await asyncio.sleep(0.002)
        task.cancel()
        await asyncio.gather(task, return_exceptions=True)

    asyncio.run(scenario())
    return emitted


def test_a_long_stall_drops_the_overdue_samples_and_the_next_block_is_prompt() -> None:
    emitted = stream_with_a_stall(0.25, 6)  # 50 s of sample clock
    before, (after, clock_at_emit) = emitted[2][0], emitted[3]
    assert clock_at_emit - after.sample_time_s[-1] < MAX_LATE_S  # was 48 s behind, and stayed
    assert after.counter[0] - before.counter[-1] - 1 > 0.9 * 0.25 * SPEED * RATE_HZ


def test_a_short_stall_is_caught_up_without_losing_a_sample() -> None:
    emitted = stream_with_a_stall(0.02, 12)  # 4 s of sample clock
    counter = np.concatenate([block.counter for block, _ in emitted])
    assert np.all(np.diff(counter) == 1)
    block, clock_at_emit = emitted[-1]
    assert clock_at_emit - block.sample_time_s[-1] < MAX_LATE_S
