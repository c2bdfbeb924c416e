"""The simulated bench on real byte streams, for the production drivers to talk to.

``SimServers`` serves the table's ACL on TCP (any number of clients, all driving the one
table) and optionally on a pty, and each IMU slot in its format on its own TCP port (one
client at a time: a new connection replaces the old one). Every port is picked free on
``host``. Faults (``drivers.sim.faults.Faults``) are read live and polled every
``WATCH_PERIOD_S``.

An IMU streams only between its start command (GoToMeasurement, ``$VNWRG,75,1,...``) and
its stop command or the client leaving; the slot's ``SimImuLink`` is started at that
moment, so sample times and counters follow the unit's own clock whoever listens. Samples
are sent in blocks as ``streaming.stream_blocks`` paces them (a stream that fell behind catches
up at once, or drops what is too late). Like a device on a
serial line, a unit never waits for its host: a block finding more than
``STREAM_BACKLOG_BYTES`` still unsent is dropped (the counters show the gap).
"""

from __future__ import annotations

import asyncio
import dataclasses
import os
import tty
from collections.abc import Callable, Coroutine, Mapping
from typing import Any, Literal, NotRequired, Protocol, TypedDict

import numpy as np
from numpy.typing import NDArray

from turncal.drivers.imu.base import SampleBlock
from turncal.drivers.sim.acl_server import AclConnection, AclController
from turncal.drivers.sim.bench import SimBench, SimImuLink
from turncal.drivers.sim.chamber_server import F4tSession
from turncal.drivers.sim.compensation_memory import CompensationMemory
from turncal.drivers.sim.faults import Faults
from turncal.drivers.sim.streaming import stream_blocks
from turncal.drivers.sim.vectornav_server import VectorNavSession
from turncal.drivers.sim.xsens_server import XsensSession, device_id

ImuFormat = Literal["xsens", "vectornav"]
WATCH_PERIOD_S = 0.005
"""Wall seconds between two looks at the fault settings."""
STREAM_BACKLOG_BYTES = 1 << 16
"""Unsent output beyond which IMU frames are dropped."""
PTY_BUFFER_BYTES = 1 << 16
"""Output a pty holds for a reader; beyond it whole writes are dropped."""


class ServerUrls(TypedDict):
    """Where the drivers connect: pyserial URLs, a pty path, one URL per IMU slot."""

    turntable: str
    turntable_pty: NotRequired[str]
    imu: dict[int, str]
    chamber: NotRequired[str]


class ImuSession(Protocol):
    """One client's protocol state, as provided by a format module."""

    @property
    def stream_hz(self) -> float | None:
        """Rate the host asked to stream at, None when it should not stream."""

    @property
    def corruptible(self) -> slice:
        """Byte columns of a frame that a corruption fault may flip."""

    def feed(self, data: bytes) -> None:
        """Bytes from the host."""

    def next_reply(self) -> bytes | None:
        """The reply to the next complete host message, None when there is none."""

    def encode(self, block: SampleBlock) -> NDArray[np.uint8]:
        """One frame per sample, as rows of bytes."""


class _Channel(Protocol):
    async def read(self) -> bytes:
        """Bytes from the client; b"" once the channel is closed."""

    def write(self, data: bytes) -> None:
        """Queue bytes for the client."""

    def backlog(self) -> int:
        """Bytes queued and not yet handed to the operating system."""

    def close(self) -> None:
        """Close the channel."""


Handler = Callable[[_Channel], Coroutine[Any, Any, None]]
Down = Callable[[], bool]


class _TcpChannel:
    """A TCP client; closes itself when its link is down."""

    def __init__(
        self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter, down: Down
    ) -> None:
        self._reader = reader
        self._writer = writer
        self._down = down

    async def read(self) -> bytes:
        try:
            data = await self._reader.read(65536)
        except ConnectionError:
            data = b""
        if self._down():
            self.close()
            return b""
        return data

    def write(self, data: bytes) -> None:
        if self._down():
            self.close()
        elif not self._writer.is_closing():
            self._writer.write(data)

    def backlog(self) -> int:
        return self._writer.transport.get_write_buffer_size()

    def close(self) -> None:
        self._writer.close()


