"""Three Oriental Motor AZ drives (outer, middle, inner) on Modbus, direct data operation.

Each axis is one drive with its own device id on one link (a Modbus TCP gateway
or an RTU bus). Drive values are 32-bit register pairs in the drive's word
order; positions are drive steps (``round(deg * steps_per_degree)``), speeds
steps/s (Hz). A move or run writes each drive's direct data block (data No.,
operation type, position, speed, accel, decel, current, trigger = 1) in one
FC16, the three drives back to back: a bus has no common start, so the spread
of the three starts is measured (``last_start_skew_s``) and logged.

Register map defaults (protocols.md 3.1; ``AzRegisters``): direct data
0x0058..0x0067 (trigger 0x0066), driver input command 0x007C, driver output
status 0x007E, present alarm 0x0080 (as used by the VJ_OrientalMaster library,
not checked against the manual [?]), feedback position 0x0120 [?], feedback
speed 0x0124 [?] (no public source found: an assumption, configurable).
"""

from __future__ import annotations

import asyncio
import logging
import math
import time
from collections.abc import Sequence
from dataclasses import dataclass, field

from turncal.drivers.link import SerialSettings
from turncal.drivers.modbus_client import (
    INT32_MAX,
    INT32_MIN,
    ModbusError,
    ModbusExceptionResponse,
    ModbusLink,
    ModbusTimeout,
    ModbusTransport,
    WordOrder,
    int32_from_registers,
    int32_to_registers,
)
from turncal.drivers.turntable.base import (
    AXES,
    AxesReading,
    AxisMode,
    CommandRejected,
    DriveFault,
    LinkLost,
    TableStatus,
    TurntableError,
    TurntableTimeout,
    demand_triple,
)

logger = logging.getLogger(__name__)

AZ_SERIAL = SerialSettings(baudrate=115200, bytesize=8, parity="E", stopbits=1)
"""AZ factory line settings: 115200 baud, 8E1."""

INPUT_STOP = 1 << 5
INPUT_FREE = 1 << 6
INPUT_ALARM_RESET = 1 << 7
OUTPUT_READY = 1 << 5
OUTPUT_ALARM = 1 << 7
OUTPUT_BUSY = 1 << 8
OUTPUT_MOVE = 1 << 13
OUTPUT_IN_POSITION = 1 << 14

OPERATION_ABSOLUTE = 1
OPERATION_CONTINUOUS_SPEED = 16
TRIGGER_START = 1
DIRECT_DATA_FIELDS = 8
"""data No., operation type, position, speed, accel, decel, current, trigger: 16 registers."""

MAX_DEVICE_ID = 247
MAX_JOINT_READ = 8
"""Two 32-bit values at most this many registers apart are read in one request."""
ALARM_RESET_PULSE_S = 0.02
"""How long ALM-RST is held on before it is cleared (s)."""
POLL_S = 0.01
"""Wall seconds between two status polls while waiting for READY or standstill."""

_OFF: tuple[AxisMode, AxisMode, AxisMode] = ("off", "off", "off")


@dataclass(frozen=True)
class AzRegisters:
    """Addresses (before ``AzDrive.register_base``) of the upper-address word of each value."""

    direct_data: int = 0x0058
    input_command: int = 0x007C
    output_status: int = 0x007E
    present_alarm: int = 0x0080
    feedback_position: int = 0x0120
    feedback_speed: int = 0x0124

    @property
    def trigger(self) -> int:
        """The last field of the direct data block (0x0066 by default)."""
        return self.direct_data + 2 * (DIRECT_DATA_FIELDS - 1)

    def addresses(self) -> tuple[int, ...]:
        """Every register pair's first address, the direct data block's included."""
        return (
            self.direct_data,
            self.trigger,
            self.input_command,
            self.output_status,
            self.present_alarm,
            self.feedback_position,
            self.feedback_speed,
        )


