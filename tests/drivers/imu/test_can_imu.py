"""CanImu: DBC requirements, decoding of hand-built frames, and the simulator on a virtual bus."""

import asyncio
import contextlib
import itertools
import math
from collections.abc import Awaitable, Callable
from pathlib import Path

import can
import numpy as np
import pytest

from turncal.drivers.imu.base import Imu, ImuError, ImuTimeout, SampleBlock
from turncal.drivers.imu.can_compensation import CompensatedCanImu, can_imu_unit
from turncal.drivers.imu.can_imu import DEFAULT_DBC, CanImu, FrameAssembler, load_imu_dbc
from turncal.drivers.imu.compensation import CompensatedImu, Compensation
from turncal.drivers.sim.bench import SimBench
from turncal.drivers.sim.can_imu_server import CanImuSimulator
from turncal.drivers.sim.imu_model import ImuTruth, Site, true_inputs

SITE = Site(latitude_deg=44.82, gravity_m_s2=9.80605)
SERIAL = "0388A1F2"
NODE = 3
SPEED = 50.0
TIMEOUT_S = 1.0
G = 9.80665
ACCEL_ID, GYRO_ID, TIME_ID, IDENTITY_ID, COMMAND_ID = (0x100 + 0x10 * k + NODE for k in range(5))
_channels = itertools.count()

Body = Callable[[SimBench, CanImuSimulator, CanImu], Awaitable[None]]


def pack(fields: list[tuple[int, int, int]]) -> bytes:
    """Eight bytes of little-endian (Intel) fields (raw value, start bit, bits)."""
    word = 0
    for raw, start, bits in fields:
        word |= (raw & ((1 << bits) - 1)) << start
    return word.to_bytes(8, "little")


def triad_frame(xyz: tuple[int, int, int], sequence: int) -> bytes:
    """An Accel or Gyro frame: three 20-bit raw values, then the 4-bit sequence."""
    return pack([(xyz[0], 0, 20), (xyz[1], 20, 20), (xyz[2], 40, 20), (sequence, 60, 4)])


def time_frame(counter: int, ticks: int, temperature_raw: int) -> bytes:
    return pack([(counter, 0, 32), (ticks, 32, 20), (temperature_raw, 52, 12)])


def sample_frames(counter: int, ticks: int) -> list[tuple[int, bytes]]:
    """The three frames of a sample with fixed sensor values (raw 1000 / -2000 / 3000)."""
    sequence = counter % 16
    return [
        (ACCEL_ID, triad_frame((1000, -2000, 3000), sequence)),
        (GYRO_ID, triad_frame((1000, -2000, 3000), sequence)),
        (TIME_ID, time_frame(counter, ticks, 700)),
    ]


def new_channel() -> str:
    return f"can-imu-test-{next(_channels)}"


def run(body: Body, drop_fraction: float = 0.0) -> None:
    """A bench IMU behind the simulator and a CanImu, on a fresh virtual channel."""

    async def main() -> None:
        bench = SimBench(SITE, imus={1: ImuTruth.random(101, SERIAL)}, speed=SPEED, seed=5)
        channel = new_channel()
        unit_bus = can.Bus(interface="virtual", channel=channel)

        def send(frame_id: int, data: bytes) -> None:
            unit_bus.send(can.Message(arbitration_id=frame_id, data=data, is_extended_id=False))

        sim = CanImuSimulator(bench.imu(1), NODE, send, drop_fraction=drop_fraction, seed=9)
        notifier = can.Notifier(unit_bus, [lambda m: sim.receive(m.arbitration_id, m.data)])
        unit = asyncio.create_task(sim.run())
        imu = can_imu_unit(f"virtual://{channel}", NODE, TIMEOUT_S)
        await imu.connect()
        try:
            await asyncio.wait_for(body(bench, sim, imu), 10.0)
        finally:
            await imu.close()
            unit.cancel()
            await asyncio.gather(unit, return_exceptions=True)
            notifier.stop()
            unit_bus.shutdown()

    asyncio.run(main())


async def collect(imu: CanImu, n: int) -> list[SampleBlock]:
    blocks, count = [], 0
    while count < n:
        block = await imu.read_block(TIMEOUT_S)
        blocks.append(block)
        count += len(block)
    return blocks


def joined(blocks: list[SampleBlock], name: str) -> np.ndarray:
    return np.concatenate([getattr(block, name) for block in blocks])


