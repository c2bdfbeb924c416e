"""VectorNavImu against a scripted loopback TCP peer that checks the exact command bytes."""

import asyncio
import contextlib
from collections.abc import AsyncIterator, Awaitable, Callable
from functools import reduce

import numpy as np
import pytest

from tests.support.transcript import Peer, Script, Stream
from turncal.drivers.imu.base import Imu, ImuError, ImuTimeout, SampleBlock
from turncal.drivers.imu.compensation import Compensation
from turncal.drivers.imu.vectornav import VectorNavImu
from turncal.drivers.imu.vnbinary import encode_packets

RRG_MODEL = b"$VNRRG,01*72\r\n"
RRG_SERIAL = b"$VNRRG,03*70\r\n"
RRG_FIRMWARE = b"$VNRRG,04*77\r\n"
START_200HZ = b"$VNWRG,75,1,4,05,0001,0610*5E\r\n"
STOP_200HZ = b"$VNWRG,75,0,4,05,0001,0610*5F\r\n"


def reply(body: str) -> bytes:
    """A device reply with its XOR checksum, computed here independently of the driver."""
    checksum = reduce(lambda acc, char: acc ^ char, body.encode(), 0)
    return f"${body}*{checksum:02X}\r\n".encode()


def packets_200hz(ticks: list[int]) -> bytes:
    """Packets at 200 Hz sample ticks: TimeStartup = tick x 5 ms; accel x = tick."""
    n = len(ticks)
    accel = np.zeros((n, 3))
    accel[:, 0] = ticks
    times = np.array(ticks, dtype=np.uint64) * 5_000_000
    return encode_packets(times, np.full(n, 21.0), accel, np.full((n, 3), 0.01))


STARTED = reply("VNWRG,75,1,4,05,0001,0610")
STOPPED = reply("VNWRG,75,0,4,05,0001,0610")


@contextlib.asynccontextmanager
async def connected(
    script: Script, timeout_s: float = 1.0, *, close_at_end: bool = False
) -> AsyncIterator[VectorNavImu]:
    """A VectorNavImu connected to a peer playing ``script``, closed before the peer checks."""
    async with Peer(script, close_at_end=close_at_end) as peer:
        imu = VectorNavImu(peer.url, timeout_s=timeout_s)
        await imu.connect()
        try:
            yield imu
        finally:
            await imu.close()


def run(scenario: Callable[[], Awaitable[None]]) -> None:
    asyncio.run(asyncio.wait_for(scenario(), 4.0))


def test_identify_start_stream_and_stop() -> None:
    corrupted = bytearray(packets_200hz([1006]))
    corrupted[10] ^= 0xFF
    stream = (
        packets_200hz([3, 4])  # still streaming from before: precedes the echo, dropped
        + STARTED
        + packets_200hz([1000, 1001, 1002, 1003])
        + b"\x00garbage\xfa"
        + packets_200hz([1004, 1005])
        + bytes(corrupted)
        + packets_200hz([1007, 1008, 1009])  # 1006 rejected: lost too
        + packets_200hz([1011, 1012])  # 1010 never sent
    )
    script: Script = [
        (RRG_MODEL, reply("VNRRG,01,VN-100T-CR")),
        (RRG_SERIAL, reply("VNRRG,03,0100012345")),
        (RRG_FIRMWARE, reply("VNRRG,04,2.1.0.0")),
        (START_200HZ, stream),
        (STOP_200HZ, STOPPED),
    ]

    async def scenario() -> None:
        async with connected(script) as imu:
            assert isinstance(imu, Imu)
            info = await imu.identify()
            assert (info.serial, info.model, info.firmware) == (
                "0100012345",
                "VN-100T-CR",
                "2.1.0.0",
            )
            with pytest.raises(ImuError, match="rate 300 Hz is not 800 Hz / an integer"):
                await imu.start(300.0)
            await imu.start(200.0)
            blocks: list[SampleBlock] = []
            while sum(len(block) for block in blocks) < 11:
                blocks.append(await imu.read_block(1.0))
            await imu.stop()

        counter = np.concatenate([block.counter for block in blocks])
        expected = [*range(1000, 1006), 1007, 1008, 1009, 1011, 1012]
        assert counter.dtype == np.int64 and counter.tolist() == expected
        sample_time = np.concatenate([block.sample_time_s for block in blocks])
        np.testing.assert_allclose(sample_time, np.array(expected) * 0.005)
        force = np.concatenate([block.specific_force for block in blocks])
        assert force[:, 0].tolist() == expected
        assert all(block.temperature_c.tolist() == [21.0] * len(block) for block in blocks)
        assert sum(block.lost_samples for block in blocks) == 2
        assert sum(block.rejected_frames for block in blocks) == 1
        assert all(np.all(np.diff(block.host_time_s) >= 0) for block in blocks)

    run(scenario)


