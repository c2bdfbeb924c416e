"""One scripted TCP peer for transcript tests of text and binary protocols.

The peer listens on 127.0.0.1 (port 0) and plays a script to the driver that
connects: for each step it reads one frame (a line unless ``framing`` says
otherwise), checks it byte for byte, then answers: bytes, pieces sent apart, late,
nothing, or a ``Stream`` it keeps sending until the driver's next frame arrives.
Mismatches and unplayed steps are raised as AssertionError when the ``async with``
ends (a mismatch even when the body failed too: it is the likely cause).

    async with Peer([(b"*IDN?\\n", b"ACME,T1\\n"), (b"*RST\\n", None)]) as peer:
        driver = Driver(peer.url)
        await driver.connect()
        assert await driver.identify() == "ACME,T1"
        await driver.reset()

A binary protocol gives ``framing``: a function of the bytes received so far that
returns the length of the frame they start with, or None while that is unknown
(e.g. an Xbus message is ``5 + received[3]`` once 4 bytes are in); ``framing=None``
takes each step's frame to be as long as its expectation.
"""

from __future__ import annotations

import asyncio
import itertools
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from types import TracebackType

Framing = Callable[[bytes], int | None]


def lines(received: bytes) -> int | None:
    """Text framing: a frame is one line, up to and including b"\\n"."""
    end = received.find(b"\n")
    return end + 1 if end >= 0 else None


@dataclass(frozen=True)
class Stream:
    """A reply the peer keeps sending, ``period_s`` apart, until the driver's next frame.

    ``piece(k)`` is the k-th piece sent (k = 0, 1, ...), such as a device's k-th sample.
    """

    piece: Callable[[int], bytes]
    period_s: float = 0.01


Reply = bytes | tuple[bytes, ...] | Stream | None


@dataclass(frozen=True)
class Step:
    """One frame the driver must send and what the peer does about it.

    ``reply`` is None for silence, bytes, a tuple of pieces sent ``gap_s`` apart, or a
    Stream; ``delay_s`` is waited before the first piece.
    """

    expect: bytes
    reply: Reply = None
    delay_s: float = 0.0
    gap_s: float = 0.05


Script = Sequence[Step | tuple[bytes, Reply]]


def _show(data: bytes) -> str:
    """Text as a bytes literal, binary as spaced hex."""
    text = all(32 <= byte < 127 or byte in b"\t\r\n" for byte in data)
    return repr(data) if text else f"[{data.hex(' ')}]"