# ------------------------------------------------------------------ the DBC
def test_dbc_resolution_and_range_meet_the_sensor_requirements() -> None:
    # Requirements: ranges +-4 g and +-10 rad/s; quantisation (LSB / sqrt(12)) at most a
    # tenth of the per-sample noise (accel 1e-3 m/s^2, gyro 1e-4 rad/s at 100 Hz).
    dbc = load_imu_dbc()
    for message, axes, full_scale, noise in (
        ("Accel", ("AccelX", "AccelY", "AccelZ"), 4.0 * G, 1e-3),
        ("Gyro", ("GyroX", "GyroY", "GyroZ"), 10.0, 1e-4),
    ):
        for name in axes:
            signal = dbc.message(message).get_signal_by_name(name)
            assert signal.is_signed and signal.offset == 0
            raw_low, raw_high = -(1 << (signal.length - 1)), (1 << (signal.length - 1)) - 1
            assert raw_low * signal.scale <= -full_scale and raw_high * signal.scale >= full_scale
            assert signal.minimum <= -full_scale and signal.maximum >= full_scale
            assert signal.scale / math.sqrt(12.0) <= noise / 10.0
    for message in ("Accel", "Gyro", "Time", "Identity", "Command"):
        assert dbc.message(message).length == 8
        assert not dbc.message(message).is_extended_frame
    assert dbc.node_count == 16


def test_missing_signal_or_message_is_named(tmp_path: Path) -> None:
    text = DEFAULT_DBC.read_text()
    no_gyro_z = tmp_path / "no-gyro-z.dbc"
    no_gyro_z.write_text("\n".join(line for line in text.splitlines() if "SG_ GyroZ" not in line))
    with pytest.raises(ImuError, match=r"message 'Gyro' has no signal 'GyroZ'"):
        CanImu("virtual://unused", 0, TIMEOUT_S, str(no_gyro_z))
    no_identity = tmp_path / "no-identity.dbc"
    no_identity.write_text(text.replace("Identity", "Ident"))
    with pytest.raises(ImuError, match=r"no message 'Identity'"):
        load_imu_dbc(str(no_identity))
    with pytest.raises(ImuError, match=r"node 16 out of range 0\.\.15"):
        CanImu("virtual://unused", 16, TIMEOUT_S)


# ---------------------------------------------------------- hand-built frames
def test_hand_built_frames_decode_within_one_lsb() -> None:
    dbc = load_imu_dbc()
    assembler = FrameAssembler(dbc, NODE)
    accel = (12345, -98066, 524287)  # x 1.2345, y -9.8066, z +52.4287 m/s^2
    gyro = (-524288, 1, 36652)  # x -10.48576, y 2e-5, z 0.73304 rad/s
    frames = [
        (TIME_ID, time_frame(0x89ABCDEF, 0xFFFFF, -1)),  # -0.05 degC
        (ACCEL_ID, triad_frame(accel, 0xF)),  # 0x89ABCDEF mod 16 = 15
        (GYRO_ID, triad_frame(gyro, 0xF)),
    ]
    completed = [
        assembler.feed(frame_id, data, 5.0 + k) for k, (frame_id, data) in enumerate(frames)
    ]
    assert completed == [False, False, True]
    got = assembler.take()
    assert got.counter.tolist() == [0x89ABCDEF] and got.ticks.tolist() == [0xFFFFF]
    np.testing.assert_allclose(got.specific_force[0], np.array(accel) * 1e-4, rtol=0, atol=1e-4)
    np.testing.assert_allclose(got.angular_rate[0], np.array(gyro) * 2e-5, rtol=0, atol=2e-5)
    assert abs(got.temperature_c[0] + 0.05) < 0.05
    assert got.host_time_s.tolist() == [7.0]  # the frame that completed it
    assert got.rejected_frames == 0


def test_wrong_length_rejected_other_ids_ignored_incomplete_samples_counted() -> None:
    assembler = FrameAssembler(load_imu_dbc(), NODE)
    accel, _, time = sample_frames(4, 400)
    assembler.feed(ACCEL_ID, accel[1][:7], 0.0)  # short frame: rejected
    assembler.feed(ACCEL_ID + 1, accel[1], 0.0)  # the unit at node 4: not ours
    assembler.feed(0x7FF, b"", 0.0)
    for frame_id, data in (accel, time):  # its Gyro frame is lost
        assembler.feed(frame_id, data, 0.0)
    for frame_id, data in sample_frames(20, 2000):  # same sequence (4): drops the partial one
        assembler.feed(frame_id, data, 0.0)
    got = assembler.take()
    assert got.counter.tolist() == [20]
    assert got.rejected_frames == 1 + 2
    assert assembler.take().rejected_frames == 0


