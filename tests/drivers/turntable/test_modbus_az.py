"""AzModbusTurntable against a recording Modbus server: exact registers, refusals, timeouts."""

import asyncio
import functools
from collections.abc import AsyncIterator, Awaitable, Callable
from contextlib import asynccontextmanager
from dataclasses import dataclass, field

import pytest
from pymodbus.constants import ExcCodes
from pymodbus.framer import FramerType
from pymodbus.server import ModbusTcpServer
from pymodbus.simulator import DataType, SimData, SimDevice

from tests.support.transcript import Peer
from turncal.drivers.modbus_client import ModbusExceptionResponse, ModbusLink, ModbusTimeout
from turncal.drivers.turntable.base import (
    CommandRejected,
    DriveFault,
    Turntable,
    TurntableError,
    TurntableTimeout,
)
from turncal.drivers.turntable.modbus_az import AzDrive, AzModbusTurntable, AzRegisters

READY, ALARM, BUSY, IN_POSITION = 1 << 5, 1 << 7, 1 << 8, 1 << 14
STOP, FREE, ALARM_RESET = 1 << 5, 1 << 6, 1 << 7


def words(value: int, order: str = "big") -> list[int]:
    """A signed 32-bit value as two registers, by hand (independent of the driver)."""
    raw = value & 0xFFFFFFFF
    pair = [raw >> 16, raw & 0xFFFF]
    return pair if order == "big" else pair[::-1]


def block(operation: int, position: int, speed: int, accel: int, order: str = "big") -> list[int]:
    """Direct data: data No. 0, type, position, speed, accel, decel, current 100 %, trigger 1."""
    fields = (0, operation, position, speed, accel, accel, 1000, 1)
    return [register for value in fields for register in words(value, order)]


@dataclass
class Recorder:
    """Three AZ register maps at ``base``; records writes, answers reads from ``values``."""

    base: int = 0
    order: str = "big"
    writes: list[tuple[int, int, list[int]]] = field(default_factory=list)
    reads: list[tuple[int, int, int]] = field(default_factory=list)
    values: dict[int, dict[int, int]] = field(default_factory=dict)
    refuse: dict[tuple[int, int], ExcCodes] = field(default_factory=dict)

    def set(self, device: int, address: int, value: int) -> None:
        first, second = words(value, self.order)
        self.values.setdefault(device, {}).update({address: first, address + 1: second})

    def device(self, device_id: int) -> SimDevice:
        base = self.base
        return SimDevice(
            device_id,
            simdata=[
                SimData(base + 0x58, count=18, datatype=DataType.REGISTERS),
                SimData(base + 0x7C, count=6, datatype=DataType.REGISTERS),
                SimData(base + 0x120, count=6, datatype=DataType.REGISTERS),
            ],
            action=functools.partial(self.action, device_id),
        )

    async def action(
        self,
        device_id: int,
        function_code: int,
        start: int,
        address: int,
        count: int,
        registers: list[int],
        values: list[int] | list[bool] | None,
    ) -> ExcCodes | None:
        if values is None:
            self.reads.append((device_id, address, count))
            for wire, value in self.values.get(device_id, {}).items():
                registers[self.base + wire - start] = value
            return None
        self.writes.append((device_id, address, [int(v) for v in values]))
        return self.refuse.get((device_id, address))


@asynccontextmanager
async def serving(recorder: Recorder) -> AsyncIterator[int]:
    server = ModbusTcpServer(
        [recorder.device(i) for i in (1, 2, 3)],
        framer=FramerType.SOCKET,
        address=("127.0.0.1", 0),
    )
    await server.serve_forever(background=True)
    listener = server.transport
    assert isinstance(listener, asyncio.Server)
    try:
        yield int(listener.sockets[0].getsockname()[1])
    finally:
        await server.shutdown()  # type: ignore[no-untyped-call]  # unannotated in pymodbus


def drives(order: str = "big", base: int = 0, wrap: bool = True) -> list[AzDrive]:
    return [
        AzDrive(i, word_order=order, register_base=base, wrap=wrap)  # type: ignore[arg-type]
        for i in (1, 2, 3)
    ]


