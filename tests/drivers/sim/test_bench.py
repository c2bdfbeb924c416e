"""SimBench with its in-process adapters: limits, interlock, link faults, IMU streaming."""

from __future__ import annotations

import asyncio
import math
import time

import numpy as np
import pytest

from turncal.drivers.imu import Imu, ImuError, ImuTimeout, SampleBlock
from turncal.drivers.sim.axis import AxisLimits
from turncal.drivers.sim.bench import SimBench, SimImuLink, SimTurntable
from turncal.drivers.sim.imu_model import EARTH_RATE_RAD_S, ImuTruth, SimGeometry, Site
from turncal.drivers.turntable import (
    CommandRejected,
    InterlockFault,
    Turntable,
    TurntableError,
    TurntableTimeout,
)

SITE = Site(latitude_deg=44.82, gravity_m_s2=9.80605)
CONTINUOUS = AxisLimits(rate_max_deg_s=300.0, accel_max_deg_s2=200.0)
BOUNDED = AxisLimits(300.0, 200.0, position_min_deg=-100.0, position_max_deg=100.0)
SPEED = 500.0


def make_bench(geometry: SimGeometry | None = None) -> SimBench:
    return SimBench(
        SITE,
        geometry=geometry,
        limits=(CONTINUOUS, BOUNDED, CONTINUOUS),
        imus={1: ImuTruth.random(101, "0388A1F2"), 2: ImuTruth.random(102, "0388A1F3")},
        speed=SPEED,
        seed=7,
    )


async def ready_table(bench: SimBench, timeout_s: float = 1.0) -> SimTurntable:
    table = bench.turntable(timeout_s)
    await table.connect()
    await table.close_interlock()
    return table


async def wait_until_complete(table: SimTurntable) -> None:
    for _ in range(20_000):
        if (await table.status()).profiles_complete:
            return
        await asyncio.sleep(0.0005)
    raise AssertionError("profile did not complete")


async def sim_sleep(bench: SimBench, sim_s: float) -> None:
    await asyncio.sleep(bench.clock.wall_s(sim_s))


def test_adapters_implement_the_protocols() -> None:
    bench = make_bench()
    assert isinstance(bench.turntable(), Turntable)
    assert isinstance(bench.imu(1), Imu)
    assert bench.imu(1) is bench.imu(1)
    assert bench.slots == (1, 2)


def test_move_to_reaches_the_demand_and_wraps_continuous_axes() -> None:
    async def scenario() -> None:
        bench = make_bench()
        table = await ready_table(bench)
        await table.move_to([370.0, 50.0, -30.0])
        move = bench.commands[-1]
        assert (move.name, move.args, move.accepted) == ("move_to", (370.0, 50.0, -30.0), True)
        await wait_until_complete(table)
        await sim_sleep(bench, 1.5)  # let the settle oscillation die out
        before = time.monotonic()
        reading = await table.read_axes()
        after = time.monotonic()
        assert before <= reading.host_time_s <= after
        np.testing.assert_allclose(reading.position_deg, (10.0, 50.0, 330.0), atol=2e-5)
        np.testing.assert_allclose(reading.rate_deg_s, 0.0, atol=2e-5)
        status = await table.status()
        assert status.mode == ("position", "position", "position")
        assert status.interlock_closed and not status.interlock_fault

    asyncio.run(scenario())


def test_out_of_limit_commands_are_rejected_and_nothing_moves() -> None:
    async def scenario() -> None:
        bench = make_bench()
        table = await ready_table(bench)
        with pytest.raises(CommandRejected, match=r"middle.*120"):
            await table.move_to([10.0, 120.0, 0.0])
        with pytest.raises(CommandRejected, match=r"outer.*400"):
            await table.run_at([400.0, 0.0, 0.0])
        with pytest.raises(CommandRejected, match="middle"):
            await table.run_at([0.0, 5.0, 0.0])  # rate mode on the bounded axis
        with pytest.raises(CommandRejected, match="3 values"):
            await table.move_to([1.0, 2.0])
        assert [c.accepted for c in bench.commands] == [True, False, False, False]
        status = await table.status()
        assert status.profiles_complete and status.mode == ("off", "off", "off")
        reading = await table.read_axes()
        assert reading.position_deg == (0.0, 0.0, 0.0)

    asyncio.run(scenario())


def test_commands_with_the_interlock_open_are_rejected() -> None:
    async def scenario() -> None:
        bench = make_bench()
        table = bench.turntable()
        with pytest.raises(TurntableError, match="not connected"):
            await table.status()
        await table.connect()
        assert "SimTable" in await table.identify()
        with pytest.raises(CommandRejected) as info:
            await table.move_to([10.0, 0.0, 0.0])
        assert info.value.reason == "interlock open"

    asyncio.run(scenario())


def test_interlock_fault_stops_the_table_until_cleared_and_closed() -> None:
    async def scenario() -> None:
        bench = make_bench()
        table = await ready_table(bench)
        await table.run_at([50.0, 0.0, 20.0])
        bench.open_interlock_fault()
        status = await table.status()
        assert status.interlock_fault and not status.interlock_closed
        assert status.mode == ("off", "off", "off")
        with pytest.raises(InterlockFault):
            await table.move_to([0.0, 0.0, 0.0])
        with pytest.raises(InterlockFault):
            await table.close_interlock()  # the cause is still there
        await wait_until_complete(table)
        assert (await table.read_axes()).rate_deg_s == (0.0, 0.0, 0.0)
        bench.clear_interlock_fault()
        await table.close_interlock()
        status = await table.status()
        assert status.interlock_closed and not status.interlock_fault
        await table.move_to([0.0, 0.0, 0.0])

    asyncio.run(scenario())


