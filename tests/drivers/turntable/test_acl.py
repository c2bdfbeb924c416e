"""AclTurntable against scripted transcripts: exact lines, ESR refusals, framing, timeouts."""

import asyncio
import time
from collections.abc import Awaitable, Callable

import pytest

from tests.support.transcript import Peer, Script, Step
from turncal.drivers.turntable.acl import AclTurntable
from turncal.drivers.turntable.base import (
    CommandRejected,
    Turntable,
    TurntableError,
    TurntableTimeout,
)

CONNECT: Script = [(b":U:F FLOAT\n", None), (b"*ESR?\n", b"0\n")]
OK = (b"*ESR?\n", b"0\n")
IDN = "Acutronic R&D USA,Acutrol3000,0,A8800-001-01.000-a"
READ_321 = b":R:P? 3;P? 2;P? 1;:R:R? 3;R? 2;R? 1\n"


def play(
    script: Script,
    body: Callable[[AclTurntable, Peer], Awaitable[None]],
    *,
    axes: tuple[int, int, int] = (1, 2, 3),
    timeout_s: float = 0.2,
    close_at_end: bool = False,
) -> None:
    """Connect a driver to a peer playing CONNECT + ``script``, run ``body``, close."""

    async def scenario() -> None:
        async with Peer([*CONNECT, *script], close_at_end=close_at_end) as peer:
            table = AclTurntable(peer.url, axes=axes, timeout_s=timeout_s)
            await table.connect()
            try:
                await body(table, peer)
            finally:
                await table.close()

    asyncio.run(scenario())


def test_connect_refused_format_and_unreachable_port() -> None:
    async def scenario() -> None:
        async with Peer([(b":U:F FLOAT\n", None), (b"*ESR?\n", b"32\n")]) as peer:
            with pytest.raises(CommandRejected, match=r"':U:F FLOAT' rejected: command error"):
                await AclTurntable(peer.url, timeout_s=0.2).connect()
        with pytest.raises(TurntableError, match=r"cannot open socket://127\.0\.0\.1:1"):
            await AclTurntable("socket://127.0.0.1:1").connect()

    asyncio.run(scenario())


def test_move_to_sends_mode_once_then_one_demand_line() -> None:
    async def body(table: AclTurntable, peer: Peer) -> None:
        await table.move_to([10.0, -20.5, 0.125])
        await table.move_to([1.0, 2.0, 3.0])
        await table.run_at([0.0, 0.0, 30.0])
        assert (await table.status()).mode == ("rate", "rate", "rate")

    play(
        [
            (b":M:P 1;P 2;P 3\n", None),
            OK,
            (b":D:P 1,10.000000;P 2,-20.500000;P 3,0.125000\n", None),
            OK,
            (b":D:P 1,1.000000;P 2,2.000000;P 3,3.000000\n", None),
            OK,
            (b":M:R 1;R 2;R 3\n", None),
            OK,
            (b":D:R 1,0.000000;R 2,0.000000;R 3,30.000000\n", None),
            OK,
            (b"*STB?\n", b"8\n"),
        ],
        body,
    )


def test_refused_demand_names_the_demand_line() -> None:
    async def body(table: AclTurntable, peer: Peer) -> None:
        with pytest.raises(CommandRejected) as refused:
            await table.move_to([0.0, 0.0, 400.0])
        assert refused.value.command == ":D:P 1,0.000000;P 2,0.000000;P 3,400.000000"
        assert refused.value.reason == "execution error (ESR=16)"
        with pytest.raises(CommandRejected, match="command error \\(ESR=32\\)"):
            await table.run_at([1.0, 2.0, 3.0])
        with pytest.raises(CommandRejected, match="needs 3 finite values"):
            await table.move_to([1.0, 2.0])

    play(
        [
            (b":M:P 1;P 2;P 3\n", None),
            OK,
            (b":D:P 1,0.000000;P 2,0.000000;P 3,400.000000\n", None),
            (b"*ESR?\n", b"16\n"),
            (b":M:R 1;R 2;R 3\n", None),
            (b"*ESR?\n", b"32\n"),
        ],
        body,
    )


