"""ByteLink against a scripted loopback peer: chunks with arrival times, timeouts, a lost peer."""

import asyncio
import time

import pytest

from tests.support.transcript import Peer
from turncal.drivers.link import ByteLink, LinkError, LinkTimeout


def test_round_trip_timeout_and_lost_peer() -> None:
    script = [(b"*IDN?\n", b"*IDN?\n"), (b"bye\n", None)]  # an echo, then a hang-up

    async def scenario() -> None:
        async with Peer(script, close_at_end=True) as peer:
            link = ByteLink(peer.url)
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

    asyncio.run(scenario())


def test_unreachable_port_is_a_clear_error() -> None:
    async def scenario() -> None:
        with pytest.raises(LinkError, match=r"cannot open socket://127\.0\.0\.1:1"):
            await ByteLink("socket://127.0.0.1:1").open()

    asyncio.run(scenario())
