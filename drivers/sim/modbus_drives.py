"""Simulated Oriental Motor AZ drives on pymodbus servers, one drive per bench axis.

``ModbusDrives`` serves three devices (``device_ids[i]`` drives bench axis i:
outer, middle, inner) like a gateway or an RTU bus, on Modbus TCP
(``start_tcp``) and on RTU framing over TCP (``start_rtu``, for a client's
``socket://`` URL), both on the caller's event loop. The register map is the
driver's default ``AzRegisters``; 32-bit values in ``word_order``. Behaviour:

- A write setting the direct data trigger to 1 starts the operation:
  absolute positioning (type 1, needs a positive speed) or continuous operation
  by speed (type 16, speed in integer steps/s passed to the bench as
  ``speed / steps_per_degree``, so the bench's rate is the drive's speed). The
  bench runs its own trapezoid at its limits: positioning speed, accel, decel
  and current are range-checked or stored only. The trigger then reads 0.
- Refusals: undefined address or a write to a monitor -> exception 2; a bench
  limit, an unknown operation type, speed 0 for positioning or above the axis
  rate limit -> exception 3 (ILLEGAL DATA VALUE); a start while the drive is
  free (servo off), STOP is held, or in alarm -> exception 4 (SERVER DEVICE
  FAILURE).
- Driver input command: STOP (rising edge) ramps the axis to rest and, while
  held, refuses starts; FREE ramps to rest and turns the servo off (the drives
  power up free, as after an open interlock); ALM-RST (rising edge) clears an
  injected alarm and the bench's interlock latch if its cause is gone.
- Monitors are computed from ``bench.drive_reading`` when read: feedback
  position in steps (modulo one revolution on continuous axes), feedback speed
  in steps/s, output status READY (servo on, no alarm, STOP not held), ALM,
  BUSY (profile running), MOVE (rate not 0), IN-POS (positioning complete),
  present alarm (an injected code, or 0x68 "HWTO input detection" while the
  bench's interlock fault is latched).
- Faults: ``stall_table`` -> no reply; ``drop_table_link`` -> no reply and every
  connection closed. A device id that is not on the bus never answers.
"""

from __future__ import annotations

import asyncio
import math
from collections.abc import Callable, Sequence
from typing import cast

from pymodbus.constants import ExcCodes
from pymodbus.framer import FramerType
from pymodbus.pdu import ModbusPDU
from pymodbus.server import ModbusTcpServer
from pymodbus.simulator import DataType, SimData, SimDevice

from turncal.drivers.modbus_client import WordOrder, int32_from_registers, int32_to_registers
from turncal.drivers.sim.bench import DriveDemand, SimBench
from turncal.drivers.sim.faults import Faults
from turncal.drivers.turntable.base import CommandRejected, InterlockFault
from turncal.drivers.turntable.modbus_az import (
    DIRECT_DATA_FIELDS,
    INPUT_ALARM_RESET,
    INPUT_FREE,
    INPUT_STOP,
    MAX_DEVICE_ID,
    OPERATION_ABSOLUTE,
    OPERATION_CONTINUOUS_SPEED,
    OUTPUT_ALARM,
    OUTPUT_BUSY,
    OUTPUT_IN_POSITION,
    OUTPUT_MOVE,
    OUTPUT_READY,
    TRIGGER_START,
    AzRegisters,
)

ALARM_HWTO = 0x68
"""AZ alarm "HWTO input detection": the safe-torque-off (interlock) string is open."""
COMMAND_POSITION = 0x0122
"""Command position monitor (steps) [?], between feedback position and speed."""
WATCH_PERIOD_S = 0.005
"""Wall seconds between two looks at ``drop_table_link``."""

_REGISTERS = AzRegisters()
_TYPE = _REGISTERS.direct_data + 2
_POSITION = _REGISTERS.direct_data + 4
_SPEED = _REGISTERS.direct_data + 6
TraceHook = Callable[[bool, ModbusPDU], ModbusPDU]


