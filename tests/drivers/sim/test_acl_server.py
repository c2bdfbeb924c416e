"""The ACL server on TCP and on a pty, spoken to with raw streams and pyserial."""

from __future__ import annotations

import asyncio
import re
from collections.abc import Awaitable, Callable

import pytest
import serial

from turncal.drivers.sim.acl_server import IDN
from turncal.drivers.sim.axis import AxisLimits
from turncal.drivers.sim.bench import SimBench, TableCommand
from turncal.drivers.sim.imu_model import Site
from turncal.drivers.sim.servers import ServerUrls, SimServers

SITE = Site(latitude_deg=44.82, gravity_m_s2=9.80605)
CONTINUOUS = AxisLimits(rate_max_deg_s=300.0, accel_max_deg_s2=200.0)
BOUNDED = AxisLimits(300.0, 200.0, position_min_deg=-100.0, position_max_deg=100.0)
SPEED = 100.0
REPLY_TIMEOUT_S = 2.0

Body = Callable[[SimBench, SimServers, ServerUrls], Awaitable[None]]


def run(body: Body, acl_axes: tuple[int, int, int] = (1, 2, 3), ptys: bool = False) -> None:
    """Run ``body`` against fresh servers on a fresh bench (outer, middle bounded, inner)."""

    async def main() -> None:
        bench = SimBench(SITE, limits=(CONTINUOUS, BOUNDED, CONTINUOUS), speed=SPEED)
        servers = SimServers(bench, acl_axes=acl_axes)
        urls = await servers.start(ptys=ptys)
        try:
            await asyncio.wait_for(body(bench, servers, urls), 5.0)
        finally:
            await servers.stop()

    asyncio.run(main())