def test_dropped_link_times_out_and_recovers() -> None:
    async def scenario() -> None:
        bench = make_bench()
        table = await ready_table(bench, timeout_s=0.01)
        received = len(bench.commands)
        bench.drop_link()
        with pytest.raises(TurntableTimeout):
            await table.read_axes()
        with pytest.raises(TurntableTimeout):
            await table.move_to([10.0, 0.0, 0.0])
        assert len(bench.commands) == received  # the table never saw it
        bench.restore_link()
        await table.move_to([10.0, 0.0, 0.0])
        assert bench.commands[-1].name == "move_to"

    asyncio.run(scenario())


def test_safe_stop_ramps_to_rest_and_opens_the_interlock() -> None:
    async def scenario() -> None:
        bench = make_bench()
        table = await ready_table(bench)
        await table.run_at([100.0, 0.0, 50.0])
        await table.safe_stop()
        assert [c.name for c in bench.commands][-2:] == ["run_at", "safe_stop"]
        status = await table.status()
        assert not status.interlock_closed and status.mode == ("off", "off", "off")
        await wait_until_complete(table)
        assert (await table.read_axes()).rate_deg_s == (0.0, 0.0, 0.0)

    asyncio.run(scenario())


async def collect(link: SimImuLink, n: int) -> list[SampleBlock]:
    blocks, count = [], 0
    while count < n:
        block = await link.read_block(timeout_s=1.0)
        blocks.append(block)
        count += len(block)
    return blocks


def test_imu_link_streams_on_its_own_clock_without_gaps() -> None:
    async def scenario() -> None:
        bench = make_bench()
        link = bench.imu(1)
        truth = bench.truth(1)
        await link.connect()
        assert (await link.identify()).serial == "0388A1F2"
        with pytest.raises(ImuError, match="not streaming"):
            await link.read_block(0.1)
        rate_hz = 100.0
        await link.start(rate_hz)
        await sim_sleep(bench, 3.0)  # more than one block's worth is due
        blocks = await collect(link, 600)
        assert len(blocks[0]) == 200  # capped at 2 s of samples
        counter = np.concatenate([b.counter for b in blocks])
        assert counter.dtype == np.int64
        assert np.all(np.diff(counter) == 1)
        for block in blocks:
            np.testing.assert_array_equal(block.sample_time_s, block.counter / rate_hz)
            assert np.all(block.host_time_s == block.host_time_s[0])
            assert block.specific_force.shape == block.angular_rate.shape == (len(block), 3)
        true_t = truth.true_time_s(np.concatenate([b.sample_time_s for b in blocks]))
        period = 1.0 / (rate_hz * (1.0 + truth.clock_drift_ppm * 1e-6))
        np.testing.assert_allclose(np.diff(true_t), period, rtol=1e-9)
        assert true_t[-1] <= bench.now()
        await link.stop()
        with pytest.raises(ImuError):
            await link.read_block(0.1)

    asyncio.run(scenario())


def test_imu_link_times_out_when_no_sample_is_due() -> None:
    async def scenario() -> None:
        bench = make_bench()
        link = bench.imu(2)
        await link.connect()
        await sim_sleep(bench, 1.0)  # past the IMU clock's zero, whatever its offset
        await link.start(0.001)  # next sample at 1000 s on the IMU clock
        with pytest.raises(ImuTimeout):
            await link.read_block(timeout_s=0.01)

    asyncio.run(scenario())


def test_imu_outputs_follow_the_table_through_the_geometry() -> None:
    # Outer encoder sign -1: an encoder rate of +30 deg/s is a body rate of -30 deg/s about z.
    async def scenario() -> None:
        bench = make_bench(SimGeometry(signs=(-1, 1, 1), zero_offset_deg=(10.0, 0.0, 0.0)))
        table = await ready_table(bench)
        await table.run_at([30.0, 0.0, 0.0])
        await wait_until_complete(table)
        link = bench.imu(1)
        await link.connect()
        await link.start(100.0)
        blocks = await collect(link, 400)
        gyro = np.concatenate([b.angular_rate for b in blocks])
        accel = np.concatenate([b.specific_force for b in blocks])
        truth, n = bench.truth(1), gyro.shape[0]
        # z input is exact under rotation about z; x, y carry at most the Earth rate.
        x_z = EARTH_RATE_RAD_S * math.sin(math.radians(SITE.latitude_deg)) - math.radians(30.0)
        gyro_z = truth.gyro_K[2, 2] * x_z + truth.gyro_bias[2]
        sigma_g = truth.gyro_noise_density * math.sqrt(100.0) / math.sqrt(n)
        slack = 2.0 * np.abs(truth.gyro_K[2, :2]).max() * EARTH_RATE_RAD_S + 1e-6
        assert abs(gyro[:, 2].mean() - gyro_z) < 5.0 * sigma_g + slack
        expected_f = truth.accel_K @ np.array([0.0, 0.0, SITE.gravity_m_s2]) + truth.accel_bias
        sigma_a = truth.accel_noise_density * math.sqrt(100.0) / math.sqrt(n)
        np.testing.assert_allclose(accel.mean(axis=0), expected_f, rtol=0, atol=5 * sigma_a + 1e-5)

    asyncio.run(scenario())