class _SimDrive:
    """One AZ drive on bench ``axis``; its written registers are shared by every server."""

    def __init__(
        self, bench: SimBench, axis: int, steps_per_degree: float, word_order: WordOrder
    ) -> None:
        self._bench = bench
        self._axis = axis
        self._steps_per_degree = steps_per_degree
        self._word_order = word_order
        self._written: dict[int, int] = {}
        self._command = INPUT_FREE
        self._write_pair(self._written, _REGISTERS.input_command, INPUT_FREE)
        self._enabled = False
        self._stop_held = False
        self._target_steps = 0
        self.injected_alarm: int | None = None

    def simdata(self) -> list[SimData]:
        """Direct data (+ forwarding destination), input/output/alarm, position/speed monitors."""
        registers = DataType.REGISTERS
        return [
            SimData(_REGISTERS.direct_data, count=2 * DIRECT_DATA_FIELDS + 2, datatype=registers),
            SimData(_REGISTERS.input_command, count=2, datatype=registers),
            SimData(_REGISTERS.output_status, count=4, datatype=registers, readonly=True),
            SimData(_REGISTERS.feedback_position, count=6, datatype=registers, readonly=True),
        ]

    def alarm_code(self) -> int:
        """The present alarm (0: none)."""
        if self.injected_alarm is not None:
            return self.injected_alarm
        return ALARM_HWTO if self._bench.interlock_fault else 0

    def raise_alarm(self, code: int) -> None:
        self.injected_alarm = code
        self._bench.drive_stop(self._axis)

    async def action(
        self,
        function_code: int,
        start_address: int,
        address: int,
        count: int,
        registers: list[int],
        values: list[int] | list[bool] | None,
    ) -> ExcCodes | None:
        """pymodbus's hook on every access: refresh monitors on reads, act on writes."""
        if values is None:
            self._refresh(start_address, registers)
            return None
        written = cast(list[int], values)
        image = dict(self._written)
        image.update((address + k, value) for k, value in enumerate(written))
        touched = set(range(address, address + count))
        command = _REGISTERS.input_command
        if touched & {command, command + 1}:
            self._input(self._read_pair(image, command))
        trigger = _REGISTERS.trigger
        if touched & {trigger, trigger + 1} and self._read_pair(image, trigger) == TRIGGER_START:
            refused = self._start(image)
            if refused is not None:
                return refused
            self._write_pair(image, trigger, 0)
            for k in range(count):
                written[k] = image[address + k]
        self._written = image
        return None

    # ------------------------------------------------------------- internal
    def _read_pair(self, image: dict[int, int], address: int) -> int:
        return int32_from_registers(
            [image.get(address, 0), image.get(address + 1, 0)], self._word_order
        )

    def _write_pair(self, image: dict[int, int], address: int, value: int) -> None:
        image[address], image[address + 1] = int32_to_registers(value, self._word_order)

    def _input(self, command: int) -> None:
        rising = command & ~self._command
        self._command = command
        if rising & INPUT_ALARM_RESET:
            self.injected_alarm = None
            self._bench.reset_interlock_fault()
        self._stop_held = bool(command & INPUT_STOP)
        was_enabled = self._enabled
        self._enabled = not command & INPUT_FREE
        if rising & INPUT_STOP or (was_enabled and not self._enabled):
            self._bench.drive_stop(self._axis)

    def _start(self, image: dict[int, int]) -> ExcCodes | None:
        if self.alarm_code() or not self._enabled or self._stop_held:
            return ExcCodes.DEVICE_FAILURE
        operation = self._read_pair(image, _TYPE)
        position = self._read_pair(image, _POSITION)
        speed = self._read_pair(image, _SPEED)
        limits = self._bench.axes[self._axis].limits
        kind: DriveDemand
        if operation == OPERATION_ABSOLUTE:
            if not 0 < speed / self._steps_per_degree <= limits.rate_max_deg_s:
                return ExcCodes.ILLEGAL_VALUE
            kind, value = "position", position / self._steps_per_degree
        elif operation == OPERATION_CONTINUOUS_SPEED:
            kind, value = "rate", speed / self._steps_per_degree
        else:
            return ExcCodes.ILLEGAL_VALUE
        try:
            self._bench.drive_command(self._axis, kind, value)
        except CommandRejected:
            return ExcCodes.ILLEGAL_VALUE
        except InterlockFault:
            return ExcCodes.DEVICE_FAILURE
        self._target_steps = position if kind == "position" else 0
        return None

    def _refresh(self, start_address: int, registers: list[int]) -> None:
        """Put the written registers and the monitors at this instant into ``registers``."""
        for address, value in self._written.items():
            registers[address - start_address] = value
        encoder_deg, rate_deg_s, complete = self._bench.drive_reading(self._axis)
        axis = self._bench.axes[self._axis]
        steps = round(encoder_deg * self._steps_per_degree)
        if axis.limits.continuous:
            steps %= round(360.0 * self._steps_per_degree)
        alarm = self.alarm_code()
        bits = OUTPUT_ALARM if alarm else 0
        if self._enabled and not alarm and not self._stop_held:
            bits |= OUTPUT_READY
        if not complete:
            bits |= OUTPUT_BUSY
        if rate_deg_s != 0.0:
            bits |= OUTPUT_MOVE
        if complete and axis.mode == "position":
            bits |= OUTPUT_IN_POSITION
        monitors = {
            _REGISTERS.output_status: bits,
            _REGISTERS.present_alarm: alarm,
            _REGISTERS.feedback_position: steps,
            COMMAND_POSITION: self._target_steps,
            _REGISTERS.feedback_speed: round(rate_deg_s * self._steps_per_degree),
        }
        for address, value in monitors.items():
            registers[address - start_address : address - start_address + 2] = int32_to_registers(
                value, self._word_order
            )