def test_counter_gaps_and_wraps_over_a_virtual_bus() -> None:
    async def main() -> None:
        channel = new_channel()
        unit_bus = can.Bus(interface="virtual", channel=channel)
        imu = can_imu_unit(f"virtual://{channel}", NODE, TIMEOUT_S)
        await imu.connect()
        await imu.start(100.0)  # 100 ticks of 100 us per sample
        first = (1 << 32) - 3
        counters = [first + k for k in range(10)] + [first + k for k in range(15, 20)]
        for counter in counters:
            for frame_id, data in sample_frames(counter % (1 << 32), (counter * 100) % (1 << 20)):
                unit_bus.send(can.Message(arbitration_id=frame_id, data=data, is_extended_id=False))
        blocks = await collect(imu, len(counters))
        assert joined(blocks, "counter").tolist() == counters
        assert sum(block.lost_samples for block in blocks) == 5
        first_ticks = (first * 100) % (1 << 20)  # the stream's time starts at its raw value
        expected_ticks = first_ticks + (np.array(counters) - first) * 100
        times = joined(blocks, "sample_time_s")
        np.testing.assert_allclose(times, expected_ticks * 1e-4, rtol=0, atol=1e-9)
        # a gap longer than one wrap of the time field (2^20 ticks = 104.8576 s)
        later = counters[-1] + 20_000
        for frame_id, data in sample_frames(later % (1 << 32), (later * 100) % (1 << 20)):
            unit_bus.send(can.Message(arbitration_id=frame_id, data=data, is_extended_id=False))
        block = await imu.read_block(TIMEOUT_S)
        assert block.counter.tolist() == [later] and block.lost_samples == 19_999
        later_ticks = first_ticks + (later - first) * 100
        assert block.sample_time_s[0] == pytest.approx(later_ticks * 1e-4, abs=1e-9)
        await imu.close()
        unit_bus.shutdown()

    asyncio.run(main())


# ------------------------------------------------------------- the simulator
def test_the_compensation_is_read_written_saved_and_applied() -> None:
    """The shipped DBC's unit takes a compensation: identity at first; a gyro bias of
    0.1 rad/s on x written value by value, echoed, saved; the stream then carries it."""

    async def body(bench: SimBench, sim: CanImuSimulator, imu: CanImu) -> None:
        assert isinstance(imu, CompensatedCanImu) and isinstance(imu, CompensatedImu)
        assert (await imu.read_compensation("gyro")).is_identity()
        await imu.start(100.0)
        before = joined(await collect(imu, 200), "angular_rate")
        await imu.stop()
        offset = Compensation.of_values([1, 0, 0, 0, 1, 0, 0, 0, 1, 0.1, 0, 0])
        await imu.write_compensation("gyro", offset)
        assert sim.memory.saved["gyro"].is_identity() and sim.memory.writes == 12
        await imu.save_compensation()
        assert sim.memory.saved["gyro"].largest_difference(offset) < 1e-7
        assert (await imu.read_compensation("gyro")).largest_difference(offset) < 1e-7
        assert (await imu.read_compensation("accel")).is_identity()
        await imu.start(100.0)
        after = joined(await collect(imu, 200), "angular_rate")
        shift = after.mean(axis=0) - before.mean(axis=0)
        np.testing.assert_allclose(shift, [-0.1, 0.0, 0.0], atol=1e-3)  # noise: ~1e-5

    run(body)


def test_identify_gives_the_units_serial() -> None:
    async def body(bench: SimBench, sim: CanImuSimulator, imu: CanImu) -> None:
        assert isinstance(imu, Imu)
        info = await imu.identify()
        assert (info.serial, info.model, info.firmware) == (SERIAL, "TurncalImu", "1.0.0")

    run(body)


