"""The transcript peer itself (tests/support/transcript.py): it fails a wrong driver."""

import asyncio
import re
from contextlib import AbstractContextManager

import pytest

from tests.support.transcript import Peer, Stream

Streams = tuple[asyncio.StreamReader, asyncio.StreamWriter]


async def connect(peer: Peer) -> Streams:
    """A raw client standing in for a driver."""
    return await asyncio.open_connection("127.0.0.1", peer.port)


def fails(message: str) -> AbstractContextManager[pytest.ExceptionInfo[AssertionError]]:
    """Expect the peer to fail the block with ``message``."""
    return pytest.raises(AssertionError, match=re.escape(message))


def test_a_wrong_line_is_reported_even_when_the_body_failed() -> None:
    async def scenario() -> None:
        async with Peer([(b"*IDN?\n", b"T1\n")]) as peer:
            reader, writer = await connect(peer)
            writer.write(b"*IDN!\n")
            assert await reader.read() == b""  # the peer hangs up on a wrong frame
            writer.close()
            raise TimeoutError("what the driver then sees")

    with fails("step 0: expected b'*IDN?\\n', got b'*IDN!\\n'") as failed:
        asyncio.run(scenario())
    assert isinstance(failed.value.__cause__, TimeoutError)


def test_unplayed_steps_bytes_after_the_script_and_a_second_connection_are_reported() -> None:
    async def unplayed() -> None:
        async with Peer([(b"A\n", b"1\n"), (b"B\n", None)]) as peer:
            reader, writer = await connect(peer)
            writer.write(b"A\n")
            assert await reader.readline() == b"1\n"
            writer.close()

    async def extra() -> None:
        async with Peer([(b"A\n", None)]) as peer:
            reader, writer = await connect(peer)
            writer.write(b"A\nC\n")
            assert await reader.read() == b""
            writer.close()

    async def twice() -> None:
        async with Peer([]) as peer:
            _, first = await connect(peer)
            reader, second = await connect(peer)
            assert await reader.read() == b""  # the peer hangs up on it
            first.close()
            second.close()

    with fails("script not finished: step 1 expects b'B\\n'"):
        asyncio.run(unplayed())
    with fails("unexpected bytes after the script: b'C\\n'"):
        asyncio.run(extra())
    with fails("a second connection"):
        asyncio.run(twice())


def test_exact_framing_checks_each_frame_by_its_length_and_shows_hex() -> None:
    async def scenario() -> None:
        script = [(b"\xfa\x01\x02", b"\xfa\x81"), (b"\xfa\x01\x03", None)]
        async with Peer(script, framing=None) as peer:
            reader, writer = await connect(peer)
            writer.write(b"\xfa\x01")
            writer.write(b"\x02")  # one frame in two pieces
            assert await reader.readexactly(2) == b"\xfa\x81"
            writer.write(b"\xfa\x01\x04")
            assert await reader.read() == b""
            writer.close()

    with fails("step 1: expected [fa 01 03], got [fa 01 04]"):
        asyncio.run(scenario())


def test_a_stream_runs_until_the_next_frame_then_the_reply_comes_last() -> None:
    script = [(b"go\n", Stream(lambda k: b"%d\n" % k, period_s=0.01)), (b"stop\n", b"stopped\n")]

    async def scenario() -> None:
        async with Peer(script) as peer:
            reader, writer = await connect(peer)
            writer.write(b"go\n")
            assert [await reader.readline() for _ in range(4)] == [b"0\n", b"1\n", b"2\n", b"3\n"]
            writer.write(b"stop\n")
            while (line := await reader.readline()) != b"stopped\n":
                assert line.rstrip().isdigit()
            with pytest.raises(TimeoutError):  # the stream stopped before the reply
                await asyncio.wait_for(reader.read(1), 0.1)
            writer.close()

    asyncio.run(scenario())
