"""Modbus client link (TCP, or RTU over a serial port or any pyserial URL) on pymodbus.

The only module of ``drivers`` that imports pymodbus's client side. Every
request waits at most ``timeout_s`` (pymodbus's own timeout, ``retries``
repeats, default none, so a dead device fails fast); an exception response
raises ``ModbusExceptionResponse`` naming the function, address, device id and
code, no reply raises ``ModbusTimeout``. 32-bit values use pymodbus's
``convert_to_registers`` / ``convert_from_registers``.
"""

from __future__ import annotations

from collections.abc import Awaitable, Callable, Sequence
from typing import Literal

from pymodbus.client import AsyncModbusSerialClient, AsyncModbusTcpClient
from pymodbus.exceptions import ConnectionException, ModbusException, ModbusIOException
from pymodbus.framer import FramerType
from pymodbus.pdu import ModbusPDU

from turncal.drivers.link import SerialSettings

ModbusTransport = Literal["tcp", "rtu"]
WordOrder = Literal["big", "little"]

READ_HOLDING_REGISTERS = 3
WRITE_MULTIPLE_REGISTERS = 16
FUNCTION_NAMES = {
    READ_HOLDING_REGISTERS: "read holding registers",
    WRITE_MULTIPLE_REGISTERS: "write multiple registers",
}
EXCEPTION_NAMES = {
    1: "ILLEGAL FUNCTION",
    2: "ILLEGAL DATA ADDRESS",
    3: "ILLEGAL DATA VALUE",
    4: "SERVER DEVICE FAILURE",
    5: "ACKNOWLEDGE",
    6: "SERVER DEVICE BUSY",
    7: "NEGATIVE ACKNOWLEDGE",
    8: "MEMORY PARITY ERROR",
    10: "GATEWAY PATH UNAVAILABLE",
    11: "GATEWAY TARGET DEVICE FAILED TO RESPOND",
}
"""Exception codes by their names in the Modbus application protocol specification."""

_INT32 = AsyncModbusTcpClient.DATATYPE.INT32
INT32_MIN = -(1 << 31)
INT32_MAX = (1 << 31) - 1


class ModbusError(Exception):
    """A Modbus request failed: link down, malformed reply, or an exception response."""


class ModbusTimeout(ModbusError):
    """No reply within the timeout."""


class ModbusExceptionResponse(ModbusError):
    """The device answered with an exception response."""

    def __init__(self, function_code: int, address: int, device_id: int, code: int) -> None:
        self.function_code = function_code
        self.address = address
        self.device_id = device_id
        self.code = code
        self.code_name = EXCEPTION_NAMES.get(code, "unknown exception")
        function = FUNCTION_NAMES.get(function_code, "function")
        super().__init__(
            f"device {device_id}: {function} (FC{function_code}) at 0x{address:04X} refused: "
            f"exception {code} {self.code_name}"
        )


def int32_to_registers(value: int, word_order: WordOrder) -> list[int]:
    """A signed 32-bit value as two registers in ``word_order`` ("big": upper word first)."""
    if not INT32_MIN <= value <= INT32_MAX:
        raise ValueError(f"{value} does not fit a signed 32-bit register pair")
    return AsyncModbusTcpClient.convert_to_registers(value, _INT32, word_order=word_order)


def int32_from_registers(registers: Sequence[int], word_order: WordOrder) -> int:
    """The signed 32-bit value of two registers in ``word_order``."""
    value = AsyncModbusTcpClient.convert_from_registers(
        list(registers), _INT32, word_order=word_order
    )
    assert isinstance(value, int)
    return value


def _tcp_address(target: str) -> tuple[str, int]:
    host, _, port = target.rpartition(":")
    if not host or not port.isdigit():
        raise ValueError(f"Modbus TCP target must be HOST:PORT, got {target!r}")
    return host, int(port)