class _PtyChannel:
    """The master of a pty pair (the driver opens ``path``); mute while its link is down."""

    def __init__(self, down: Down) -> None:
        self._loop = asyncio.get_running_loop()
        self._master, self._slave = os.openpty()  # the slave stays open: no EIO on the master
        tty.setraw(self._master)
        os.set_blocking(self._master, False)
        self.path = os.ttyname(self._slave)
        self._down = down
        self._inbox: asyncio.Queue[bytes] = asyncio.Queue()
        self._pending = bytearray()
        self._loop.add_reader(self._master, self._readable)

    def _readable(self) -> None:
        try:
            data = os.read(self._master, 65536)
        except (BlockingIOError, InterruptedError):
            return
        if data and not self._down():
            self._inbox.put_nowait(data)

    def _flush(self) -> None:
        try:
            sent = os.write(self._master, self._pending)
        except (BlockingIOError, InterruptedError):
            sent = 0
        del self._pending[:sent]
        if self._pending:
            self._loop.add_writer(self._master, self._flush)
        else:
            self._loop.remove_writer(self._master)

    async def read(self) -> bytes:
        return await self._inbox.get()

    def write(self, data: bytes) -> None:
        if not self._down() and len(self._pending) + len(data) <= PTY_BUFFER_BYTES:
            self._pending += data
            self._flush()

    def backlog(self) -> int:
        return len(self._pending)

    def close(self) -> None:
        if self._master < 0:
            return
        self._loop.remove_reader(self._master)
        self._loop.remove_writer(self._master)
        os.close(self._master)
        os.close(self._slave)
        self._master = -1
        self._inbox.put_nowait(b"")