def play(
    recorder: Recorder,
    body: Callable[[AzModbusTurntable], Awaitable[None]],
    **drive_options: object,
) -> None:
    async def scenario() -> None:
        async with serving(recorder) as port:
            table = AzModbusTurntable(
                f"127.0.0.1:{port}",
                "tcp",
                drives(recorder.order, recorder.base, **drive_options),  # type: ignore[arg-type]
                timeout_s=0.5,
            )
            await table.connect()
            try:
                await body(table)
            finally:
                await table.close()

    asyncio.run(scenario())


def test_driver_implements_the_protocol() -> None:
    assert isinstance(AzModbusTurntable("127.0.0.1:502", "tcp", drives(), 1.0), Turntable)


@pytest.mark.parametrize("order", ["big", "little"])
def test_move_to_writes_one_direct_data_block_per_drive(order: str) -> None:
    recorder = Recorder(order=order)

    async def body(table: AzModbusTurntable) -> None:
        await table.move_to([-1.0, 2.5, 359.9996])
        assert table.last_start_skew_s is not None and table.last_start_skew_s > 0.0

    play(recorder, body)
    speed, accel = 90_000, 180_000  # AzDrive defaults: 90 deg/s, 180 deg/s^2 at 1000 steps/deg
    assert recorder.writes == [
        (1, 0x58, block(1, -1000, speed, accel, order)),
        (2, 0x58, block(1, 2500, speed, accel, order)),
        (3, 0x58, block(1, 360_000, speed, accel, order)),
    ]
    position_words = recorder.writes[0][2][4:6]
    assert position_words == ([0xFFFF, 0xFC18] if order == "big" else [0xFC18, 0xFFFF])


def test_run_at_writes_signed_integer_speeds_in_continuous_operation() -> None:
    recorder = Recorder()

    async def body(table: AzModbusTurntable) -> None:
        await table.run_at([-12.3456, 0.0, 7.5])
        assert (await table.status()).mode == ("rate", "rate", "rate")

    play(recorder, body)
    assert [write[2] for write in recorder.writes] == [
        block(16, 0, -12346, 180_000),
        block(16, 0, 0, 180_000),
        block(16, 0, 7500, 180_000),
    ]
    assert recorder.writes[0][2][6:8] == [0xFFFF, 0xCFC6]


def test_register_base_shifts_every_address() -> None:
    recorder = Recorder(base=0x1000, order="little")
    for device in (1, 2, 3):
        recorder.set(device, 0x7E, READY)

    async def body(table: AzModbusTurntable) -> None:
        await table.close_interlock()
        await table.move_to([1.0, 2.0, 3.0])
        await table.read_axes()

    play(recorder, body)
    assert {address for _, address, _ in recorder.writes} == {0x107C, 0x1058}
    assert recorder.writes[:6] == [
        (1, 0x107C, [ALARM_RESET, 0]),
        (2, 0x107C, [ALARM_RESET, 0]),
        (3, 0x107C, [ALARM_RESET, 0]),
        (1, 0x107C, [0, 0]),
        (2, 0x107C, [0, 0]),
        (3, 0x107C, [0, 0]),
    ]
    feedback = [(d, a, n) for d, a, n in recorder.reads if a >= 0x1120]
    assert feedback == [(1, 0x1120, 6), (2, 0x1120, 6), (3, 0x1120, 6)]
    assert {(a, n) for _, a, n in recorder.reads if a < 0x1120} == {(0x107E, 4)}


def test_read_axes_scales_wraps_and_times_each_drive() -> None:
    recorder = Recorder()
    recorder.set(1, 0x120, 370_000)
    recorder.set(1, 0x124, -2_500)
    recorder.set(2, 0x120, -1_000)
    recorder.set(2, 0x124, 12)
    recorder.set(3, 0x120, -90_000)
    recorder.set(3, 0x124, 0)

    async def body(table: AzModbusTurntable) -> None:
        reading = await table.read_axes()
        assert reading.position_deg == (10.0, 359.0, 270.0)
        assert reading.rate_deg_s == (-2.5, 0.012, 0.0)
        times = reading.times_s()
        assert times[0] < times[1] < times[2]
        assert reading.host_time_s == pytest.approx(sum(times) / 3.0)
        assert reading.round_trip_s >= times[2] - times[0]

    play(recorder, body)