class Client:
    """A raw ACL client on TCP."""

    def __init__(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        self.reader = reader
        self.writer = writer

    @classmethod
    async def connect(cls, url: str) -> Client:
        host, port = url.removeprefix("socket://").rsplit(":", 1)
        return cls(*await asyncio.open_connection(host, int(port)))

    async def send(self, line: str, end: str = "\n") -> None:
        self.writer.write((line + end).encode())
        await self.writer.drain()

    async def ask(self, line: str) -> str:
        await self.send(line)
        reply = await asyncio.wait_for(self.reader.readline(), REPLY_TIMEOUT_S)
        assert reply.endswith(b"\n"), reply
        return reply.decode().removesuffix("\n")

    async def esr(self) -> int:
        return int(await self.ask("*ESR?"))

    async def closed_by_server(self) -> bool:
        try:
            data = await asyncio.wait_for(self.reader.read(100), REPLY_TIMEOUT_S)
        except ConnectionError:
            return True
        return data == b""

    async def wait_complete(self) -> None:
        for _ in range(1000):
            if int(await self.ask("*STB?")) & 8:
                return
            await asyncio.sleep(0.002)
        raise AssertionError("profiles did not complete")

    def close(self) -> None:
        self.writer.close()


def floats(reply: str) -> list[float]:
    return [float(value) for value in reply.split(";")]


SETTLED = pytest.approx  # readings after a move still carry the servo's settle wobble


def moves(bench: SimBench, name: str = "move_to") -> list[TableCommand]:
    return [command for command in bench.commands if command.name == name]


def test_idn_in_any_case() -> None:
    async def body(bench: SimBench, servers: SimServers, urls: ServerUrls) -> None:
        client = await Client.connect(urls["turntable"])
        assert await client.ask("*IDN?") == IDN
        assert await client.ask("*idn?") == IDN
        await client.send("*IDN?", end="\r\n")
        assert await client.reader.readline() == (IDN + "\n").encode()
        client.close()

    run(body)


def test_long_and_short_forms_and_case() -> None:
    async def body(bench: SimBench, servers: SimServers, urls: ServerUrls) -> None:
        client = await Client.connect(urls["turntable"])
        await client.send(":Interlock:Close ALL")
        await client.send(":mode:position 1;Pos 2;p 3")
        await client.send(":Demand:Position 1,5;:dem:pos 2,-5;:D:P 3,7.5e0")
        assert await client.esr() == 0
        await client.wait_complete()
        reply = await client.ask(":Read:Position? 1;:read:POS? 2;:R:P? 3")
        assert floats(reply) == SETTLED([5.0, -5.0, 7.5], abs=1e-3)
        client.close()

    run(body)


def test_combined_line_moves_all_axes_at_one_instant() -> None:
    async def body(bench: SimBench, servers: SimServers, urls: ServerUrls) -> None:
        client = await Client.connect(urls["turntable"])
        await client.send(":I:C 1;C 2;C 3")
        before = bench.now()
        await client.send(":M:P 1;P 2;P 3;:D:P 1,10;P 2,20;P 3,30")
        assert await client.esr() == 0
        (move,) = moves(bench)
        assert move.args == (10.0, 20.0, 30.0) and move.accepted
        assert before <= move.sim_time_s <= bench.now()
        await client.send(":D:P 2,-5")  # the other axes keep their demands
        assert await client.esr() == 0
        assert moves(bench)[-1].args == (10.0, -5.0, 30.0)
        await client.send(":M:R ALL;:D:R 1,50;R 3,-20")  # the bounded middle axis at rate 0
        assert await client.esr() == 0
        (run_at,) = moves(bench, "run_at")
        assert run_at.args == (50.0, 0.0, -20.0)
        client.close()

    run(body)


def test_axis_numbers_map_to_bench_axes() -> None:
    async def body(bench: SimBench, servers: SimServers, urls: ServerUrls) -> None:
        client = await Client.connect(urls["turntable"])
        await client.send(":I:C ALL;:M:P ALL;:D:P 1,10;P 2,20;P 3,30")
        assert await client.esr() == 0
        assert moves(bench)[-1].args == (30.0, 20.0, 10.0)
        await client.wait_complete()
        assert floats(await client.ask(":R:P? 1;P? 3")) == SETTLED([10.0, 30.0], abs=1e-3)
        client.close()

    run(body, acl_axes=(3, 2, 1))


def test_query_line_returns_six_values() -> None:
    async def body(bench: SimBench, servers: SimServers, urls: ServerUrls) -> None:
        client = await Client.connect(urls["turntable"])
        await client.send(":I:C ALL;:M:P ALL;:D:P 1,10;P 2,20;P 3,30")
        await client.wait_complete()
        reply = await client.ask(":R:P? 1;P? 2;P? 3;:R:R? 1;R? 2;R? 3")
        values = reply.split(";")
        assert len(values) == 6
        assert all(re.fullmatch(r"-?\d+\.\d{6}", value) for value in values)
        assert floats(reply)[:3] == SETTLED([10.0, 20.0, 30.0], abs=1e-3)
        assert floats(reply)[3:] == SETTLED([0.0, 0.0, 0.0], abs=0.05)
        client.close()

    run(body)


def test_out_of_limit_demand_sets_esr_16_and_reading_clears_it() -> None:
    async def body(bench: SimBench, servers: SimServers, urls: ServerUrls) -> None:
        client = await Client.connect(urls["turntable"])
        await client.send(":D:P 1,10")  # interlock open: refused
        assert await client.esr() == 16
        await client.send(":I:C ALL;:M:P ALL;:D:P 2,150")
        assert await client.ask("*ESR?;*ESR?") == "16;0"
        assert await client.esr() == 0
        assert [move.accepted for move in moves(bench)] == [False]  # the 150 deg demand
        assert await client.ask(":R:P? 2") == "0.000000"
        client.close()

    run(body)


def test_unknown_command_sets_esr_32_and_does_nothing() -> None:
    async def body(bench: SimBench, servers: SimServers, urls: ServerUrls) -> None:
        client = await Client.connect(urls["turntable"])
        for line in (":X:Y 1", ":D:P,1,10", ":R:P? ALL", ":D:P 4,1", ":U:F BINARY", "P 1"):
            await client.send(line)
            assert await client.esr() == 32, line
        await client.send(":I:C ALL;:M:P ALL;:D:P 1,10;:R:P? 1;:Bogus")  # no reply, no effect
        assert await client.ask("*ESR?") == "32"
        assert bench.commands == []
        client.close()

    run(body)


def test_stb_profile_complete_bit_follows_the_move() -> None:
    async def body(bench: SimBench, servers: SimServers, urls: ServerUrls) -> None:
        client = await Client.connect(urls["turntable"])
        assert await client.ask("*STB?") == "8"
        assert await client.ask(":I:C ALL;:M:P ALL;:D:P 1,90;*STB?") == "0"
        await client.wait_complete()
        stb, position = floats(await client.ask("*STB?;:R:P? 1"))
        assert stb == 8 and position == SETTLED(90.0, abs=1e-3)
        client.close()

    run(body)


def test_interlock_fault_bit_and_clearing() -> None:
    async def body(bench: SimBench, servers: SimServers, urls: ServerUrls) -> None:
        client = await Client.connect(urls["turntable"])
        await client.send(":I:C ALL")
        servers.faults.open_interlock = True
        assert int(await client.ask("*STB?")) & 1
        assert await client.ask(":I:C ALL;*ESR?") == "16"  # the cause is still there
        servers.faults.open_interlock = False
        assert await client.ask(":I:R;:I:C ALL;*ESR?;*STB?") == "0;8"
        client.close()

    run(body)


def test_refuse_next_command_refuses_one_line() -> None:
    async def body(bench: SimBench, servers: SimServers, urls: ServerUrls) -> None:
        client = await Client.connect(urls["turntable"])
        servers.faults.refuse_next_command = True
        assert await client.ask(":I:C ALL;*ESR?") == "16"
        assert not servers.faults.refuse_next_command
        assert await client.ask(":I:C ALL;*ESR?") == "0"
        assert [command.name for command in bench.commands] == ["close_interlock"]
        client.close()

    run(body)


def test_pty_answers_idn() -> None:
    def ask(path: str) -> bytes:
        with serial.Serial(path, 115200, timeout=REPLY_TIMEOUT_S) as port:
            port.write(b"*IDN?\r\n")
            line: bytes = port.readline()
            return line

    async def body(bench: SimBench, servers: SimServers, urls: ServerUrls) -> None:
        reply = await asyncio.to_thread(ask, urls["turntable_pty"])
        assert reply == (IDN + "\n").encode()

    run(body, ptys=True)


def test_dropped_link_refuses_and_restored_link_accepts() -> None:
    async def body(bench: SimBench, servers: SimServers, urls: ServerUrls) -> None:
        client = await Client.connect(urls["turntable"])
        assert await client.ask("*IDN?") == IDN
        servers.faults.drop_table_link = True
        assert await client.closed_by_server()
        refused = await Client.connect(urls["turntable"])
        assert await refused.closed_by_server()
        servers.faults.drop_table_link = False
        again = await Client.connect(urls["turntable"])
        assert await again.ask("*IDN?") == IDN
        for each in (client, refused, again):
            each.close()

    run(body)


def test_stalled_table_keeps_the_connection_but_answers_nothing() -> None:
    async def body(bench: SimBench, servers: SimServers, urls: ServerUrls) -> None:
        client = await Client.connect(urls["turntable"])
        servers.faults.stall_table = True
        await client.send("*IDN?")
        try:
            reply = await asyncio.wait_for(client.reader.readline(), 0.2)
        except TimeoutError:
            reply = None
        assert reply is None
        servers.faults.stall_table = False
        assert await client.ask("*STB?") == "8"
        client.close()

    run(body)