class _Endpoint:
    """A TCP listener, and optionally a pty, running ``handler`` per connection."""

    def __init__(self, handler: Handler, down: Down, single_client: bool) -> None:
        self._handler = handler
        self._down = down
        self._single = single_client
        self._server: asyncio.Server | None = None
        self._clients: dict[_TcpChannel, asyncio.Task[None]] = {}
        self._pty: tuple[_PtyChannel, asyncio.Task[None]] | None = None

    async def start(self, host: str, port: int = 0) -> str:
        """Listen on ``port`` (0: a free one); the ``socket://`` URL."""
        self._server = await asyncio.start_server(self._accept, host, port)
        port = self._server.sockets[0].getsockname()[1]
        return f"socket://{host}:{port}"

    def open_pty(self) -> str:
        """Serve on a new pty too; the path of its slave."""
        channel = _PtyChannel(self._down)
        self._pty = (channel, asyncio.create_task(self._handler(channel)))
        return channel.path

    async def _accept(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        channel = _TcpChannel(reader, writer, self._down)
        task = asyncio.current_task()
        if self._down() or task is None:
            channel.close()
            return
        if self._single and self._clients:
            previous = list(self._clients.items())
            for other, _ in previous:
                other.close()
            await asyncio.gather(*(t for _, t in previous), return_exceptions=True)
        self._clients[channel] = task
        try:
            await self._handler(channel)
        finally:
            channel.close()
            self._clients.pop(channel, None)

    def check(self) -> None:
        """Close every TCP client while the link is down."""
        if self._down():
            for channel in list(self._clients):
                channel.close()

    async def stop(self) -> None:
        """Stop listening, close every channel, end every handler."""
        if self._server is not None:
            self._server.close()
        tasks = list(self._clients.values())
        for channel in list(self._clients):
            channel.close()
        if self._pty is not None:
            self._pty[0].close()
            tasks.append(self._pty[1])
        if tasks:  # closed channels read b"": the handlers end by themselves
            await asyncio.wait(tasks)
        if self._server is not None:
            await self._server.wait_closed()


class _ImuSlot:
    """One slot on the wire: a format session per client, frames from the slot's link."""

    def __init__(
        self, link: SimImuLink, session: Callable[[], ImuSession], faults: Faults, slot: int
    ) -> None:
        self._link = link
        self._new_session = session
        self._faults = faults
        self._rng = np.random.default_rng([faults.seed, slot])
        self._stream: asyncio.Task[None] | None = None
        self._stream_hz: float | None = None
        self._burst_left: int | None = None  # frames of the current burst still to corrupt
        self._counter_shift = 0  # samples the counters run ahead, from counter jumps
        self._jumped = 0  # the jump_imu_counter value already applied

    def replace_unit(self, session: Callable[[], ImuSession]) -> None:
        """Serve new clients as another unit (``session`` makes its format sessions)."""
        self._new_session = session

    async def serve(self, channel: _Channel) -> None:
        """Answer the client, streaming while it asks to, until it leaves."""
        session = self._new_session()
        try:
            while data := await channel.read():
                session.feed(data)
                while (reply := session.next_reply()) is not None:
                    target = session.stream_hz
                    if target != self._stream_hz:
                        await self._stop()
                    channel.write(reply)
                    if target is not None and self._stream is None:
                        await self._link.start(target)
                        self._stream_hz = target
                        self._stream = asyncio.create_task(self._run(channel, session))
        finally:
            await self._stop()

    async def _stop(self) -> None:
        task, self._stream, self._stream_hz = self._stream, None, None
        if task is not None:
            task.cancel()
            await asyncio.gather(task, return_exceptions=True)
            await self._link.stop()

    async def _run(self, channel: _Channel, session: ImuSession) -> None:
        def emit(block: SampleBlock) -> None:
            if channel.backlog() <= STREAM_BACKLOG_BYTES and not self._faults.stall_imu:
                frames = session.encode(self._shift_counter(block))
                self._corrupt(frames, session.corruptible)
                channel.write(frames.tobytes())

        await stream_blocks(self._link, emit)

    def _shift_counter(self, block: SampleBlock) -> SampleBlock:
        """The block with its counters shifted by every jump set so far (``jump_imu_counter``)."""
        jump = self._faults.jump_imu_counter
        if jump != self._jumped:
            self._counter_shift += jump
            self._jumped = jump
        if self._counter_shift == 0:
            return block
        return dataclasses.replace(block, counter=block.counter + self._counter_shift)

    def _corrupt(self, frames: NDArray[np.uint8], span: slice) -> None:
        """Flip one byte (XOR FF) of ``span`` in each frame with probability corrupt_fraction,
        and in every frame of a burst (``corrupt_burst`` frames from when it is set)."""
        burst = self._faults.corrupt_burst
        if burst > 0 and self._burst_left is None:
            self._burst_left = burst
        elif burst == 0:
            self._burst_left = None
        hit = np.zeros(frames.shape[0], dtype=bool)
        if self._burst_left:
            taken = min(self._burst_left, frames.shape[0])
            hit[:taken] = True
            self._burst_left -= taken
        fraction = self._faults.corrupt_fraction
        if fraction > 0.0:
            hit |= self._rng.random(frames.shape[0]) < fraction
        chosen = np.flatnonzero(hit)
        if chosen.size == 0:
            return
        frames[chosen, self._rng.integers(span.start, span.stop, chosen.size)] ^= 0xFF


def _sessions(
    fmt: str, serial: str, rate_hz: float, memory: CompensationMemory
) -> Callable[[], ImuSession]:
    """A maker of sessions of one unit; its connections share its ``memory``."""
    if fmt == "xsens":
        device = device_id(serial)
        return lambda: XsensSession(device, rate_hz)
    if fmt == "vectornav":
        return lambda: VectorNavSession(serial, memory)
    raise ValueError(f"unknown IMU format {fmt!r} (xsens or vectornav)")


class SimServers:
    """Every simulated device of ``bench`` on its own byte stream.

    ``acl_axes``: ACL axis numbers of the bench's (outer, middle, inner) axes.
    ``formats``: the wire format of each slot served here (default: every slot,
    Xsens). An Xsens unit's serial must be 8 hex digits (its DeviceID).
    """

    def __init__(
        self,
        bench: SimBench,
        faults: Faults | None = None,
        acl_axes: tuple[int, int, int] = (1, 2, 3),
        formats: Mapping[int, ImuFormat] | None = None,
    ) -> None:
        unknown = set(formats or {}) - set(bench.slots)
        if unknown:
            raise ValueError(f"formats for empty slots {sorted(unknown)}")
        self.bench = bench
        self.faults = faults if faults is not None else Faults()
        self._formats: dict[int, str] = (
            dict(formats) if formats is not None else dict.fromkeys(bench.slots, "xsens")
        )
        self._acl = AclController(bench, self.faults, acl_axes)
        self._endpoints: list[_Endpoint] = []
        self._watch: asyncio.Task[None] | None = None
        self._interlock_fault = False
        self._sessions: dict[int, _ImuSlot] = {}
        self.compensation: dict[int, CompensationMemory] = {}
        """Each served slot's unit's compensation registers (VectorNav units apply them)."""

    async def start(
        self, host: str = "127.0.0.1", ptys: bool = False, ports: Mapping[str, int] | None = None
    ) -> ServerUrls:
        """Start every server (and the ACL pty if ``ptys``); where to connect.

        ``ports`` may fix the TCP port of "turntable", of each slot (as "1",
        "2", ...) and of "chamber" (served when the bench has one); missing or 0
        means a free port.
        """
        ports = ports or {}
        if self._watch is not None:
            raise RuntimeError("servers already started")
        sessions = self._sessions
        for slot, fmt in self._formats.items():
            link = self.bench.imu(slot)
            await link.connect()
            serial = (await link.identify()).serial
            memory = self.compensation.setdefault(slot, CompensationMemory())
            sessions[slot] = _ImuSlot(
                link, _sessions(fmt, serial, self.bench.rate_hz(slot), memory), self.faults, slot
            )
        await self._acl.open()
        table = _Endpoint(self._serve_acl, lambda: self.faults.drop_table_link, False)
        self._endpoints.append(table)
        urls: ServerUrls = {
            "turntable": await table.start(host, ports.get("turntable", 0)),
            "imu": {},
        }
        if ptys:
            urls["turntable_pty"] = table.open_pty()
        for slot, imu in sessions.items():
            endpoint = _Endpoint(imu.serve, lambda: self.faults.drop_imu_link, True)
            self._endpoints.append(endpoint)
            urls["imu"][slot] = await endpoint.start(host, ports.get(str(slot), 0))
        if self.bench.chamber is not None:
            chamber = _Endpoint(self._serve_chamber, lambda: self.faults.drop_chamber_link, False)
            self._endpoints.append(chamber)
            urls["chamber"] = await chamber.start(host, ports.get("chamber", 0))
        self._watch = asyncio.create_task(self._watch_faults())
        return urls

    def swap_unit(self, slot: int, serial: str) -> None:
        """Put another unit, ``serial``, in ``slot``, as an operator swapping units would:
        connections opened from now on identify as it (its samples are the slot's)."""
        memory = self.compensation[slot] = CompensationMemory()
        self._sessions[slot].replace_unit(
            _sessions(self._formats[slot], serial, self.bench.rate_hz(slot), memory)
        )

    async def stop(self) -> None:
        """Close every connection and server, and the bench links."""
        if self._watch is not None:
            self._watch.cancel()
            await asyncio.gather(self._watch, return_exceptions=True)
            self._watch = None
        for endpoint in self._endpoints:
            await endpoint.stop()
        self._endpoints.clear()
        for slot in self._formats:
            await self.bench.imu(slot).close()
        await self._acl.close()

    async def _serve_acl(self, channel: _Channel) -> None:
        connection = AclConnection(self._acl, self.faults)
        while data := await channel.read():
            self._sync()
            reply = await connection.feed(data)
            if reply:
                channel.write(reply)

    async def _serve_chamber(self, channel: _Channel) -> None:
        assert self.bench.chamber is not None
        session = F4tSession(self.bench, self.bench.chamber, self.faults)
        while data := await channel.read():
            reply = session.feed(data)
            if reply:
                channel.write(reply)

    def _sync(self) -> None:
        """Put the fault settings into effect: the interlock fault, closing dropped links."""
        if self.faults.open_interlock != self._interlock_fault:
            self._interlock_fault = self.faults.open_interlock
            if self._interlock_fault:
                self.bench.open_interlock_fault()
            else:
                self.bench.clear_interlock_fault()
        for endpoint in self._endpoints:
            endpoint.check()

    async def _watch_faults(self) -> None:
        while True:
            self._sync()
            await asyncio.sleep(WATCH_PERIOD_S)