class ModbusDrives:
    """Three simulated AZ drives on ``bench`` (see the module docstring), faults read live."""

    def __init__(
        self,
        bench: SimBench,
        faults: Faults,
        device_ids: Sequence[int] = (1, 2, 3),
        steps_per_degree: Sequence[float] = (1000.0, 1000.0, 1000.0),
        word_order: WordOrder = "big",
    ) -> None:
        if len(device_ids) != 3 or len(set(device_ids)) != 3:
            raise ValueError(f"device_ids: three different ids, got {list(device_ids)}")
        if not all(1 <= device_id <= MAX_DEVICE_ID for device_id in device_ids):
            raise ValueError(f"device_ids must be 1..{MAX_DEVICE_ID}, got {list(device_ids)}")
        if len(steps_per_degree) != 3 or not all(
            math.isfinite(s) and s > 0.0 for s in steps_per_degree
        ):
            raise ValueError(f"steps_per_degree: three positive values, got {steps_per_degree}")
        if word_order not in ("big", "little"):
            raise ValueError(f"word_order must be 'big' or 'little', got {word_order!r}")
        self.bench = bench
        self.faults = faults
        self.device_ids = tuple(device_ids)
        self._drives = tuple(
            _SimDrive(bench, axis, steps_per_degree[axis], word_order) for axis in range(3)
        )
        self._servers: list[ModbusTcpServer] = []
        self._watch: asyncio.Task[None] | None = None

    async def start_tcp(self, host: str = "127.0.0.1") -> int:
        """Serve Modbus TCP on a free port of ``host``; the port."""
        return await self._serve(host, FramerType.SOCKET)

    async def start_rtu(self, host: str = "127.0.0.1") -> int:
        """Serve Modbus RTU framing (CRC) over TCP on a free port of ``host``; the port."""
        return await self._serve(host, FramerType.RTU)

    def raise_alarm(self, axis: int, code: int) -> None:
        """Put the drive of ``axis`` (0 outer .. 2 inner) in alarm ``code`` until its ALM-RST."""
        if not 0 < code <= 0xFFFF:
            raise ValueError(f"alarm code must be 1..0xFFFF, got {code}")
        self._drives[axis].raise_alarm(code)

    async def stop(self) -> None:
        """Close every server and connection."""
        if self._watch is not None:
            self._watch.cancel()
            await asyncio.gather(self._watch, return_exceptions=True)
            self._watch = None
        for server in self._servers:
            await server.shutdown()  # type: ignore[no-untyped-call]  # unannotated in pymodbus
        self._servers.clear()

    async def _serve(self, host: str, framer: FramerType) -> int:
        devices = [
            SimDevice(device_id, simdata=drive.simdata(), action=drive.action)
            for device_id, drive in zip(self.device_ids, self._drives, strict=True)
        ]
        server = ModbusTcpServer(
            devices, framer=framer, address=(host, 0), trace_pdu=cast(TraceHook, self._screen)
        )
        await server.serve_forever(background=True)
        listener = server.transport
        if not isinstance(listener, asyncio.Server):
            raise RuntimeError(f"Modbus server on {host} did not start listening")
        self._servers.append(server)
        if self._watch is None:
            self._watch = asyncio.create_task(self._watch_faults())
        return int(listener.sockets[0].getsockname()[1])

    def _screen(self, sending: bool, pdu: ModbusPDU) -> ModbusPDU | None:
        """pymodbus's PDU trace hook: a received PDU turned into None gets no reply."""
        if sending:
            return pdu
        if self.faults.stall_table or self.faults.drop_table_link:
            return None
        return pdu if pdu.dev_id in self.device_ids else None

    async def _watch_faults(self) -> None:
        while True:
            if self.faults.drop_table_link:
                for server in self._servers:
                    for connection in list(server.active_connections.values()):
                        connection.close()
            await asyncio.sleep(WATCH_PERIOD_S)