def test_stop_finds_its_echo_behind_a_continuous_stream() -> None:
    def streaming(k: int) -> bytes:  # the echo, then one packet every 5 ms until told to stop
        return (b"" if k else STARTED) + packets_200hz([1000 + k])

    script: Script = [(START_200HZ, Stream(streaming, period_s=0.005)), (STOP_200HZ, STOPPED)]

    async def scenario() -> None:
        async with connected(script) as imu:
            await imu.start(200.0)
            blocks: list[SampleBlock] = []
            while sum(len(block) for block in blocks) < 20:
                blocks.append(await imu.read_block(1.0))
            await imu.stop()

        counter = np.concatenate([block.counter for block in blocks])
        assert counter.tolist() == list(range(1000, 1000 + len(counter)))
        assert sum(block.lost_samples for block in blocks) == 0
        assert sum(block.rejected_frames for block in blocks) == 0

    run(scenario)


def test_vnerr_reply_names_command_and_code() -> None:
    async def scenario() -> None:
        async with connected([(RRG_MODEL, reply("VNERR,04"))]) as imu:
            with pytest.raises(ImuError, match=r"rejected \$VNRRG,01: error 04"):
                await imu.identify()

    run(scenario)


def test_silent_device_times_out_naming_what_was_awaited() -> None:
    async def scenario() -> None:
        script: Script = [(RRG_MODEL, None), (START_200HZ, STARTED)]
        async with connected(script, timeout_s=0.2) as imu:
            with pytest.raises(ImuTimeout, match=r"reply to \$VNRRG,01 within 0\.2 s"):
                await imu.identify()
            await imu.start(200.0)
            with pytest.raises(ImuTimeout, match=r"binary packet within 0\.1 s"):
                await imu.read_block(0.1)

    run(scenario)


def test_peer_closed_is_an_imu_error() -> None:
    async def scenario() -> None:
        async with connected([(START_200HZ, STARTED)], close_at_end=True) as imu:
            await imu.start(200.0)
            with pytest.raises(ImuError, match="link lost") as caught:
                await imu.read_block(1.0)
            assert not isinstance(caught.value, ImuTimeout)

    run(scenario)


def test_unreachable_device_is_an_imu_error() -> None:
    async def scenario() -> None:
        with pytest.raises(ImuError, match=r"cannot open socket://127\.0\.0\.1:1"):
            await VectorNavImu("socket://127.0.0.1:1").connect()

    run(scenario)


def test_compensation_registers_are_read_written_and_saved() -> None:
    """Register 25 read as 12 values in the device's own %+.6E form; register 84 written
    with the values in register order and echoed; $VNWNV answered by its echo."""
    identity = ",".join(f"{v:+.6E}" for v in (1, 0, 0, 0, 1, 0, 0, 0, 1, 0, 0, 0))
    written = (1.0002, 0.001, 0.0, -0.001, 0.9998, 0.0, 0.0, 0.0, 1.0, 0.01, -0.02, 0.005)
    body = "VNWRG,84," + ",".join(f"{v:.9g}" for v in written)
    echo = "VNWRG,84," + ",".join(f"{v:+.6E}" for v in written)
    script: Script = [
        (reply("VNRRG,25"), reply(f"VNRRG,25,{identity}")),
        (reply(body), reply(echo)),
        (reply("VNWNV"), reply("VNWNV")),
    ]

    async def scenario() -> None:
        async with connected(script) as imu:
            assert (await imu.read_compensation("accel")).is_identity()
            await imu.write_compensation("gyro", Compensation.of_values(written))
            await imu.save_compensation()

    run(scenario)


def test_a_compensation_echo_that_differs_is_an_error() -> None:
    written = (1.0, 0, 0, 0, 1.0, 0, 0, 0, 1.0, 0.5, 0, 0)
    body = "VNWRG,25," + ",".join(f"{v:.9g}" for v in written)
    echo = "VNWRG,25," + ",".join(f"{v:+.6E}" for v in (1, 0, 0, 0, 1, 0, 0, 0, 1, 0, 0, 0))
    truncated = "VNRRG,84,1,0,0"

    async def scenario() -> None:
        async with connected(
            [(reply(body), reply(echo)), (reply("VNRRG,84"), reply(truncated))]
        ) as imu:
            with pytest.raises(ImuError, match="register 25 was echoed as"):
                await imu.write_compensation("accel", Compensation.of_values(written))
            with pytest.raises(ImuError, match="register 84 is '1,0,0', not 12 finite numbers"):
                await imu.read_compensation("gyro")

    run(scenario)
