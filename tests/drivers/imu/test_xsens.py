"""XsensImu against a scripted Xbus peer on 127.0.0.1: handshake bytes, stream, failures."""

import asyncio
import time

import numpy as np
import pytest

from tests.support.transcript import Peer, Script, Stream
from turncal.drivers.imu.base import Imu, ImuError, ImuTimeout, SampleBlock
from turncal.drivers.imu.mtdata2 import TIME_MODULUS, encode_mtdata2
from turncal.drivers.imu.xsens import XsensImu

GO_TO_CONFIG = bytes.fromhex("fa ff 30 00 d1")
GO_TO_CONFIG_ACK = bytes.fromhex("fa ff 31 00 d0")
REQ_DID = bytes.fromhex("fa ff 00 00 01")
DEVICE_ID = bytes.fromhex("fa ff 01 04 03 88 a1 f2 de")  # DeviceID 0x0388A1F2
OUTPUTS_100HZ = bytes.fromhex("10 20 ff ff 10 60 ff ff 08 10 00 64 40 20 00 64 80 20 00 64")
# FF+C0+14 + sum(OUTPUTS_100HZ) = 0x1D3 + 0x6E0 = 0x8B3 -> CS = 0x100 - 0xB3 = 0x4D
SET_OUTPUTS = bytes.fromhex("fa ff c0 14") + OUTPUTS_100HZ + b"\x4d"
SET_OUTPUTS_ACK = bytes.fromhex("fa ff c1 14") + OUTPUTS_100HZ + b"\x4c"
GO_TO_MEASUREMENT = bytes.fromhex("fa ff 10 00 f1")
GO_TO_MEASUREMENT_ACK = bytes.fromhex("fa ff 11 00 f0")
ERROR_INVALID_PARAMETER = bytes.fromhex("fa ff 42 01 21 9d")
CONFIGURE: Script = [(GO_TO_CONFIG, GO_TO_CONFIG_ACK), (SET_OUTPUTS, SET_OUTPUTS_ACK)]
FIRST_COUNTER = 65533


def frames(counters: list[int]) -> bytes:
    """MTData2 frames; SampleTimeFine = 100 ticks per counter step, wrapping its u32."""
    index = np.array(counters) - FIRST_COUNTER
    return encode_mtdata2(
        np.array(counters) % 65536,
        (TIME_MODULUS - 250 + 100 * index) % TIME_MODULUS,
        20.0 + index,
        np.stack([index, -index, np.full(len(index), 9.8125)], axis=1),
        np.stack([index / 4, index / 8, -index / 16], axis=1),
    )


def xbus(received: bytes) -> int | None:
    """Xbus framing: FA FF MID LEN, LEN data bytes, the checksum (standard length)."""
    return 5 + received[3] if len(received) >= 4 else None


async def read_samples(imu: Imu, n: int) -> list[SampleBlock]:
    blocks: list[SampleBlock] = []
    while sum(map(len, blocks)) < n:
        blocks.append(await imu.read_block(2.0))
    return blocks


def test_handshake_stream_and_stop() -> None:
    corrupted = bytearray(frames([65538]))
    corrupted[30] ^= 0x01
    script: Script = [
        (GO_TO_CONFIG, GO_TO_CONFIG_ACK),
        (REQ_DID, DEVICE_ID),
        *CONFIGURE,
        (GO_TO_MEASUREMENT, GO_TO_MEASUREMENT_ACK + frames([65533, 65534, 65535])),
        (GO_TO_CONFIG, GO_TO_CONFIG_ACK),
    ]

    async def scenario() -> None:
        async with Peer(script, framing=xbus) as peer:
            imu = XsensImu(peer.url, timeout_s=2.0)
            assert isinstance(imu, Imu)
            await imu.connect()
            info = await imu.identify()
            assert (info.serial, info.model) == ("0388A1F2", "Xsens MTi")
            started = time.monotonic()
            await imu.start(100.0)
            first = await read_samples(imu, 3)
            await peer.send(frames([65536, 65537]) + corrupted + frames([65539, 65542]))
            second = await read_samples(imu, 4)
            await imu.stop()
            await imu.close()

        blocks = first + second
        counter = np.concatenate([b.counter for b in blocks])
        np.testing.assert_array_equal(counter, [65533, 65534, 65535, 65536, 65537, 65539, 65542])
        assert counter.dtype == np.int64
        index = counter - FIRST_COUNTER
        sample_time = np.concatenate([b.sample_time_s for b in blocks])
        np.testing.assert_allclose(sample_time, (TIME_MODULUS - 250 + 100 * index) / 1e4)
        force = np.concatenate([b.specific_force for b in blocks])
        np.testing.assert_array_equal(force[:, 0], index)
        np.testing.assert_array_equal(force[:, 2], 9.8125)
        rate = np.concatenate([b.angular_rate for b in blocks])
        np.testing.assert_array_equal(rate[:, 2], -index / 16)
        np.testing.assert_array_equal(np.concatenate([b.temperature_c for b in blocks]), 20 + index)
        host = np.concatenate([b.host_time_s for b in blocks])
        assert np.all(np.diff(host) >= 0) and started <= host[0] and host[-1] <= time.monotonic()
        assert sum(b.lost_samples for b in blocks) == 3  # 65538 (corrupted), 65540, 65541
        assert sum(b.rejected_frames for b in blocks) == 1
        assert all(b.lost_samples == b.rejected_frames == 0 for b in first)

    asyncio.run(scenario())