class Peer:
    """Plays ``script`` to one connection (a second one is a failure).

    ``close_at_end`` hangs up after the last step instead of checking that nothing follows.
    """

    def __init__(
        self, script: Script, *, framing: Framing | None = lines, close_at_end: bool = False
    ) -> None:
        self.steps = [item if isinstance(item, Step) else Step(*item) for item in script]
        self.framing = framing
        self.close_at_end = close_at_end
        self.failures: list[str] = []
        self.played = 0
        self.port = 0
        self.url = ""
        self._progress = asyncio.Condition()
        self._connected = asyncio.Event()
        self._server: asyncio.Server | None = None
        self._handler: asyncio.Task[None] | None = None
        self._writer: asyncio.StreamWriter | None = None
        self._received = b""

    async def __aenter__(self) -> Peer:
        self._server = await asyncio.start_server(self._serve, "127.0.0.1", 0)
        self.port = self._server.sockets[0].getsockname()[1]
        self.url = f"socket://127.0.0.1:{self.port}"
        return self

    async def __aexit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        traceback: TracebackType | None,
    ) -> None:
        assert self._server is not None
        self._server.close()
        if self._handler is not None and self._writer is not None:
            # A driver that has hung up: its last bytes are still read and checked.
            done, _ = await asyncio.wait([self._handler], timeout=0.1)
            if not done:
                self._writer.close()  # a handler still reading sees end of input and finishes
                done, _ = await asyncio.wait([self._handler], timeout=2.0)
            if not done:
                self._handler.cancel()
                await asyncio.wait([self._handler])
            elif not self._handler.cancelled() and (error := self._handler.exception()):
                self.failures.append(f"the peer failed: {error!r}")
        await self._server.wait_closed()
        if self.failures:  # a wrong frame is the real cause of whatever the driver then raised
            raise AssertionError("; ".join(self.failures)) from exc
        if exc_type is None:
            assert self.played == len(self.steps), (
                f"script not finished: step {self.played} expects "
                f"{_show(self.steps[self.played].expect)}"
            )

    async def wait_played(self, count: int, timeout_s: float = 2.0) -> None:
        """Wait until ``count`` steps have been played (replies written, streams started)."""
        async with self._progress:
            await asyncio.wait_for(self._progress.wait_for(lambda: self.played >= count), timeout_s)

    async def send(self, data: bytes, timeout_s: float = 2.0) -> None:
        """Send ``data`` now, outside the script (what a streaming device sends unasked)."""
        await asyncio.wait_for(self._connected.wait(), timeout_s)
        assert self._writer is not None
        self._writer.write(data)
        await self._writer.drain()

    async def _serve(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        if self._handler is not None:
            self.failures.append("a second connection")
            writer.close()
            return
        self._handler, self._writer = asyncio.current_task(), writer
        self._connected.set()
        stream: asyncio.Task[None] | None = None
        try:
            for index, step in enumerate(self.steps):
                frame = await self._frame(reader, step.expect)
                await self._stop(stream)  # the driver's next frame ends a stream
                stream = None
                if not frame:
                    return  # the driver hung up: the unplayed steps are reported
                if frame != step.expect:
                    self.failures.append(
                        f"step {index}: expected {_show(step.expect)}, got {_show(frame)}"
                    )
                    return
                stream = await self._reply(writer, step)
                async with self._progress:
                    self.played += 1
                    self._progress.notify_all()
            if not self.close_at_end and (extra := self._received or await reader.read(65536)):
                self.failures.append(f"unexpected bytes after the script: {_show(extra)}")
        except ConnectionError:
            pass  # the driver hung up while the peer was replying
        finally:
            await self._stop(stream)
            writer.close()

    async def _frame(self, reader: asyncio.StreamReader, expect: bytes) -> bytes:
        """The driver's next frame; at end of input, whatever it sent of one."""
        while True:
            length = len(expect) if self.framing is None else self.framing(self._received)
            if length is not None and len(self._received) >= length:
                frame, self._received = self._received[:length], self._received[length:]
                return frame
            data = await reader.read(65536)
            if not data:
                frame, self._received = self._received, b""
                return frame
            self._received += data

    async def _reply(self, writer: asyncio.StreamWriter, step: Step) -> asyncio.Task[None] | None:
        """Send the step's reply; a Stream's first piece, then the task sending the rest."""
        if step.reply is None:
            return None
        await asyncio.sleep(step.delay_s)
        if isinstance(step.reply, Stream):
            writer.write(step.reply.piece(0))
            await writer.drain()
            return asyncio.create_task(self._stream(writer, step.reply))
        pieces = (step.reply,) if isinstance(step.reply, bytes) else step.reply
        for number, piece in enumerate(pieces):
            if number:
                await asyncio.sleep(step.gap_s)
            writer.write(piece)
            await writer.drain()
        return None

    @staticmethod
    async def _stream(writer: asyncio.StreamWriter, stream: Stream) -> None:
        for number in itertools.count(1):
            await asyncio.sleep(stream.period_s)
            writer.write(stream.piece(number))
            await writer.drain()

    async def _stop(self, stream: asyncio.Task[None] | None) -> None:
        """Cancel a stream's task; a failure of its own (not a hang-up) is reported."""
        if stream is None:
            return
        stream.cancel()
        await asyncio.wait([stream])
        error = None if stream.cancelled() else stream.exception()
        if error is not None and not isinstance(error, ConnectionError):
            self.failures.append(f"the stream failed: {error!r}")