def test_limited_axis_reports_the_signed_position() -> None:
    recorder = Recorder()
    recorder.set(2, 0x120, -1_000)

    async def body(table: AzModbusTurntable) -> None:
        assert (await table.read_axes()).position_deg[1] == -1.0

    play(recorder, body, wrap=False)


def test_status_bits_give_completion_per_mode() -> None:
    recorder = Recorder()
    for device in (1, 2, 3):
        recorder.set(device, 0x7E, READY | BUSY)

    async def body(table: AzModbusTurntable) -> None:
        await table.move_to([1.0, 2.0, 3.0])
        assert not (await table.status()).profiles_complete
        for device in (1, 2, 3):
            recorder.set(device, 0x7E, READY)
        assert not (await table.status()).profiles_complete  # BUSY off is not IN-POS
        for device in (1, 2, 3):
            recorder.set(device, 0x7E, READY | IN_POSITION)
        assert (await table.status()).profiles_complete
        await table.run_at([1.0, 0.0, 0.0])
        recorder.set(1, 0x7E, READY | BUSY)
        assert not (await table.status()).profiles_complete
        recorder.set(1, 0x7E, READY)
        status = await table.status()
        assert status.profiles_complete and not status.interlock_closed  # never closed

    play(recorder, body)


def test_alarm_raises_drive_fault_with_axis_and_code() -> None:
    recorder = Recorder()
    recorder.set(3, 0x7E, ALARM)
    recorder.set(3, 0x80, 0x30)

    async def body(table: AzModbusTurntable) -> None:
        for call in (table.status, table.read_axes):
            with pytest.raises(DriveFault, match=r"inner axis drive fault: AZ drive 3") as fault:
                await call()
            assert (fault.value.axis, fault.value.code) == ("inner", 0x30)
        with pytest.raises(DriveFault, match="still in alarm after ALM-RST"):
            await table.close_interlock()

    play(recorder, body)


def test_refused_start_names_axis_value_and_exception() -> None:
    recorder = Recorder(refuse={(2, 0x58): ExcCodes.ILLEGAL_VALUE})

    async def body(table: AzModbusTurntable) -> None:
        with pytest.raises(CommandRejected) as refused:
            await table.run_at([1.0, 600.0, 3.0])
        message = str(refused.value)
        assert "middle axis (drive 2) refused 600.0 deg/s" in message
        assert "exception 3 ILLEGAL DATA VALUE" in message
        assert (await table.status()).mode == ("rate", "off", "off")

    play(recorder, body)
    assert [device for device, address, _ in recorder.writes if address == 0x58] == [1, 2]


def test_refused_start_of_a_drive_in_alarm_is_a_drive_fault() -> None:
    recorder = Recorder(refuse={(1, 0x58): ExcCodes.DEVICE_FAILURE})
    recorder.set(1, 0x7E, ALARM)
    recorder.set(1, 0x80, 0x68)

    async def body(table: AzModbusTurntable) -> None:
        with pytest.raises(DriveFault) as fault:
            await table.move_to([1.0, 2.0, 3.0])
        assert (fault.value.axis, fault.value.code) == ("outer", 0x68)

    play(recorder, body)


def test_safe_stop_stops_then_frees_every_drive_and_raises_the_first_failure() -> None:
    recorder = Recorder(refuse={(2, 0x7C): ExcCodes.DEVICE_BUSY})

    async def body(table: AzModbusTurntable) -> None:
        with pytest.raises(TurntableError, match=r"middle axis \(AZ drive 2\).*DEVICE BUSY"):
            await table.safe_stop()

    play(recorder, body)
    commands = [(device, values) for device, address, values in recorder.writes]
    assert commands == [
        (1, [0, STOP]),
        (2, [0, STOP]),
        (3, [0, STOP]),
        (1, [0, STOP | FREE]),
        (2, [0, STOP | FREE]),
        (3, [0, STOP | FREE]),
    ]