def test_stream_at_100_hz_matches_the_bench_truth() -> None:
    async def body(bench: SimBench, sim: CanImuSimulator, imu: CanImu) -> None:
        await imu.start(100.0)
        blocks = await collect(imu, 400)
        counter = joined(blocks, "counter")
        assert np.all(np.diff(counter) == 1)
        assert sum(b.lost_samples for b in blocks) == sum(b.rejected_frames for b in blocks) == 0
        sample_time = joined(blocks, "sample_time_s")
        np.testing.assert_allclose(np.diff(sample_time), 0.01, rtol=0, atol=1e-9)
        host = joined(blocks, "host_time_s")
        assert np.all(np.diff(host) >= 0)
        truth = bench.truth(1)
        inputs = true_inputs(SITE, bench.geometry, bench.gimbal_deg, truth.true_time_s(sample_time))
        n = counter.size
        span_s = float(sample_time[-1] - sample_time[0])
        for triad, measured, x, bias, K, density, walk, tempco, lsb in (
            ("accel", "specific_force", inputs.specific_force, truth.accel_bias, truth.accel_K,
             truth.accel_noise_density, truth.accel_bias_walk, truth.thermal.accel_bias[0], 1e-4),
            ("gyro", "angular_rate", inputs.angular_rate, truth.gyro_bias, truth.gyro_K,
             truth.gyro_noise_density, truth.gyro_bias_walk, truth.thermal.gyro_bias[0], 2e-5),
        ):  # fmt: skip
            expected = (x @ K.T).mean(axis=0) + bias
            sigma = density * math.sqrt(100.0) / math.sqrt(n)
            slack = 5.0 * walk * math.sqrt(span_s + 1.0) + truth.temperature_drift_c * tempco
            bound = 5.0 * sigma + slack + lsb / 2.0
            error = joined(blocks, measured).mean(axis=0) - expected
            assert np.all(np.abs(error) < bound), (triad, error, bound)
        temperature = joined(blocks, "temperature_c")
        assert np.all(np.abs(temperature - truth.temperature_c) <= truth.temperature_drift_c + 0.05)
        await imu.stop()

    run(body)


def test_dropped_frames_are_counted_as_rejected_and_lost() -> None:
    async def body(bench: SimBench, sim: CanImuSimulator, imu: CanImu) -> None:
        sent: dict[int, tuple[np.ndarray, np.ndarray]] = {}
        send_block = sim.send_block

        def recording(block: SampleBlock) -> None:
            for k, count in enumerate(block.counter):
                sent[int(count)] = (block.specific_force[k], block.angular_rate[k])
            send_block(block)

        sim.send_block = recording  # type: ignore[method-assign]
        await imu.start(100.0)
        blocks = await collect(imu, 300)
        counter = joined(blocks, "counter")
        lost = sum(block.lost_samples for block in blocks)
        rejected = sum(block.rejected_frames for block in blocks)
        assert np.all(np.diff(counter) >= 1)
        assert counter.size + lost == counter[-1] - counter[0] + 1
        assert lost > 0 and rejected > 0
        assert rejected <= 2 * lost + 2  # the frames of incomplete samples
        # Every delivered sample carries its own frames, never those of another sample.
        force, rate = joined(blocks, "specific_force"), joined(blocks, "angular_rate")
        for k, count in enumerate(counter):
            true_force, true_rate = sent[int(count)]
            assert np.all(np.abs(force[k] - true_force) <= 1e-4), count
            assert np.all(np.abs(rate[k] - true_rate) <= 2e-5), count

    run(body, drop_fraction=0.1)


def test_silent_unit_times_out_and_dead_bus_raises() -> None:
    async def body(bench: SimBench, sim: CanImuSimulator, imu: CanImu) -> None:
        with pytest.raises(ImuTimeout, match=r"node 3: no complete sample within 0\.2 s"):
            await imu.read_block(0.2)
        await imu.start(100.0)
        await imu.read_block(TIMEOUT_S)
        await imu.stop()
        await asyncio.sleep(0.05)
        with contextlib.suppress(ImuTimeout):  # whatever was under way when it stopped
            await imu.read_block(0.0)
        with pytest.raises(ImuTimeout):
            await imu.read_block(0.2)
        with pytest.raises(ImuError, match=r"not a whole number in 1\.\.1000"):
            await imu.start(0.5)
        bus = imu._bus  # the adapter goes away under the driver
        assert bus is not None
        bus.shutdown()
        with pytest.raises(ImuError, match="bus failed"):
            await imu.read_block(TIMEOUT_S)

    run(body)


def test_identify_times_out_without_a_unit() -> None:
    async def main() -> None:
        imu = CanImu(f"virtual://{new_channel()}", NODE, 0.2)
        await imu.connect()
        with pytest.raises(ImuTimeout, match=r"no Identity within 0\.2 s"):
            await imu.identify()
        await imu.close()
        with pytest.raises(ImuError, match="not connected"):
            await imu.start(100.0)

    asyncio.run(main())
