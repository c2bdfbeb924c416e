"""Cia402Turntable against CanopenDrives: exact controlwords, PP handshake, faults, the hub."""

from __future__ import annotations

import asyncio
import itertools
import struct
from collections.abc import Awaitable, Callable

import can
import pytest

from tests.support.can import hub_thread
from turncal.drivers.sim.axis import AxisLimits
from turncal.drivers.sim.bench import SimBench
from turncal.drivers.sim.canopen_drives import CanopenDrives
from turncal.drivers.sim.imu_model import Site
from turncal.drivers.turntable.base import DriveFault, LinkLost, Turntable
from turncal.drivers.turntable.canopen402 import Cia402Turntable

SITE = Site(latitude_deg=44.82, gravity_m_s2=9.80605)
CONTINUOUS = AxisLimits(rate_max_deg_s=300.0, accel_max_deg_s2=200.0)
BOUNDED = AxisLimits(300.0, 200.0, position_min_deg=-100.0, position_max_deg=100.0)
NODES = (1, 2, 3)
CPD = (10000.0, 2000.0, 36000.0)
HEARTBEAT_MS = 50
"""The drives' heartbeat period: one is lost after 3 (150 ms), which a loaded host's
scheduling must not reach (20 ms, lost after 60 ms, did in a full suite)."""
_channels = itertools.count()

Body = Callable[[SimBench, CanopenDrives, Cia402Turntable, can.BusABC], Awaitable[None]]


def make_bench() -> SimBench:
    return SimBench(SITE, limits=(CONTINUOUS, BOUNDED, CONTINUOUS), speed=100.0)


def play(body: Body) -> None:
    """Drives and table on one virtual channel, a recording bus listening; run ``body``."""

    async def scenario() -> None:
        channel = f"table-{next(_channels)}"
        bench = make_bench()
        drives = CanopenDrives(bench, f"virtual://{channel}", NODES, CPD)
        await drives.start()
        recorder = can.Bus(interface="virtual", channel=channel)
        table = Cia402Turntable(
            f"virtual://{channel}", NODES, CPD, timeout_s=0.5, heartbeat_ms=HEARTBEAT_MS
        )
        try:
            await table.connect()
            await body(bench, drives, table, recorder)
        finally:
            await table.close()
            await drives.stop()
            recorder.shutdown()

    asyncio.run(scenario())


def drain(recorder: can.BusABC) -> list[tuple[int, bytes]]:
    frames = []
    while (message := recorder.recv(0)) is not None:
        frames.append((message.arbitration_id, bytes(message.data)))
    return frames


def controlwords(frames: list[tuple[int, bytes]], node: int) -> list[int]:
    return [struct.unpack_from("<H", d)[0] for i, d in frames if i in (0x200 + node, 0x300 + node)]


async def settle(table: Cia402Turntable) -> None:
    for _ in range(1000):
        if (await table.status()).profiles_complete:
            return
        await asyncio.sleep(0.005)
    raise AssertionError("profiles did not complete")


def test_implements_the_protocol_and_enables_with_the_exact_controlwords() -> None:
    async def body(
        bench: SimBench, drives: CanopenDrives, table: Cia402Turntable, rec: can.BusABC
    ) -> None:
        assert isinstance(table, Turntable)
        drain(rec)
        await table.close_interlock()
        frames = drain(rec)
        for node in NODES:
            assert controlwords(frames, node) == [0x06, 0x07, 0x0F]
        assert (await table.status()).interlock_closed
        drives.raise_emcy(1, 0x2310)
        await asyncio.sleep(0.02)
        with pytest.raises(DriveFault, match="over-current") as fault:
            await table.status()
        assert (fault.value.axis, fault.value.code) == ("middle", 0x2310)
        assert (await table.status()).interlock_fault
        drain(rec)
        await table.close_interlock()
        assert controlwords(drain(rec), NODES[1]) == [0x00, 0x80, 0x06, 0x07, 0x0F]
        status = await table.status()
        assert status.interlock_closed and not status.interlock_fault

    play(body)


