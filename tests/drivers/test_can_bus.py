"""CAN bus URLs: the schemes, malformed URLs named, a silent socketcand peer bounded."""

import asyncio
import re

import pytest

from tests.support.transcript import Peer
from turncal.drivers.can_bus import CanOpenTimeout, CanUrlError, open_bus, open_bus_within


@pytest.mark.parametrize(
    ("url", "message"),
    [
        ("tcp://127.0.0.1:1", "scheme must be one of"),
        ("socketcand://127.0.0.1/can0", "expected socketcand://HOST:PORT/CHANNEL"),
        ("socketcand://127.0.0.1:29536", "expected socketcand://HOST:PORT/CHANNEL"),
        ("slcan://?bitrate=500000", "expected slcan://DEVICE?bitrate=N"),
        ("slcan:///dev/ttyACM0?bitrate=fast", "bitrate must be an integer"),
        ("virtual://", "expected virtual://CHANNEL"),
    ],
)
def test_malformed_urls_are_named(url: str, message: str) -> None:
    with pytest.raises(CanUrlError, match=re.escape(message)) as error:
        open_bus(url)
    assert repr(url) in str(error.value)


def test_virtual_bus_opens() -> None:
    bus = open_bus("virtual://can-bus-test")
    assert bus.channel_info
    bus.shutdown()


def test_a_peer_that_never_greets_times_out() -> None:
    async def scenario() -> None:
        async with Peer([]) as peer:  # accepts, never says "< hi >", and hears nothing
            with pytest.raises(CanOpenTimeout, match=r"did not open within 0\.3 s"):
                await open_bus_within(f"socketcand://127.0.0.1:{peer.port}/can0", 0.3)

    asyncio.run(scenario())
