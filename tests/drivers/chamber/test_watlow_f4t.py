"""WatlowF4t against a scripted loopback TCP peer that checks the exact command bytes."""

import asyncio
from collections.abc import Awaitable, Callable

import pytest

from tests.support.transcript import Peer, Script
from turncal.drivers.chamber import Chamber, ChamberError, ChamberTimeout
from turncal.drivers.chamber.watlow_f4t import WatlowF4t

CONNECT: Script = [(b":UNIT:TEMPERATURE C\n", None), (b":UNIT:TEMPERATURE?\n", b"C\r\n")]


def run(
    script: Script, body: Callable[[WatlowF4t], Awaitable[None]], timeout_s: float = 1.0
) -> None:
    async def scenario() -> None:
        async with Peer(CONNECT + script) as peer:
            chamber = WatlowF4t(peer.url, timeout_s)
            assert isinstance(chamber, Chamber)
            await chamber.connect()
            try:
                await body(chamber)
            finally:
                await chamber.close()

    asyncio.run(asyncio.wait_for(scenario(), 5.0))


def test_a_ramped_set_point_is_written_and_read_back() -> None:
    script: Script = [
        (b":SOURCE:CLOOP1:RSCALE MINUTES\n", None),
        (b":SOURCE:CLOOP1:RSCALE?\n", b"MINUTES\r\n"),
        (b":SOURCE:CLOOP1:RRATE 2.5\n", None),
        (b":SOURCE:CLOOP1:RRATE?\n", b"2.5\r\n"),
        (b":SOURCE:CLOOP1:RACTION SETPOINT\n", None),
        (b":SOURCE:CLOOP1:RACTION?\n", b"SETPOINT\r\n"),
        (b":SOURCE:CLOOP1:SPOINT -40.0\n", None),
        (b":SOURCE:CLOOP1:SPOINT?\n", b"-40.0\r\n"),
        (b":OUTPUT1:STATE ON\n", None),
        (b":OUTPUT1:STATE?\n", b"ON\r\n"),
        (b"*IDN?\n", b"Watlow Electric,F4T,123456,4.0.1\r\n"),
    ]

    async def body(chamber: WatlowF4t) -> None:
        await chamber.set_temperature(-40.0, 2.5)
        info = await chamber.identify()
        assert (info.model, info.serial, info.firmware) == (
            "Watlow Electric F4T",
            "123456",
            "4.0.1",
        )

    run(script, body)


def test_state_reads_each_value_and_an_input_error() -> None:
    script: Script = [
        (b":SOURCE:CLOOP1:PVALUE?\n", b"-999.9\r\n"),
        (b":SOURCE:CLOOP1:SPOINT?\n", b"25.0\r\n"),
        (b":SOURCE:CLOOP1:RACTION?\n", b"OFF\r\n"),
        (b":OUTPUT1:STATE?\n", b"ON\r\n"),
        (b":SOURCE:CLOOP1:ERROR?\n", b"ERROR\r\n"),
    ]

    async def body(chamber: WatlowF4t) -> None:
        state = await chamber.state()
        assert (state.temperature_c, state.setpoint_c, state.ramp_c_per_min) == (-999.9, 25.0, None)
        assert state.conditioning and state.input_error

    run(script, body)


def test_a_set_point_the_controller_did_not_take_is_an_error() -> None:
    script: Script = [
        (b":SOURCE:CLOOP1:RACTION OFF\n", None),
        (b":SOURCE:CLOOP1:RACTION?\n", b"OFF\r\n"),
        (b":SOURCE:CLOOP1:SPOINT 85.0\n", None),
        (b":SOURCE:CLOOP1:SPOINT?\n", b"25.0\r\n"),
    ]

    async def body(chamber: WatlowF4t) -> None:
        with pytest.raises(ChamberError, match=r"SPOINT written 85.0, read back 25"):
            await chamber.set_temperature(85.0, None)
        with pytest.raises(ChamberError, match=r"set point 250.0 degC is outside"):
            await chamber.set_temperature(250.0, None)

    run(script, body)


def test_a_silent_or_garbled_controller_is_named() -> None:
    script: Script = [
        (b":SOURCE:CLOOP1:PVALUE?\n", b"hot\r\n"),
        (b":SOURCE:CLOOP1:PVALUE?\n", None),
    ]

    async def body(chamber: WatlowF4t) -> None:
        with pytest.raises(ChamberError, match=r"PVALUE\? answered 'hot', not a number"):
            await chamber.state()
        with pytest.raises(
            ChamberTimeout, match=r"no reply to ':SOURCE:CLOOP1:PVALUE\?' within 0.2 s"
        ):
            await chamber.state()

    run(script, body, timeout_s=0.2)
