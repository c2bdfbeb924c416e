"""ByteLink against a loopback TCP peer: chunks with arrival times, timeouts, a lost peer."""

import asyncio
import time

import pytest

from turncal.drivers.link import ByteLink, LinkError, LinkTimeout


async def echo_server() -> tuple[asyncio.Server, int]:
    async def handle(reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        while data := await reader.read(1024):
            if data == b"bye\n":
                break
            writer.write(data)
            await writer.drain()
        writer.close()

    server = await asyncio.start_server(handle, "127.0.0.1", 0)
    return server, server.sockets[0].getsockname()[1]


def test_round_trip_timeout_and_lost_peer() -> None:
    async def scenario() -> None:
        server, port = await echo_server()
        link = ByteLink(f"socket://127.0.0.1:{port}")
        await link.open()
        sent = time.monotonic()
        await link.write(b"*IDN?\n")
        received = b""
        while not received.endswith(b"\n"):
            chunk = await link.read(2.0)
            assert chunk.host_time_s >= sent
            received += chunk.data
        assert received == b"*IDN?\n"
        with pytest.raises(LinkTimeout, match=r"nothing received within 0\.1 s"):
            await link.read(0.1)
        await link.write(b"bye\n")
        with pytest.raises(LinkError, match="link lost"):
            await link.read(2.0)
        await link.close()
        server.close()
        await server.wait_closed()

    asyncio.run(scenario())


def test_unreachable_port_is_a_clear_error() -> None:
    async def scenario() -> None:
        with pytest.raises(LinkError, match=r"cannot open socket://127\.0\.0\.1:1"):
            await ByteLink("socket://127.0.0.1:1").open()

    asyncio.run(scenario())
