"""CanopenDrives at frame level: NMT gating, 402 state machine, SYNC sampling, EMCY, silence."""

from __future__ import annotations

import asyncio
import itertools
import struct

import can

from turncal.drivers.sim.axis import AxisLimits
from turncal.drivers.sim.bench import SimBench
from turncal.drivers.sim.canopen_drives import CanopenDrives
from turncal.drivers.sim.faults import Faults
from turncal.drivers.sim.imu_model import Site

SITE = Site(latitude_deg=44.82, gravity_m_s2=9.80605)
CONTINUOUS = AxisLimits(rate_max_deg_s=300.0, accel_max_deg_s2=200.0)
BOUNDED = AxisLimits(300.0, 200.0, position_min_deg=-100.0, position_max_deg=100.0)
NODES = (5, 6, 7)
CPD = (10000.0, 2000.0, 36000.0)
_channels = itertools.count()


class Peer:
    """A raw CAN peer on the virtual channel: sends frames, collects what arrives."""

    def __init__(self, channel: str) -> None:
        self.bus = can.Bus(interface="virtual", channel=channel)

    def send(self, arbitration_id: int, data: bytes) -> None:
        self.bus.send(can.Message(arbitration_id=arbitration_id, data=data, is_extended_id=False))

    async def collect(self, wall_s: float) -> list[tuple[int, bytes]]:
        await asyncio.sleep(wall_s)
        frames = []
        while (message := self.bus.recv(0)) is not None:
            frames.append((message.arbitration_id, bytes(message.data)))
        return frames


async def running(faults: Faults | None = None) -> tuple[SimBench, CanopenDrives, Peer]:
    bench = SimBench(SITE, limits=(CONTINUOUS, BOUNDED, CONTINUOUS), speed=100.0)
    channel = f"drives-{next(_channels)}"
    peer = Peer(channel)
    drives = CanopenDrives(bench, f"virtual://{channel}", NODES, CPD, faults)
    await drives.start()
    return bench, drives, peer


def statuswords(frames: list[tuple[int, bytes]], node: int) -> list[int]:
    return [struct.unpack_from("<H", d)[0] for i, d in frames if i == 0x180 + node]


def test_boot_up_then_pdos_only_when_operational() -> None:
    async def scenario() -> None:
        bench, drives, peer = await running()
        try:
            boot = await peer.collect(0.02)
            assert [(0x700 + n, b"\x00") for n in NODES] == [f for f in boot if f[0] >= 0x700]
            peer.send(0x80, b"")
            assert not [f for f in await peer.collect(0.02) if 0x280 <= f[0] < 0x300]
            peer.send(0x000, bytes([0x01, 0]))  # NMT start all
            await peer.collect(0.02)
            bench.drive_command(0, "rate", 0.0)  # outer stays at 0
            peer.send(0x80, b"")
            frames = await peer.collect(0.02)
            positions = {i - 0x280: d for i, d in frames if 0x280 <= i < 0x300}
            assert sorted(positions) == list(NODES)
            assert all(d == bytes(8) for d in positions.values())  # at rest at 0 counts
            peer.send(0x000, bytes([0x02, NODES[1]]))  # NMT stop the middle node
            await peer.collect(0.02)
            peer.send(0x80, b"")
            frames = await peer.collect(0.02)
            assert sorted(i - 0x280 for i, _ in frames if 0x280 <= i < 0x300) == [5, 7]
        finally:
            await drives.stop()

    asyncio.run(scenario())


def test_state_machine_answers_each_controlword_and_fault_reset_needs_a_rising_edge() -> None:
    async def scenario() -> None:
        _, drives, peer = await running()
        node = NODES[0]
        try:
            peer.send(0x000, bytes([0x01, node]))
            first = statuswords(await peer.collect(0.02), node)
            assert first == [0x0240]  # SWITCH ON DISABLED, remote
            expected = []
            for controlword, word in ((0x06, 0x0231), (0x07, 0x0233), (0x0F, 0x0237)):
                peer.send(0x200 + node, struct.pack("<H", controlword))
                expected.append(word)
                got = statuswords(await peer.collect(0.02), node)
                assert got[0] & ~0x1400 == word, f"controlword 0x{controlword:02X}"
            drives.raise_emcy(0, 0x2310)
            frames = await peer.collect(0.02)
            assert (0x80 + node, struct.pack("<HB5s", 0x2310, 0x01, b"")) in frames
            assert statuswords(frames, node)[-1] & 0x4F == 0x08  # FAULT
            peer.send(0x200 + node, b"\x80\x00")  # rising edge of bit 7
            frames = await peer.collect(0.02)
            assert (0x80 + node, bytes(8)) in frames  # EMCY error reset
            assert statuswords(frames, node)[-1] & 0x4F == 0x40
            drives.raise_emcy(0, 0x2310)
            await peer.collect(0.02)
            peer.send(0x200 + node, b"\x80\x00")  # bit 7 already high: no edge
            assert statuswords(await peer.collect(0.02), node) == []
        finally:
            await drives.stop()

    asyncio.run(scenario())


def test_profile_position_acknowledges_the_rising_edge_and_refuses_beyond_limits() -> None:
    async def scenario() -> None:
        bench, drives, peer = await running()
        node = NODES[1]  # the bounded middle axis, 2000 counts/deg
        try:
            peer.send(0x000, bytes([0x01, node]))
            for controlword in (0x06, 0x07, 0x0F):
                peer.send(0x200 + node, struct.pack("<H", controlword))
            await peer.collect(0.02)
            peer.send(0x300 + node, struct.pack("<HbI", 0x1F, 1, 50 * 2000))
            words = statuswords(await peer.collect(0.02), node)
            assert words[-1] & 0x1000 and words[-1] & 0x6F == 0x27
            assert bench.commands[-1].args == (1, 50.0)
            peer.send(0x200 + node, b"\x0f\x00")
            assert not statuswords(await peer.collect(0.02), node)[-1] & 0x1000
            peer.send(0x300 + node, struct.pack("<Hbi", 0x1F, 1, 150 * 2000))
            frames = await peer.collect(0.02)
            assert (0x80 + node, struct.pack("<HB5s", 0x8612, 0x01, b"")) in frames
            assert statuswords(frames, node)[-1] & 0x4F == 0x08
        finally:
            await drives.stop()

    asyncio.run(scenario())


def test_link_drop_silences_every_node_and_interlock_fault_gives_emcy() -> None:
    async def scenario() -> None:
        faults = Faults()
        bench, drives, peer = await running(faults)
        try:
            peer.send(0x000, bytes([0x01, 0]))
            for node in NODES:
                peer.send(0x600 + node, struct.pack("<BHBI", 0x2B, 0x1017, 0, 10))
            frames = await peer.collect(0.05)
            assert {i for i, _ in frames if i >= 0x700} == {0x700 + n for n in NODES}
            faults.drop_table_link = True
            await peer.collect(0.02)
            assert not [f for f in await peer.collect(0.05) if f[0] >= 0x700]
            faults.drop_table_link = False
            faults.open_interlock = True
            frames = await peer.collect(0.05)
            for node in NODES:
                assert (0x80 + node, struct.pack("<HB5s", 0x5441, 0x01, b"")) in frames
            assert bench.interlock_fault
        finally:
            await drives.stop()

    asyncio.run(scenario())