def test_link_errors_name_function_address_device_and_code() -> None:
    async def scenario() -> None:
        async with serving(Recorder()) as port:
            link = ModbusLink(f"127.0.0.1:{port}", "tcp", timeout_s=0.5)
            await link.connect()
            try:
                with pytest.raises(ModbusExceptionResponse) as refused:
                    await link.read_registers(2, 0x0200, 2)
                assert str(refused.value) == (
                    "device 2: read holding registers (FC3) at 0x0200 refused: "
                    "exception 2 ILLEGAL DATA ADDRESS"
                )
                assert (refused.value.device_id, refused.value.code) == (2, 2)
            finally:
                await link.close()

    asyncio.run(scenario())


def mbap(received: bytes) -> int | None:
    """Modbus TCP framing: the 6-byte MBAP header counts the bytes that follow it."""
    return 6 + int.from_bytes(received[4:6], "big") if len(received) >= 6 else None


def test_silent_peer_times_out() -> None:
    # transaction 1 of a new client, unit 1, FC3 at 0x0120: 2 registers, then 6 (a drive's reading)
    read_2 = bytes.fromhex("0001 0000 0006 01 03 0120 0002")
    read_6 = bytes.fromhex("0001 0000 0006 01 03 0120 0006")

    async def scenario() -> None:
        async with Peer([(read_2, None)], framing=mbap) as peer:
            link = ModbusLink(f"127.0.0.1:{peer.port}", "tcp", timeout_s=0.1)
            await link.connect()
            with pytest.raises(ModbusTimeout, match="device 1: read holding registers at 0x0120"):
                await link.read_registers(1, 0x0120, 2)
            await link.close()
        async with Peer([(read_6, None)], framing=mbap) as peer:
            table = AzModbusTurntable(f"127.0.0.1:{peer.port}", "tcp", drives(), timeout_s=0.1)
            await table.connect()
            with pytest.raises(TurntableTimeout, match=r"outer axis \(AZ drive 1\)"):
                await table.read_axes()
            await table.close()

    asyncio.run(scenario())


def test_unreachable_port_is_a_turntable_error() -> None:
    async def scenario() -> None:
        table = AzModbusTurntable("127.0.0.1:1", "tcp", drives(), timeout_s=0.5)
        with pytest.raises(TurntableError, match=r"cannot open Modbus tcp 127\.0\.0\.1:1"):
            await table.connect()

    asyncio.run(scenario())


def test_values_beyond_32_bits_are_rejected_before_sending() -> None:
    recorder = Recorder()

    async def body(table: AzModbusTurntable) -> None:
        with pytest.raises(CommandRejected, match=r"inner axis 3000000\.0 deg"):
            await table.move_to([0.0, 0.0, 3.0e6])

    play(recorder, body)
    assert recorder.writes == []


@pytest.mark.parametrize(
    ("options", "field_name"),
    [
        ({"device_id": 0}, "device_id"),
        ({"device_id": 248}, "device_id"),
        ({"device_id": 1, "steps_per_degree": 0.0}, "steps_per_degree"),
        ({"device_id": 1, "word_order": "middle"}, "word_order"),
        ({"device_id": 1, "register_base": 0xFF00}, "register_base"),
        ({"device_id": 1, "current_permille": 1001}, "current_permille"),
        ({"device_id": 1, "speed_deg_s": -1.0}, "speed_deg_s"),
    ],
)
def test_drive_data_is_validated(options: dict[str, object], field_name: str) -> None:
    with pytest.raises(ValueError, match=field_name):
        AzDrive(**options)  # type: ignore[arg-type]


def test_table_needs_three_different_drives() -> None:
    with pytest.raises(ValueError, match="three different device ids"):
        AzModbusTurntable("127.0.0.1:502", "tcp", [AzDrive(1), AzDrive(1), AzDrive(2)], 1.0)
    with pytest.raises(ValueError, match="one AzDrive per axis"):
        AzModbusTurntable("127.0.0.1:502", "tcp", [AzDrive(1)], 1.0)
    assert AzRegisters().trigger == 0x66