@dataclass(frozen=True)
class AzDrive:
    """One axis's drive: Modbus device id, scaling, word order, register map, motion data.

    ``wrap``: the drive's wrap setting is on (continuous axis), so its position
    reads back modulo one revolution and is reported in [0, 360) deg; off (a
    limited axis), the signed position is reported as is. ``speed_deg_s`` and
    ``accel_deg_s2`` are the positioning speed and the accel/decel rates sent
    with every operation (rates in steps/s^2, the AZ unit 0.001 kHz/s [?]);
    ``current_permille`` the operating current (0.1 % units, 1000 = 100 %).
    """

    device_id: int
    steps_per_degree: float = 1000.0
    word_order: WordOrder = "big"
    register_base: int = 0
    registers: AzRegisters = field(default_factory=AzRegisters)
    wrap: bool = True
    speed_deg_s: float = 90.0
    accel_deg_s2: float = 180.0
    current_permille: int = 1000

    def __post_init__(self) -> None:
        if not 1 <= self.device_id <= MAX_DEVICE_ID:
            raise ValueError(f"device_id must be 1..{MAX_DEVICE_ID}, got {self.device_id}")
        for name in ("steps_per_degree", "speed_deg_s", "accel_deg_s2"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f"{name} must be positive, got {value}")
        if self.word_order not in ("big", "little"):
            raise ValueError(f"word_order must be 'big' or 'little', got {self.word_order!r}")
        if not 0 <= self.current_permille <= 1000:
            raise ValueError(f"current_permille must be 0..1000, got {self.current_permille}")
        highest = max(self.registers.addresses()) + 1
        if self.register_base < 0 or self.register_base + highest > 0xFFFF:
            raise ValueError(f"register_base {self.register_base} puts registers outside 0..0xFFFF")

    def address(self, register: int) -> int:
        """The wire address of ``register`` (an ``AzRegisters`` address)."""
        return self.register_base + register

    def steps(self, value: float) -> int:
        """``value`` (deg, deg/s or deg/s^2) in drive steps, rounded to an integer."""
        return round(value * self.steps_per_degree)


@dataclass(frozen=True)
class _DriveStatus:
    """Driver output status bits and the present alarm code (0: none)."""

    bits: int
    alarm_code: int

    def has(self, bit: int) -> bool:
        return bool(self.bits & bit)


def _register_value(value: int, command: str, what: str) -> int:
    """``value`` if it fits a signed 32-bit register pair, else CommandRejected naming ``what``."""
    if not INT32_MIN <= value <= INT32_MAX:
        raise CommandRejected(command, f"{what} is {value} steps: beyond the 32-bit registers")
    return value


