"""The CAN IMU simulator: golden frame bytes, host Commands, dropped frames."""

import asyncio
import math
from collections.abc import Callable

import numpy as np
import pytest

from turncal.drivers.imu.base import SampleBlock
from turncal.drivers.sim.bench import SimBench
from turncal.drivers.sim.can_imu_server import CanImuSimulator
from turncal.drivers.sim.imu_model import ImuTruth, Site

SITE = Site(latitude_deg=44.82, gravity_m_s2=9.80605)
SERIAL = "0388A1F2"
NODE = 5
ACCEL_ID, GYRO_ID, TIME_ID, IDENTITY_ID, COMMAND_ID = (0x100 + 0x10 * k + NODE for k in range(5))
STOP, START, IDENTIFY = 0, 1, 2

Frames = list[tuple[int, bytes]]


async def until(ready: Callable[[], bool], timeout_s: float = 5.0) -> None:
    """Yield to the simulator until ``ready()``; fail after ``timeout_s``."""

    async def poll() -> None:
        while not ready():
            await asyncio.sleep(0.005)

    await asyncio.wait_for(poll(), timeout_s)


def field(value: float, scale: float, bits: int) -> int:
    """Raw two's-complement bits of a scaled value."""
    return round(value / scale) & ((1 << bits) - 1)


def word(*fields: tuple[int, int]) -> bytes:
    """Eight little-endian bytes from (raw, start bit) pairs."""
    return sum(raw << start for raw, start in fields).to_bytes(8, "little")


def command(code: int, rate_hz: int = 0) -> bytes:
    return bytes([code, 0]) + rate_hz.to_bytes(2, "little") + bytes(4)


def unit(frames: Frames, drop_fraction: float = 0.0) -> tuple[SimBench, CanImuSimulator]:
    bench = SimBench(SITE, imus={1: ImuTruth.random(101, SERIAL)}, speed=50.0)
    sim = CanImuSimulator(
        bench.imu(1), NODE, lambda i, d: frames.append((i, d)), drop_fraction=drop_fraction
    )
    return bench, sim


def test_a_known_sample_encodes_to_the_dbc_layout() -> None:
    sim = unit([])[1]
    block = SampleBlock(
        counter=np.array([0x1_0000_0013], dtype=np.int64),  # wraps to 0x13, sequence 3
        sample_time_s=np.array([123.4567]),  # 1234567 ticks of 100 us: 185991 mod 2^20
        host_time_s=np.zeros(1),
        specific_force=np.array([[1.2345, -9.8066, 60.0]]),  # z saturates at +52.4287
        angular_rate=np.array([[-0.00002, 10.5, 0.5]]),  # y saturates at +10.48574
        temperature_c=np.array([-12.35]),
    )
    accel = word(
        (field(1.2345, 1e-4, 20), 0),
        (field(-9.8066, 1e-4, 20), 20),
        (field(52.4287, 1e-4, 20), 40),
        (3, 60),
    )
    gyro = word(
        (field(-0.00002, 2e-5, 20), 0),
        (field(10.48574, 2e-5, 20), 20),
        (field(0.5, 2e-5, 20), 40),
        (3, 60),
    )
    time = word((0x13, 0), (1234567 % (1 << 20), 32), (field(-12.35, 0.05, 12), 52))
    assert sim.encode(block) == [(ACCEL_ID, accel), (GYRO_ID, gyro), (TIME_ID, time)]
    # by hand: 0x3039 | 0xE80EE << 20 | 0x7FFFF << 40 | 3 << 60 = 0x37FFFFE80EE03039
    assert accel == bytes.fromhex("39 30 e0 0e e8 ff ff 37")
    assert time[:4] == bytes.fromhex("13 00 00 00")


def test_commands_start_stop_and_identify() -> None:
    async def main() -> None:
        frames: Frames = []
        _, sim = unit(frames)
        task = asyncio.create_task(sim.run())
        await until(lambda: len(frames) > 0)
        identity = word((int(SERIAL, 16), 0), (1, 32), (0, 40), (0, 48))
        assert frames == [(IDENTITY_ID, identity)]  # announced at power-up
        sim.receive(COMMAND_ID - 1, command(START, 100))  # another node's
        sim.receive(COMMAND_ID, command(START, 100)[:7])  # too short
        sim.receive(COMMAND_ID, command(IDENTIFY))
        await until(lambda: len(frames) > 1)
        await asyncio.sleep(0.05)
        assert frames == [(IDENTITY_ID, identity)] * 2
        sim.receive(COMMAND_ID, command(START, 100))
        await until(lambda: len(frames) >= 2 + 3 * 100)
        assert sim.rate_hz == 100.0
        stream = frames[2:]
        ids = [frame_id for frame_id, _ in stream]
        assert ids[: len(ids) // 3 * 3] == [ACCEL_ID, GYRO_ID, TIME_ID] * (len(ids) // 3)
        times = [data for frame_id, data in stream if frame_id == TIME_ID]
        counters = np.array([int.from_bytes(data[:4], "little") for data in times])
        ticks = np.array([int.from_bytes(data[4:8], "little") & 0xFFFFF for data in times])
        assert np.all(np.diff(counters) == 1)
        assert np.all(np.diff(ticks) % (1 << 20) == 100)  # 10 ms at 100 Hz
        sequences = [data[7] >> 4 for frame_id, data in stream if frame_id == ACCEL_ID]
        assert sequences[: counters.size] == (counters % 16).tolist()
        sim.receive(COMMAND_ID, command(STOP))
        await until(lambda: sim.rate_hz is None)
        stopped = len(frames)
        await asyncio.sleep(0.1)
        assert len(frames) == stopped
        task.cancel()
        await asyncio.gather(task, return_exceptions=True)

    asyncio.run(main())


@pytest.mark.parametrize("drop_fraction", [0.0, 0.3, 1.0])
def test_drop_fraction_drops_frames(drop_fraction: float) -> None:
    async def main() -> None:
        frames: Frames = []
        bench, sim = unit(frames, drop_fraction)
        link = bench.imu(1)
        await link.connect()
        await link.start(100.0)
        await asyncio.sleep(0.1)
        block = await link.read_block(1.0)
        sim.send_block(block)
        sent, n = len(frames), 3 * len(block)
        sigma = math.sqrt(n * drop_fraction * (1.0 - drop_fraction))
        assert abs(sent - n * (1.0 - drop_fraction)) <= 5.0 * sigma

    asyncio.run(main())


def test_rejects_bad_settings() -> None:
    bench = SimBench(SITE, imus={1: ImuTruth.random(101, "not-hex!")})
    with pytest.raises(ValueError, match="drop_fraction"):
        CanImuSimulator(bench.imu(1), NODE, lambda i, d: None, drop_fraction=1.5)

    async def main() -> None:
        sim = CanImuSimulator(bench.imu(1), NODE, lambda i, d: None)
        with pytest.raises(ValueError, match="8 hex digits"):
            await sim.run()

    asyncio.run(main())