def test_move_to_handshake_reaches_the_target_and_reads_coherently() -> None:
    async def body(
        bench: SimBench, drives: CanopenDrives, table: Cia402Turntable, rec: can.BusABC
    ) -> None:
        await table.close_interlock()
        drain(rec)
        target = (370.5, -40.25, 12.0)
        await table.move_to(target)
        frames = drain(rec)
        setpoints = [(i, d) for i, d in frames if 0x301 <= i <= 0x303]
        assert setpoints == [
            (0x300 + n, struct.pack("<Hbi", 0x1F, 1, round(t * c)))
            for n, t, c in zip(NODES, target, CPD, strict=True)
        ]
        first_clear = min(k for k, (i, d) in enumerate(frames) if i == 0x201 and d == b"\x0f\x00")
        acks = [k for k, (i, d) in enumerate(frames) if i == 0x181 and d[1] & 0x10]
        assert acks and acks[0] < first_clear  # acknowledged before bit 4 was cleared
        assert table.last_start_skew_s is not None and table.last_start_skew_s >= 0.0
        await settle(table)
        reading = await table.read_axes()
        assert reading.position_deg == pytest.approx((10.5, -40.25, 12.0), abs=1e-3)
        assert reading.axis_time_s == (reading.host_time_s,) * 3
        assert reading.round_trip_s >= 0.0
        assert (await table.status()).mode == ("position", "position", "position")

    play(body)


def test_run_at_velocity_actual_is_the_quantised_command_and_safe_stop_stops_all() -> None:
    async def body(
        bench: SimBench, drives: CanopenDrives, table: Cia402Turntable, rec: can.BusABC
    ) -> None:
        await table.close_interlock()
        demand = (12.34567, 0.0, -0.123456)  # the bounded middle axis takes rate 0 only
        await table.run_at(demand)
        quantised = tuple(round(d * c) / c for d, c in zip(demand, CPD, strict=True))
        rates = [c.args for c in bench.commands if c.name == "drive_rate"]
        assert rates == [(axis, q) for axis, q in enumerate(quantised)]
        await settle(table)
        assert (await table.read_axes()).rate_deg_s == quantised
        drain(rec)
        await table.safe_stop()
        frames = drain(rec)
        for node in NODES:
            assert controlwords(frames, node) == [0x02, 0x00]
        status = await table.status()
        assert not status.interlock_closed and status.mode == ("off", "off", "off")
        await asyncio.sleep(bench.clock.wall_s(2.0))  # 12.3 deg/s ramps down at 200 deg/s^2
        assert all(bench.drive_reading(axis)[1] == 0.0 for axis in range(3))

    play(body)


def test_silenced_node_is_a_lost_heartbeat() -> None:
    async def body(
        bench: SimBench, drives: CanopenDrives, table: Cia402Turntable, rec: can.BusABC
    ) -> None:
        await table.close_interlock()
        drives.silence(2, True)
        await asyncio.sleep(5 * HEARTBEAT_MS / 1000)  # lost after 3 periods
        with pytest.raises(LinkLost, match="heartbeat lost from node 3"):
            await table.read_axes()
        drives.silence(2, False)
        await asyncio.sleep(2 * HEARTBEAT_MS / 1000)
        await table.read_axes()

    play(body)


def test_target_beyond_the_drive_limits_faults_with_the_emcy_code() -> None:
    async def body(
        bench: SimBench, drives: CanopenDrives, table: Cia402Turntable, rec: can.BusABC
    ) -> None:
        await table.close_interlock()
        with pytest.raises(DriveFault, match=r"middle axis.*reference limit") as fault:
            await table.move_to([0.0, 150.0, 0.0])
        assert fault.value.code == 0x8612

    play(body)


def test_over_the_hub_across_threads() -> None:
    with hub_thread() as hub:
        bench = make_bench()
        url = f"socketcand://127.0.0.1:{hub.port}/can0"
        drives = CanopenDrives(bench, url, NODES, CPD)
        hub.wait(drives.start)  # the drives and the bench live on the hub's loop thread

        async def scenario() -> None:
            table = Cia402Turntable(url, NODES, CPD, timeout_s=1.0, heartbeat_ms=50)
            await table.connect()
            try:
                await table.close_interlock()
                await table.move_to([90.0, 45.0, 180.0])
                await settle(table)
                reading = await table.read_axes()
                assert reading.position_deg == pytest.approx((90.0, 45.0, 180.0), abs=1e-3)
                await table.run_at([5.0, 0.0, -7.5])
                await settle(table)
                # velocity actual is whole counts/s sampled at a SYNC: one count of slack
                rates = (await table.read_axes()).rate_deg_s
                assert rates == pytest.approx((5.0, 0.0, -7.5), abs=1.0 / min(CPD))
                await table.safe_stop()
            finally:
                await table.close()

        try:
            asyncio.run(scenario())
        finally:
            hub.wait(drives.stop)