def test_identify_interlock_lines_and_status_bits() -> None:
    async def body(table: AclTurntable, peer: Peer) -> None:
        assert isinstance(table, Turntable)
        assert await table.identify() == IDN
        await table.close_interlock()
        status = await table.status()
        assert (status.interlock_closed, status.interlock_fault, status.profiles_complete) == (
            True,
            False,
            True,
        )
        status = await table.status()
        assert (status.interlock_closed, status.interlock_fault, status.profiles_complete) == (
            False,
            True,
            False,
        )
        await table.open_interlock()
        assert not (await table.status()).interlock_closed

    play(
        [
            (b"*IDN?\n", IDN.encode() + b"\n"),
            (b":I:R\n", None),
            OK,
            (b":I:C 3;C 2;C 1\n", None),
            OK,
            (b"*STB?\n", b"8\n"),
            (b"*STB?\n", b"65\r\n"),
            (b":I:O 3;O 2;O 1\n", None),
            OK,
            (b"*STB?\n", b"0\n"),
        ],
        body,
        axes=(3, 2, 1),
    )


def test_read_axes_maps_axes_assembles_split_crlf_reply_and_rejects_malformed() -> None:
    malformed = [b"1;2;3;4;5\n", b"1;2;3;abc;5;6\n", b"abc\n", b"1;2;3;nan;5;6\n"]

    async def body(table: AclTurntable, peer: Peer) -> None:
        before = time.monotonic()
        reading = await table.read_axes()
        after = time.monotonic()
        assert reading.position_deg == (10.0001, 44.125, -0.5)
        assert reading.rate_deg_s == (0.0, 1.5, 30.0)
        # Midpoint of the write and the LAST chunk, which came >= 2 gaps (0.1 s) after the write.
        assert before + 0.045 < reading.host_time_s < after
        for reply in malformed:
            text = reply.decode().strip()
            with pytest.raises(TurntableError, match=f"malformed reply to '.*': '{text}'"):
                await table.read_axes()
        with pytest.raises(TurntableError, match=r"malformed reply to '\*STB\?': '8\.0'"):
            await table.status()

    split = (b"10.0001;44.1", b"25;-0.5;0.0;1.5;30.0\r", b"\n")
    play(
        [
            Step(READ_321, split, gap_s=0.05),
            *[(READ_321, reply) for reply in malformed],
            (b"*STB?\n", b"8.0\n"),
        ],
        body,
        axes=(3, 2, 1),
    )


def test_timeouts_name_the_command_and_a_late_reply_is_dropped() -> None:
    async def body(table: AclTurntable, peer: Peer) -> None:
        started = time.monotonic()
        with pytest.raises(TurntableTimeout, match=r"no reply to '\*STB\?' within 0\.2 s"):
            await table.status()
        assert 0.15 < time.monotonic() - started < 0.5
        await peer.wait_played(len(CONNECT) + 1)
        await asyncio.sleep(0.1)  # the late "65" reaches the driver's input before the next query
        status = await table.status()
        assert (status.interlock_fault, status.profiles_complete) == (False, True)
        with pytest.raises(TurntableTimeout, match=r"'\*ESR\?' after ':M:P 1;P 2;P 3' within"):
            await table.move_to([0.0, 0.0, 0.0])

    play(
        [
            Step(b"*STB?\n", b"65\n", delay_s=0.3),
            (b"*STB?\n", b"8\n"),
            (b":M:P 1;P 2;P 3\n", None),
            (b"*ESR?\n", None),
        ],
        body,
    )


def test_safe_stop_opens_interlock_even_when_mode_off_times_out() -> None:
    async def body(table: AclTurntable, peer: Peer) -> None:
        with pytest.raises(TurntableTimeout, match="after ':M:O ALL'"):
            await table.safe_stop()
        assert peer.played == len(CONNECT) + 4

    play(
        [(b":M:O ALL\n", None), (b"*ESR?\n", None), (b":I:O 1;O 2;O 3\n", None), OK],
        body,
    )


def test_peer_hanging_up_is_link_lost() -> None:
    async def body(table: AclTurntable, peer: Peer) -> None:
        with pytest.raises(TurntableError, match="link lost") as lost:
            await table.status()
        assert not isinstance(lost.value, TurntableTimeout)
        with pytest.raises(TurntableError, match="link lost"):
            await table.identify()

    play([(b"*STB?\n", None)], body, timeout_s=2.0, close_at_end=True)
