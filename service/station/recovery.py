"""Reconnecting a link that stalled or dropped, within its grace period.

A run rides through a transient fault of a link: the table's (no reply in
time, the connection lost) or an IMU's (no samples in time, the connection
lost). The link is closed and opened again, every ``RETRY_S`` until it answers
or ``grace_s`` has passed since the fault; a reconnected table must report no
interlock fault, a reconnected IMU the same serial. A fault that is not
transient, or a link still down at the end of the grace, is raised, naming
the fault and the grace. Host-clock seconds throughout.
"""

from __future__ import annotations

import asyncio
import contextlib
import time
from collections.abc import Callable

from turncal.drivers.imu import Imu, ImuError
from turncal.drivers.turntable import (
    InterlockFault,
    LinkLost,
    TableStatus,
    Turntable,
    TurntableError,
    TurntableTimeout,
)

TRANSIENT_TABLE_FAULTS: tuple[type[TurntableError], ...] = (TurntableTimeout, LinkLost)
"""Table faults a run rides through by reconnecting."""
RETRY_S = 0.5
"""Host time between two attempts to reconnect, s (a quarter of the grace if shorter)."""


class ImuIdentityError(ImuError):
    """A reconnected IMU reports another serial than the unit the slot was calibrating."""


def _pause(grace_s: float) -> float:
    return min(RETRY_S, max(grace_s, 0.01) / 4)


def _attempt_s(lost: float, grace_s: float, command_s: float) -> float:
    """How long one reconnect may take: what is left of the grace, at least one command's
    timeout (a CANopen table's connect alone is dozens of SDO exchanges)."""
    return max(command_s, lost + grace_s - time.monotonic())


async def reconnect_table(
    table: Turntable,
    fault: TurntableError,
    grace_s: float,
    command_s: float,
    check: Callable[[], None],
    status: Callable[[TableStatus], None] | None = None,
) -> float:
    """Reconnect ``table`` after ``fault``; the seconds it was down. ``check`` is called
    before every attempt (an abort stops the wait); ``status`` sees the status read."""
    lost = time.monotonic()
    while True:
        check()
        found = None
        with contextlib.suppress(*TRANSIENT_TABLE_FAULTS, TimeoutError):
            await table.close()
            await asyncio.wait_for(table.connect(), _attempt_s(lost, grace_s, command_s))
            found = await table.status()
        if found is not None:
            if status is not None:
                status(found)
            if found.interlock_fault:
                raise InterlockFault(f"interlock fault found on reconnecting after: {fault}")
            await table.close_interlock()  # as the run had it (a drive may need enabling)
            return time.monotonic() - lost
        if time.monotonic() > lost + grace_s:
            raise type(fault)(
                f"{fault}; the link did not come back within {grace_s:g} s "
                "([turntable] link_grace_s)"
            ) from fault
        await asyncio.sleep(_pause(grace_s))


async def reconnect_imu(
    imu: Imu,
    serial: str,
    rate_hz: float,
    fault: ImuError,
    grace_s: float,
    command_s: float,
) -> float:
    """Reconnect an IMU after ``fault``, check it is unit ``serial`` and stream again at
    ``rate_hz``; the seconds it was down. ImuIdentityError for another unit."""
    lost = time.monotonic()
    while True:
        with contextlib.suppress(Exception):
            await imu.close()
        try:
            async with asyncio.timeout(_attempt_s(lost, grace_s, command_s)):
                await imu.connect()
                info = await imu.identify()
        except (ImuError, OSError, TimeoutError):
            info = None
        if info is not None:
            if info.serial != serial:
                raise ImuIdentityError(
                    f"after reconnecting, the IMU reports serial {info.serial}; "
                    f"the slot was calibrating {serial}"
                )
            try:
                async with asyncio.timeout(command_s):
                    await imu.start(rate_hz)
                return time.monotonic() - lost
            except (ImuError, OSError, TimeoutError):
                pass
        if time.monotonic() > lost + grace_s:
            raise ImuError(
                f"{fault}; the link did not come back within {grace_s:g} s ([[slot]] link_grace_s)"
            ) from fault
        await asyncio.sleep(_pause(grace_s))
