"""A scripted TCP peer for transcript tests of line-based drivers (expected_protocol style).

The peer listens on 127.0.0.1 (port 0) and plays a script: for each step it
reads one line, checks it byte for byte against the expected one, then sends
the reply (possibly late, possibly in pieces) or stays silent. Mismatches and
unplayed steps are raised as AssertionError when the ``async with`` ends
(a mismatch even when the body failed too: it is the likely cause).

    async with Peer([(b"*IDN?\\n", b"ACME,T1\\n")]) as peer:
        driver = Driver(peer.url) ...
"""

from __future__ import annotations

import asyncio
from collections.abc import Sequence
from dataclasses import dataclass
from types import TracebackType


@dataclass(frozen=True)
class Step:
    """One line the driver must send and what the peer does about it.

    ``reply`` is None for silence, bytes, or a tuple of pieces sent ``gap_s``
    apart; ``delay_s`` is waited before the first piece.
    """

    expect: bytes
    reply: bytes | tuple[bytes, ...] | None = None
    delay_s: float = 0.0
    gap_s: float = 0.05


Script = Sequence[Step | tuple[bytes, bytes | None]]


class Peer:
    """Plays ``script`` to the first connection; ``close_at_end`` hangs up after the last step."""

    def __init__(self, script: Script, *, close_at_end: bool = False) -> None:
        self.steps = [item if isinstance(item, Step) else Step(*item) for item in script]
        self.close_at_end = close_at_end
        self.failures: list[str] = []
        self.played = 0
        self._progress = asyncio.Condition()
        self._server: asyncio.Server | None = None
        self._handlers: list[tuple[asyncio.Task[None], asyncio.StreamWriter]] = []
        self.url = ""

    async def __aenter__(self) -> Peer:
        self._server = await asyncio.start_server(self._serve, "127.0.0.1", 0)
        self.url = f"socket://127.0.0.1:{self._server.sockets[0].getsockname()[1]}"
        return self

    async def __aexit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        traceback: TracebackType | None,
    ) -> None:
        assert self._server is not None
        self._server.close()
        await self._server.wait_closed()
        for _, writer in self._handlers:
            writer.close()  # a handler still reading sees end of input and finishes
        if self._handlers:
            await asyncio.wait([task for task, _ in self._handlers], timeout=2.0)
        if self.failures:  # a wrong line is the real cause of whatever the driver then raised
            raise AssertionError("; ".join(self.failures)) from exc
        if exc_type is None:
            assert self.played == len(self.steps), (
                f"script not finished: step {self.played} expects "
                f"{self.steps[self.played].expect!r}"
            )

    async def wait_played(self, count: int, timeout_s: float = 2.0) -> None:
        """Wait until ``count`` steps have been played (their replies fully written)."""
        async with self._progress:
            await asyncio.wait_for(self._progress.wait_for(lambda: self.played >= count), timeout_s)

    async def _serve(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        task = asyncio.current_task()
        assert task is not None
        self._handlers.append((task, writer))
        try:
            for index, step in enumerate(self.steps):
                line = await reader.readline()
                if line != step.expect:
                    self.failures.append(f"step {index}: expected {step.expect!r}, got {line!r}")
                    return
                await self._reply(writer, step)
                async with self._progress:
                    self.played += 1
                    self._progress.notify_all()
            if not self.close_at_end and (extra := await reader.readline()):
                self.failures.append(f"unexpected line after the script: {extra!r}")
        finally:
            writer.close()

    @staticmethod
    async def _reply(writer: asyncio.StreamWriter, step: Step) -> None:
        if step.reply is None:
            return
        pieces = (step.reply,) if isinstance(step.reply, bytes) else step.reply
        await asyncio.sleep(step.delay_s)
        for number, piece in enumerate(pieces):
            if number:
                await asyncio.sleep(step.gap_s)
            writer.write(piece)
            await writer.drain()
