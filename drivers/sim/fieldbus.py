"""The simulated bench on field buses: the table as per-axis drives, IMUs on CAN.

``FieldbusServers`` serves the bench's three axes at once as Oriental AZ drives on
Modbus TCP and on Modbus RTU framing over TCP (``drivers.sim.modbus_drives``) and as
CiA 402 nodes (``drivers.sim.canopen_drives``) on channel ``can0`` of a socketcand
hub; the IMUs of ``can_nodes`` (slot -> node address) stream their DBC frames on
channel ``can1`` of the same hub, so IMU traffic does not load the drives' bus.
Only one table driver should command the drives at a time, as with real hardware.
Everything runs on the caller's event loop; ports are free ones on ``host``.
"""

from __future__ import annotations

import asyncio
from collections.abc import Mapping, Sequence
from typing import TypedDict

from turncal.drivers.modbus_client import WordOrder
from turncal.drivers.sim.bench import SimBench
from turncal.drivers.sim.can_hub import CanHub
from turncal.drivers.sim.can_imu_server import CanImuSimulator, Send
from turncal.drivers.sim.canopen_drives import CanopenDrives
from turncal.drivers.sim.faults import Faults
from turncal.drivers.sim.modbus_drives import ModbusDrives

DRIVE_CHANNEL = "can0"
IMU_CHANNEL = "can1"


class FieldbusUrls(TypedDict):
    """Where the drivers connect (``modbus_tcp``: tcp://, ``modbus_rtu``: a pyserial URL)."""

    modbus_tcp: str
    modbus_rtu: str
    canopen: str
    can_imu: str


class FieldbusServers:
    """The bench's drives on Modbus and CANopen, its CAN IMUs on the hub.

    ``drive_ids``: Modbus device ids and CANopen node ids of (outer, middle,
    inner); ``steps_per_degree``: drive increments per degree, per axis;
    ``can_nodes``: the node address of each slot whose IMU is on CAN.
    """

    def __init__(
        self,
        bench: SimBench,
        faults: Faults | None = None,
        drive_ids: Sequence[int] = (1, 2, 3),
        steps_per_degree: Sequence[float] = (1000.0,) * 3,
        word_order: WordOrder = "big",
        can_nodes: Mapping[int, int] | None = None,
    ) -> None:
        self.bench = bench
        self.faults = faults if faults is not None else Faults()
        self.drive_ids = tuple(drive_ids)
        self.steps_per_degree = tuple(steps_per_degree)
        self.modbus = ModbusDrives(
            bench,
            self.faults,
            self.drive_ids,
            self.steps_per_degree,
            word_order,
        )
        self.hub = CanHub()
        self.canopen: CanopenDrives | None = None
        self.can_imus: dict[int, CanImuSimulator] = {}
        self._can_nodes = dict(can_nodes or {})
        self._tasks: list[asyncio.Task[None]] = []

    async def start(self, host: str = "127.0.0.1") -> FieldbusUrls:
        """Start the Modbus servers, the hub, the CANopen nodes and the CAN IMUs."""
        tcp = await self.modbus.start_tcp(host)
        rtu = await self.modbus.start_rtu(host)
        port = await self.hub.start(host)
        drives_url = f"socketcand://{host}:{port}/{DRIVE_CHANNEL}"
        self.canopen = CanopenDrives(
            self.bench, drives_url, self.drive_ids, self.steps_per_degree, self.faults
        )
        await self.canopen.start()
        for slot, node in self._can_nodes.items():
            unit = CanImuSimulator(self.bench.imu(slot), node, self._sender(), seed=slot)
            self.hub.subscribe(IMU_CHANNEL, unit.receive)
            self.can_imus[slot] = unit
            self._tasks.append(asyncio.create_task(unit.run()))
        return {
            "modbus_tcp": f"tcp://{host}:{tcp}",
            "modbus_rtu": f"socket://{host}:{rtu}",
            "canopen": drives_url,
            "can_imu": f"socketcand://{host}:{port}/{IMU_CHANNEL}",
        }

    async def stop(self) -> None:
        """Stop the IMUs, the CANopen nodes, the hub and the Modbus servers."""
        for task in self._tasks:
            task.cancel()
        await asyncio.gather(*self._tasks, return_exceptions=True)
        self._tasks.clear()
        for slot in self.can_imus:
            await self.bench.imu(slot).close()
        if self.canopen is not None:
            await self.canopen.stop()
        await self.hub.stop()
        await self.modbus.stop()

    def _sender(self) -> Send:
        def send(frame_id: int, data: bytes) -> None:
            self.hub.inject(IMU_CHANNEL, frame_id, data)

        return send
