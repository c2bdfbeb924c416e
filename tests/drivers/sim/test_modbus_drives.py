"""AzModbusTurntable against ModbusDrives on the bench, over Modbus TCP and RTU over TCP."""

import asyncio
from collections.abc import AsyncIterator, Awaitable, Callable
from contextlib import asynccontextmanager

import pytest

from turncal.drivers.modbus_client import ModbusExceptionResponse, ModbusLink, WordOrder
from turncal.drivers.sim.axis import AxisLimits
from turncal.drivers.sim.bench import SimBench
from turncal.drivers.sim.faults import Faults
from turncal.drivers.sim.imu_model import Site
from turncal.drivers.sim.modbus_drives import ALARM_HWTO, ModbusDrives
from turncal.drivers.turntable.base import (
    CommandRejected,
    DriveFault,
    TurntableError,
    TurntableTimeout,
)
from turncal.drivers.turntable.modbus_az import AzDrive, AzModbusTurntable

SITE = Site(latitude_deg=44.82, gravity_m_s2=9.80605)
CONTINUOUS = AxisLimits(rate_max_deg_s=300.0, accel_max_deg_s2=200.0)
BOUNDED = AxisLimits(300.0, 200.0, position_min_deg=-100.0, position_max_deg=100.0)
SPEED = 100.0
STEPS = (1000.0, 2000.0, 500.0)
TRANSPORTS = ["tcp", "rtu"]


def make_bench() -> SimBench:
    return SimBench(SITE, limits=(CONTINUOUS, BOUNDED, CONTINUOUS), speed=SPEED, seed=3)


def az_drives(order: WordOrder = "big", ids: tuple[int, int, int] = (1, 2, 3)) -> list[AzDrive]:
    return [
        AzDrive(device_id, steps_per_degree=steps, word_order=order, wrap=axis != 1)
        for axis, (device_id, steps) in enumerate(zip(ids, STEPS, strict=True))
    ]


@asynccontextmanager
async def station(
    transport: str, order: WordOrder = "big", timeout_s: float = 0.5
) -> AsyncIterator[tuple[AzModbusTurntable, ModbusDrives, Faults]]:
    """A bench, its simulated drives and a connected driver over ``transport``."""
    faults = Faults()
    drives = ModbusDrives(make_bench(), faults, steps_per_degree=STEPS, word_order=order)
    if transport == "tcp":
        target = f"127.0.0.1:{await drives.start_tcp('127.0.0.1')}"
    else:
        target = f"socket://127.0.0.1:{await drives.start_rtu('127.0.0.1')}"
    table = AzModbusTurntable(target, transport, az_drives(order), timeout_s)  # type: ignore[arg-type]
    await table.connect()
    try:
        yield table, drives, faults
    finally:
        await table.close()
        await drives.stop()


async def until_complete(table: AzModbusTurntable) -> None:
    for _ in range(5_000):
        if (await table.status()).profiles_complete:
            return
        await asyncio.sleep(0.001)
    raise AssertionError("profiles did not complete")


async def sim_sleep(bench: SimBench, sim_s: float) -> None:
    await asyncio.sleep(bench.clock.wall_s(sim_s))


def scenario(
    transport: str, body: Callable[[AzModbusTurntable, ModbusDrives, Faults], Awaitable[None]]
) -> None:
    async def main() -> None:
        async with station(transport) as (table, drives, faults):
            await body(table, drives, faults)

    asyncio.run(main())


@pytest.mark.parametrize("transport", TRANSPORTS)
def test_move_to_reaches_the_targets(transport: str) -> None:
    async def body(table: AzModbusTurntable, drives: ModbusDrives, faults: Faults) -> None:
        assert await table.identify() == "Oriental Motor AZ x3 (ids 1,2,3)"
        await table.close_interlock()
        assert (await table.status()).interlock_closed
        targets = (30.0, -45.25, 370.002)
        await table.move_to(targets)
        assert (await table.status()).mode == ("position",) * 3
        await until_complete(table)
        await sim_sleep(drives.bench, 6.0)  # the settle oscillation dies out
        reading = await table.read_axes()
        expected = (30.0, -45.25, 10.002)  # the inner axis wraps, the middle one is limited
        for position, target, steps in zip(reading.position_deg, expected, STEPS, strict=True):
            assert abs(position - target) <= 1.0 / steps
        assert reading.rate_deg_s == (0.0, 0.0, 0.0)
        assert table.last_start_skew_s is not None

    scenario(transport, body)


@pytest.mark.parametrize("transport", TRANSPORTS)
def test_run_at_reads_back_the_quantised_rate(transport: str) -> None:
    async def body(table: AzModbusTurntable, drives: ModbusDrives, faults: Faults) -> None:
        await table.close_interlock()
        rates = (12.3456789, 0.0, -33.3333)
        await table.run_at(rates)
        await until_complete(table)
        reading = await table.read_axes()
        quantised = tuple(round(r * s) / s for r, s in zip(rates, STEPS, strict=True))
        assert reading.rate_deg_s == quantised
        for axis, rate in enumerate(quantised):
            assert drives.bench.drive_reading(axis)[1] == pytest.approx(rate, abs=1e-5)
        times = reading.times_s()
        assert times[0] < times[1] < times[2]
        assert reading.host_time_s == pytest.approx(sum(times) / 3.0)
        assert all(0.0 <= p < 360.0 for p in (reading.position_deg[0], reading.position_deg[2]))

    scenario(transport, body)


