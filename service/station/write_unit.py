"""Write a unit's approved calibration into it, through the IMU link of its slot.

The unit in the slot must report the serial; the version must be approved
(``unit_compensation.writable_version``). A verification run (``RunRequest.verify``
with the ``verify`` profile) then shows whether the unit now reports K = I, b = 0.
"""

from __future__ import annotations

import asyncio

from turncal.drivers.imu import Imu, ImuError
from turncal.service.station.unit_compensation import (
    AuditWrite,
    CompensationRefused,
    WriteReport,
    compensated,
    writable_version,
    write_calibration,
)
from turncal.service.store import Store

VERIFY_PROFILE = "verify"
"""The shipped profile a verification run uses unless told otherwise."""

WRITE_TIMEOUT_FACTOR = 20
"""A whole write (identify, 2 reads, 2 writes, save, 2 read-backs) may take this many
command timeouts."""


async def write_approved(
    imu: Imu,
    format_name: str,
    store: Store,
    slot: int,
    serial: str,
    version: int | None,
    actor: str,
    timeout_s: float,
) -> WriteReport:
    """Write ``serial``'s approved ``version`` (default: active) into the connected unit in
    ``slot``; each register write is audited as ``actor``. ``timeout_s`` is one command's."""
    writable = compensated(imu, format_name, serial)
    record = writable_version(store, serial, version)
    audit = AuditWrite(store, actor, serial, {"slot": slot, "version": record.version})
    try:
        async with asyncio.timeout(timeout_s * WRITE_TIMEOUT_FACTOR):
            info = await imu.identify()
            if info.serial != serial:
                raise CompensationRefused(
                    f"slot {slot} holds unit {info.serial}, not {serial}: nothing written"
                )
            return await write_calibration(writable, record, audit)
    except TimeoutError:
        raise ImuError(
            f"unit {serial}: the write took longer than {timeout_s * WRITE_TIMEOUT_FACTOR:g} s"
        ) from None