class ModbusLink:
    """One Modbus master link: ``target`` is ``HOST:PORT`` (tcp) or a serial port / URL (rtu).

    ``settings`` are the RTU line settings (ignored by ``socket://`` and TCP).
    Not reconnected automatically: after a lost link, ``close`` then ``connect``.
    """

    def __init__(
        self,
        target: str,
        transport: ModbusTransport,
        timeout_s: float,
        settings: SerialSettings | None = None,
        retries: int = 0,
    ) -> None:
        if transport not in ("tcp", "rtu"):
            raise ValueError(f"transport must be 'tcp' or 'rtu', got {transport!r}")
        if not timeout_s > 0.0:
            raise ValueError(f"timeout_s must be positive, got {timeout_s}")
        if retries < 0:
            raise ValueError(f"retries must be >= 0, got {retries}")
        line = settings or SerialSettings()
        if line.stopbits not in (1, 2):
            raise ValueError(f"stopbits must be 1 or 2 for a Modbus RTU line, got {line.stopbits}")
        if transport == "tcp":
            _tcp_address(target)
        self.target = target
        self.transport = transport
        self.timeout_s = timeout_s
        self.settings = line
        self.retries = retries
        self._client: AsyncModbusTcpClient | AsyncModbusSerialClient | None = None

    def _new_client(self) -> AsyncModbusTcpClient | AsyncModbusSerialClient:
        if self.transport == "tcp":
            host, port = _tcp_address(self.target)
            return AsyncModbusTcpClient(
                host,
                port=port,
                timeout=self.timeout_s,
                retries=self.retries,
                reconnect_delay=0.0,
            )
        line = self.settings
        return AsyncModbusSerialClient(
            self.target,
            framer=FramerType.RTU,
            baudrate=line.baudrate,
            bytesize=line.bytesize,
            parity=line.parity,
            stopbits=int(line.stopbits),
            timeout=self.timeout_s,
            retries=self.retries,
            reconnect_delay=0.0,
        )

    async def connect(self) -> None:
        """Open the link (TCP connect or port open), within ``timeout_s``."""
        await self.close()
        client = self._new_client()
        try:
            connected = await client.connect()
        except (ModbusException, OSError, ValueError) as error:  # pyserial: bad URL or port
            client.close()
            raise ModbusError(
                f"cannot open Modbus {self.transport} {self.target}: {error}"
            ) from None
        if not connected:
            client.close()
            raise ModbusError(f"cannot open Modbus {self.transport} {self.target}")
        self._client = client

    async def read_registers(self, device_id: int, address: int, count: int) -> list[int]:
        """FC3: ``count`` holding registers from ``address`` of ``device_id``."""
        client = self._connected()
        reply = await self._exchange(
            READ_HOLDING_REGISTERS,
            address,
            device_id,
            lambda: client.read_holding_registers(address, count=count, device_id=device_id),
        )
        registers = list(reply.registers)
        if len(registers) != count:
            raise ModbusError(
                f"device {device_id}: read of {count} registers at 0x{address:04X} "
                f"returned {len(registers)}"
            )
        return registers

    async def write_registers(self, device_id: int, address: int, values: Sequence[int]) -> None:
        """FC16: ``values`` to the holding registers from ``address`` of ``device_id``."""
        client = self._connected()
        reply = await self._exchange(
            WRITE_MULTIPLE_REGISTERS,
            address,
            device_id,
            lambda: client.write_registers(address, list(values), device_id=device_id),
        )
        if (reply.address, reply.count) != (address, len(values)):
            raise ModbusError(
                f"device {device_id}: write of {len(values)} registers at 0x{address:04X} "
                f"acknowledged as {reply.count} at 0x{reply.address:04X}"
            )

    async def close(self) -> None:
        """Close the link (no effect when closed)."""
        client, self._client = self._client, None
        if client is not None:
            client.close()

    def _connected(self) -> AsyncModbusTcpClient | AsyncModbusSerialClient:
        if self._client is None:
            raise ModbusError(f"Modbus {self.transport} {self.target}: not connected")
        return self._client

    async def _exchange(
        self,
        function_code: int,
        address: int,
        device_id: int,
        request: Callable[[], Awaitable[ModbusPDU]],
    ) -> ModbusPDU:
        """Run a pymodbus request; typed errors for silence, a lost link, an exception."""
        function = FUNCTION_NAMES[function_code]
        where = f"device {device_id}: {function} at 0x{address:04X}"
        try:
            reply = await request()
        except ModbusIOException:  # pymodbus: no reply, or none from this device
            raise ModbusTimeout(f"{where}: no valid reply within {self.timeout_s:g} s") from None
        except ConnectionException:
            raise ModbusError(f"{where}: link to {self.target} lost") from None
        except ModbusException as error:
            raise ModbusError(f"{where}: {error}") from None
        if reply.isError():
            raise ModbusExceptionResponse(function_code, address, device_id, reply.exception_code)
        return reply