@pytest.mark.parametrize("transport", TRANSPORTS)
def test_safe_stop_stops_every_axis_and_frees_the_drives(transport: str) -> None:
    async def body(table: AzModbusTurntable, drives: ModbusDrives, faults: Faults) -> None:
        await table.close_interlock()
        await table.run_at((50.0, 0.0, -80.0))
        await until_complete(table)
        await table.safe_stop()
        bench = drives.bench
        assert all(bench.drive_reading(axis)[1] == 0.0 for axis in range(3))
        stops = {c.args[0] for c in bench.commands if c.name == "drive_stop"}
        assert stops == {0, 1, 2}
        status = await table.status()
        assert not status.interlock_closed and status.mode == ("off",) * 3
        with pytest.raises(CommandRejected, match=r"outer axis \(drive 1\).*exception 4"):
            await table.move_to((1.0, 1.0, 1.0))  # servo off

    scenario(transport, body)


@pytest.mark.parametrize("transport", TRANSPORTS)
def test_injected_alarm_is_a_drive_fault_until_reset(transport: str) -> None:
    async def body(table: AzModbusTurntable, drives: ModbusDrives, faults: Faults) -> None:
        await table.close_interlock()
        await table.run_at((40.0, 0.0, 40.0))
        drives.raise_alarm(1, 0x30)
        for call in (table.status, table.read_axes):
            with pytest.raises(DriveFault, match="middle axis drive fault: AZ drive 2") as fault:
                await call()
            assert (fault.value.axis, fault.value.code) == ("middle", 0x30)
        with pytest.raises(DriveFault, match="middle axis"):
            await table.move_to((0.0, 10.0, 0.0))
        await table.close_interlock()
        await table.move_to((0.0, 10.0, 0.0))
        await until_complete(table)

    scenario(transport, body)


@pytest.mark.parametrize("transport", TRANSPORTS)
def test_interlock_fault_alarms_every_drive_until_its_cause_is_gone(transport: str) -> None:
    async def body(table: AzModbusTurntable, drives: ModbusDrives, faults: Faults) -> None:
        await table.close_interlock()
        drives.bench.open_interlock_fault()
        with pytest.raises(DriveFault) as fault:
            await table.status()
        assert (fault.value.axis, fault.value.code) == ("outer", ALARM_HWTO)
        with pytest.raises(DriveFault, match="still in alarm after ALM-RST"):
            await table.close_interlock()
        drives.bench.clear_interlock_fault()
        await table.close_interlock()
        assert (await table.status()).interlock_closed

    scenario(transport, body)


@pytest.mark.parametrize("transport", TRANSPORTS)
def test_limit_violation_is_rejected_naming_the_axis(transport: str) -> None:
    async def body(table: AzModbusTurntable, drives: ModbusDrives, faults: Faults) -> None:
        await table.close_interlock()
        with pytest.raises(CommandRejected) as refused:
            await table.move_to((0.0, 150.0, 0.0))
        assert "middle axis (drive 2) refused 150.0 deg" in str(refused.value)
        assert "ILLEGAL DATA VALUE" in str(refused.value)
        with pytest.raises(CommandRejected, match=r"inner axis \(drive 3\) refused 400.0 deg/s"):
            await table.run_at((0.0, 0.0, 400.0))

    scenario(transport, body)


def test_little_word_order_drives() -> None:
    async def main() -> None:
        async with station("rtu", order="little") as (table, drives, _):
            await table.close_interlock()
            await table.move_to((-2.5, -3.0, 4.0))
            await until_complete(table)
            await sim_sleep(drives.bench, 6.0)
            reading = await table.read_axes()
            assert reading.position_deg == pytest.approx((357.5, -3.0, 4.0), abs=2e-3)

    asyncio.run(main())


def test_absent_rtu_device_times_out() -> None:
    async def main() -> None:
        faults = Faults()
        drives = ModbusDrives(make_bench(), faults, steps_per_degree=STEPS)
        port = await drives.start_rtu("127.0.0.1")
        table = AzModbusTurntable(
            f"socket://127.0.0.1:{port}", "rtu", az_drives(ids=(1, 2, 9)), timeout_s=0.1
        )
        await table.connect()
        try:
            with pytest.raises(TurntableTimeout, match=r"inner axis \(AZ drive 9\)"):
                await table.status()
        finally:
            await table.close()
            await drives.stop()

    asyncio.run(main())


@pytest.mark.parametrize("transport", TRANSPORTS)
def test_stalled_then_dropped_link(transport: str) -> None:
    async def main() -> None:
        async with station(transport, timeout_s=0.1) as (table, _, faults):
            await table.close_interlock()
            faults.stall_table = True
            with pytest.raises(TurntableTimeout, match="outer axis"):
                await table.read_axes()
            faults.stall_table = False
            await table.read_axes()
            faults.drop_table_link = True
            with pytest.raises(TurntableError):
                for _ in range(100):
                    await table.read_axes()
                    await asyncio.sleep(0.01)
            faults.drop_table_link = False
            await table.close()
            await table.connect()
            await table.read_axes()

    asyncio.run(main())


def test_undefined_register_and_monitor_write_are_illegal_addresses() -> None:
    async def main() -> None:
        drives = ModbusDrives(make_bench(), Faults())
        port = await drives.start_tcp("127.0.0.1")
        link = ModbusLink(f"127.0.0.1:{port}", "tcp", timeout_s=0.5)
        await link.connect()
        try:
            with pytest.raises(ModbusExceptionResponse, match="0x0070 refused: exception 2"):
                await link.read_registers(1, 0x0070, 2)
            with pytest.raises(ModbusExceptionResponse, match="0x0120 refused: exception 2"):
                await link.write_registers(1, 0x0120, [0, 0])
        finally:
            await link.close()
            await drives.stop()

    asyncio.run(main())