class AzModbusTurntable:
    """``drivers.turntable.Turntable`` on three AZ drives (outer, middle, inner).

    ``target``: ``HOST:PORT`` (``transport="tcp"``) or a serial port or pyserial
    URL (``"rtu"``, line ``settings``, default ``AZ_SERIAL``). ``timeout_s``
    bounds every exchange and every wait for READY; ``stop_timeout_s`` the wait
    for standstill before the servos are freed. A drive in alarm raises
    ``DriveFault`` from ``status`` and ``read_axes``, so a returned status never
    has ``interlock_fault`` set. ``interlock_closed``: every drive READY after
    ``close_interlock`` (servo on, no alarm). ``profiles_complete``: every drive
    IN-POS after a move; after a run or a stop, every drive's BUSY off (its
    ramp to the demanded speed, or to rest, has ended).
    """

    def __init__(
        self,
        target: str,
        transport: ModbusTransport,
        drives: Sequence[AzDrive],
        timeout_s: float,
        settings: SerialSettings | None = None,
        stop_timeout_s: float = 10.0,
    ) -> None:
        if len(drives) != 3:
            raise ValueError(
                f"drives: one AzDrive per axis (outer, middle, inner), got {len(drives)}"
            )
        ids = [drive.device_id for drive in drives]
        if len(set(ids)) != 3:
            raise ValueError(f"drives need three different device ids, got {ids}")
        if not stop_timeout_s > 0.0:
            raise ValueError(f"stop_timeout_s must be positive, got {stop_timeout_s}")
        self.drives = (drives[0], drives[1], drives[2])
        self.timeout_s = timeout_s
        self.stop_timeout_s = stop_timeout_s
        self.last_start_skew_s: float | None = None
        line = settings if settings is not None else AZ_SERIAL
        self._link = ModbusLink(target, transport, timeout_s, line)
        self._lock = asyncio.Lock()
        self._modes = _OFF
        self._servo_on = False

    # ------------------------------------------------------------ Turntable
    async def connect(self) -> None:
        """Open the link (no exchange with the drives)."""
        self._modes = _OFF
        self._servo_on = False
        try:
            await self._link.connect()
        except ModbusError as error:
            raise TurntableError(str(error)) from None

    async def identify(self) -> str:
        """The drive family and device ids, once every drive has answered a status read."""
        async with self._lock:
            for axis in range(3):
                await self._status_of(axis)
        ids = ",".join(str(drive.device_id) for drive in self.drives)
        return f"Oriental Motor AZ x3 (ids {ids})"

    async def close_interlock(self) -> None:
        """ALM-RST pulse on every drive, then servo on (FREE and STOP off); wait for READY."""
        async with self._lock:
            self._modes = _OFF
            self._servo_on = False
            for axis in range(3):
                await self._command(axis, INPUT_ALARM_RESET)
            await asyncio.sleep(ALARM_RESET_PULSE_S)
            for axis in range(3):
                await self._command(axis, 0)
            deadline = time.monotonic() + self.timeout_s
            while True:
                statuses = [await self._status_of(axis) for axis in range(3)]
                for axis, status in enumerate(statuses):
                    if status.has(OUTPUT_ALARM):
                        raise self._fault(axis, status, "still in alarm after ALM-RST")
                waiting = [AXES[a] for a, s in enumerate(statuses) if not s.has(OUTPUT_READY)]
                if not waiting:
                    break
                if time.monotonic() > deadline:
                    raise TurntableTimeout(
                        f"drives of the {', '.join(waiting)} axes not READY "
                        f"within {self.timeout_s:g} s of servo on"
                    )
                await asyncio.sleep(POLL_S)
            self._servo_on = True

    async def open_interlock(self) -> None:
        """STOP (deceleration stop) on every drive, then FREE (servo off); see ``safe_stop``."""
        await self._stop_and_free()

    async def move_to(self, position_deg: Sequence[float]) -> None:
        """Absolute positioning of every axis to ``position_deg`` (deg)."""
        demand = demand_triple(position_deg, "move_to")
        command = f"move_to {list(demand)}"
        blocks = []
        for axis, (drive, value) in enumerate(zip(self.drives, demand, strict=True)):
            steps = _register_value(drive.steps(value), command, f"{AXES[axis]} axis {value} deg")
            speed = drive.steps(drive.speed_deg_s)
            blocks.append(self._direct_data(drive, OPERATION_ABSOLUTE, steps, speed))
        await self._start("position", command, demand, blocks)

    async def run_at(self, rate_deg_s: Sequence[float]) -> None:
        """Continuous operation by speed on every axis at ``rate_deg_s`` (deg/s, signed)."""
        demand = demand_triple(rate_deg_s, "run_at")
        command = f"run_at {list(demand)}"
        blocks = []
        for axis, (drive, value) in enumerate(zip(self.drives, demand, strict=True)):
            speed = _register_value(drive.steps(value), command, f"{AXES[axis]} axis {value} deg/s")
            blocks.append(self._direct_data(drive, OPERATION_CONTINUOUS_SPEED, 0, speed))
        await self._start("rate", command, demand, blocks)

    async def read_axes(self) -> AxesReading:
        """Feedback position (deg) and speed (deg/s) of each drive, one after another.

        Each axis's time is the midpoint of its own exchange; ``round_trip_s``
        spans the three. A status check of every drive follows (not part of
        the timing): a drive in alarm raises ``DriveFault``.
        """
        async with self._lock:
            positions: list[float] = []
            rates: list[float] = []
            times: list[float] = []
            first = time.monotonic()
            for axis, drive in enumerate(self.drives):
                sent = time.monotonic()
                steps, speed = await self._read_pair(
                    axis, drive.registers.feedback_position, drive.registers.feedback_speed
                )
                arrived = time.monotonic()
                times.append(0.5 * (sent + arrived))
                position = steps / drive.steps_per_degree
                positions.append(position % 360.0 if drive.wrap else position)
                rates.append(speed / drive.steps_per_degree)
            last = time.monotonic()
            await self._check_alarms()
        return AxesReading(
            host_time_s=sum(times) / 3.0,
            position_deg=(positions[0], positions[1], positions[2]),
            rate_deg_s=(rates[0], rates[1], rates[2]),
            round_trip_s=last - first,
            axis_time_s=(times[0], times[1], times[2]),
        )

    async def status(self) -> TableStatus:
        """Output status of every drive; ``DriveFault`` (with its alarm code) if one is in ALM."""
        async with self._lock:
            statuses = await self._check_alarms()
        complete = all(
            status.has(OUTPUT_IN_POSITION) if mode == "position" else not status.has(OUTPUT_BUSY)
            for status, mode in zip(statuses, self._modes, strict=True)
        )
        return TableStatus(
            interlock_closed=self._servo_on and all(s.has(OUTPUT_READY) for s in statuses),
            interlock_fault=False,
            profiles_complete=complete,
            mode=self._modes,
        )

    async def safe_stop(self) -> None:
        """STOP on every drive, wait (``stop_timeout_s`` at most) for standstill, FREE every drive.

        Every step is tried on every drive whatever another drive did; the
        first failure is raised at the end.
        """
        await self._stop_and_free()

    async def close(self) -> None:
        """Close the link; the drives keep doing what they were doing."""
        await self._link.close()

    # ------------------------------------------------------------- internal
    @staticmethod
    def _direct_data(drive: AzDrive, operation: int, position: int, speed: int) -> list[int]:
        """The 16 registers of a direct data operation that starts at once (trigger 1)."""
        accel = drive.steps(drive.accel_deg_s2)
        fields = (0, operation, position, speed, accel, accel, drive.current_permille, 1)
        registers: list[int] = []
        for value in fields:
            registers += int32_to_registers(value, drive.word_order)
        return registers

    async def _start(
        self,
        mode: AxisMode,
        command: str,
        demand: tuple[float, float, float],
        blocks: list[list[int]],
    ) -> None:
        """Write the three blocks back to back; a refusal stops there and names axis and value."""
        unit = "deg" if mode == "position" else "deg/s"
        async with self._lock:
            started = time.monotonic()
            for axis, (drive, block) in enumerate(zip(self.drives, blocks, strict=True)):
                try:
                    await self._link.write_registers(
                        drive.device_id, drive.address(drive.registers.direct_data), block
                    )
                except ModbusExceptionResponse as error:
                    value = f"{demand[axis]} {unit}"
                    raise (await self._refusal(axis, command, value, error)) from None
                except ModbusError as error:
                    raise self._failure(axis, error) from None
                modes = list(self._modes)
                modes[axis] = mode
                self._modes = (modes[0], modes[1], modes[2])
            skew = time.monotonic() - started
        self.last_start_skew_s = skew
        logger.info("%s: three drives started within %.6f s", command, skew)

    async def _refusal(
        self, axis: int, command: str, value: str, error: ModbusExceptionResponse
    ) -> TurntableError:
        """``DriveFault`` if the refusing drive is in alarm, else ``CommandRejected``."""
        status = await self._status_of(axis)
        if status.has(OUTPUT_ALARM):
            return self._fault(axis, status, f"refused {command}: in alarm")
        drive = self.drives[axis]
        return CommandRejected(
            command,
            f"{AXES[axis]} axis (drive {drive.device_id}) refused {value}: "
            f"exception {error.code} {error.code_name}",
        )

    async def _stop_and_free(self) -> None:
        async with self._lock:
            self._modes = _OFF
            self._servo_on = False
            failures: list[TurntableError] = []
            stopping = []
            for axis in range(3):
                try:
                    await self._command(axis, INPUT_STOP)
                    stopping.append(axis)
                except TurntableError as error:
                    failures.append(error)
            deadline = time.monotonic() + self.stop_timeout_s
            while stopping and time.monotonic() < deadline:
                moving = []
                for axis in stopping:
                    try:
                        if (await self._status_of(axis)).has(OUTPUT_MOVE):
                            moving.append(axis)
                    except TurntableError as error:
                        failures.append(error)
                stopping = moving
                if stopping:
                    await asyncio.sleep(POLL_S)
            for axis in range(3):
                try:
                    await self._command(axis, INPUT_STOP | INPUT_FREE)
                except TurntableError as error:
                    failures.append(error)
        if failures:
            raise failures[0]

    async def _check_alarms(self) -> list[_DriveStatus]:
        """Every drive's status; ``DriveFault`` for the first (outer first) in alarm."""
        statuses = [await self._status_of(axis) for axis in range(3)]
        for axis, status in enumerate(statuses):
            if status.has(OUTPUT_ALARM):
                raise self._fault(axis, status, "alarm")
        return statuses

    def _fault(self, axis: int, status: _DriveStatus, what: str) -> DriveFault:
        drive = self.drives[axis]
        code = status.alarm_code or None
        detail = f", present alarm 0x{status.alarm_code:02X}" if code is not None else ""
        return DriveFault(AXES[axis], f"AZ drive {drive.device_id} {what}{detail}", code)

    async def _status_of(self, axis: int) -> _DriveStatus:
        registers = self.drives[axis].registers
        bits, alarm = await self._read_pair(axis, registers.output_status, registers.present_alarm)
        return _DriveStatus(bits, alarm)

    async def _command(self, axis: int, bits: int) -> None:
        """Write the driver input command (the whole 32-bit value) of ``axis``."""
        drive = self.drives[axis]
        registers = int32_to_registers(bits, drive.word_order)
        try:
            await self._link.write_registers(
                drive.device_id, drive.address(drive.registers.input_command), registers
            )
        except ModbusError as error:
            raise self._failure(axis, error) from None

    async def _read_pair(self, axis: int, first: int, second: int) -> tuple[int, int]:
        """Two 32-bit values of ``axis``: one request when they are close, else two."""
        drive = self.drives[axis]
        low = min(first, second)
        span = max(first, second) + 2 - low
        try:
            if span <= MAX_JOINT_READ:
                block = await self._link.read_registers(drive.device_id, drive.address(low), span)
                words = [
                    block[first - low : first - low + 2],
                    block[second - low : second - low + 2],
                ]
            else:
                words = [
                    await self._link.read_registers(drive.device_id, drive.address(a), 2)
                    for a in (first, second)
                ]
        except ModbusError as error:
            raise self._failure(axis, error) from None
        return (
            int32_from_registers(words[0], drive.word_order),
            int32_from_registers(words[1], drive.word_order),
        )

    def _failure(self, axis: int, error: ModbusError) -> TurntableError:
        drive = self.drives[axis]
        text = f"{AXES[axis]} axis (AZ drive {drive.device_id}): {error}"
        if isinstance(error, ModbusTimeout):
            return TurntableTimeout(text)
        if isinstance(error, ModbusExceptionResponse):  # the drive answered: it refuses
            return TurntableError(text)
        return LinkLost(text)