def test_stop_finds_its_ack_behind_a_continuous_stream() -> None:
    def measuring(k: int) -> bytes:  # the ack, then one frame every 10 ms until GoToConfig
        return (b"" if k else GO_TO_MEASUREMENT_ACK) + frames([FIRST_COUNTER + k])

    script: Script = [
        *CONFIGURE,
        (GO_TO_MEASUREMENT, Stream(measuring, period_s=0.01)),
        (GO_TO_CONFIG, GO_TO_CONFIG_ACK),
    ]

    async def scenario() -> None:
        async with Peer(script, framing=xbus) as peer:
            imu = XsensImu(peer.url, timeout_s=2.0)
            await imu.connect()
            await imu.start(100.0)
            blocks = await read_samples(imu, 20)
            await imu.stop()
            await imu.close()

        counter = np.concatenate([b.counter for b in blocks])
        np.testing.assert_array_equal(counter, FIRST_COUNTER + np.arange(len(counter)))
        assert sum(b.lost_samples for b in blocks) == sum(b.rejected_frames for b in blocks) == 0

    asyncio.run(scenario())


def test_device_error_fails_start_with_the_step_and_code() -> None:
    script: Script = [(GO_TO_CONFIG, GO_TO_CONFIG_ACK), (SET_OUTPUTS, ERROR_INVALID_PARAMETER)]

    async def scenario() -> None:
        async with Peer(script, framing=xbus) as peer:
            imu = XsensImu(peer.url)
            await imu.connect()
            with pytest.raises(
                ImuError, match=r"SetOutputConfiguration refused: Error 0x21 \(invalid parameter\)"
            ):
                await imu.start(100.0)
            await imu.close()

    asyncio.run(scenario())


def test_silent_device_times_out() -> None:
    async def scenario() -> None:
        async with Peer([(GO_TO_CONFIG, None)], framing=xbus) as peer:
            imu = XsensImu(peer.url, timeout_s=0.2)
            await imu.connect()
            with pytest.raises(ImuTimeout, match=r"GoToConfig: no reply 0x31 within 0\.2 s"):
                await imu.identify()
            await imu.close()
        streams_nothing: Script = [*CONFIGURE, (GO_TO_MEASUREMENT, GO_TO_MEASUREMENT_ACK)]
        async with Peer(streams_nothing, framing=xbus) as peer:
            imu = XsensImu(peer.url, timeout_s=0.2)
            await imu.connect()
            await imu.start(100.0)
            with pytest.raises(ImuTimeout, match=r"no MTData2 sample within 0\.2 s"):
                await imu.read_block(0.2)
            await imu.close()

    asyncio.run(scenario())


def test_peer_closed_is_an_imu_error() -> None:
    script: Script = [*CONFIGURE, (GO_TO_MEASUREMENT, GO_TO_MEASUREMENT_ACK + frames([1, 2]))]

    async def scenario() -> None:
        async with Peer(script, framing=xbus, close_at_end=True) as peer:
            imu = XsensImu(peer.url)
            await imu.connect()
            await imu.start(100.0)
            with pytest.raises(ImuError, match="link lost") as caught:
                for _ in range(10):
                    await imu.read_block(2.0)
            assert not isinstance(caught.value, ImuTimeout)
            await imu.close()

    asyncio.run(scenario())
