"""An IMU streaming on CAN, its frames described by a DBC file: the ``Imu`` contract.

The DBC describes the unit at node address 0; a unit at node n sends and receives
every message at the DBC frame id + n (node 0 up to the smallest gap between two
of the five base ids, 16 in the shipped ``dbc/turncal-imu.dbc``). Messages and
signals are looked up by name, so another unit works with another DBC using these
names (``REQUIRED_SIGNALS``):

- ``Accel``: AccelX, AccelY, AccelZ (m/s^2, IMU axes), Sequence
- ``Gyro``: GyroX, GyroY, GyroZ (rad/s, IMU axes), Sequence
- ``Time``: SampleCounter, SampleTime (s, IMU clock), Temperature (degC)
- ``Identity``: SerialNumber, FirmwareMajor, FirmwareMinor, FirmwarePatch
- ``Command`` (host to unit): Command with choices Stop, Start, Identify; RateHz

Sequence is SampleCounter modulo 2^(Sequence bits): one sample is the Accel, Gyro
and Time frames of one sequence value, which a unit sends back to back. A sample
missing a frame is dropped as soon as a frame of another sample (or a second frame
of one kind) arrives, and its frames count as rejected; a gap in SampleCounter
counts as lost samples. Frames of this node with
the wrong length count as rejected; frames of other ids (other units) are ignored.

Frames are received on a reader thread, stamped with ``time.monotonic()`` on
arrival, decoded with cantools and assembled there; ``read_block`` runs on the
event loop and turns the assembled samples into arrays.
"""

from __future__ import annotations

import asyncio
import contextlib
import itertools
import math
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from importlib.resources import files
from pathlib import Path
from typing import Any, NamedTuple, cast

import can
import cantools
import numpy as np
from cantools.database.can import Database, Message
from cantools.database.errors import Error as CantoolsError
from numpy.typing import NDArray

from turncal.drivers.can_bus import CanUrlError, open_bus_within
from turncal.drivers.imu.base import ImuError, ImuInfo, ImuTimeout, SampleBlock, lost_samples
from turncal.drivers.imu.mtdata2 import unwrap

DEFAULT_DBC = Path(str(files("turncal.drivers.imu.dbc") / "turncal-imu.dbc"))
"""The DBC of the simulated unit, shipped with the package."""

REQUIRED_SIGNALS: dict[str, tuple[str, ...]] = {
    "Accel": ("AccelX", "AccelY", "AccelZ", "Sequence"),
    "Gyro": ("GyroX", "GyroY", "GyroZ", "Sequence"),
    "Time": ("SampleCounter", "SampleTime", "Temperature"),
    "Identity": ("SerialNumber", "FirmwareMajor", "FirmwareMinor", "FirmwarePatch"),
    "Command": ("Command", "RateHz"),
}
"""Message name -> the signals the driver and the simulator use."""

COMMANDS = ("Stop", "Start", "Identify")
"""Choices the Command signal must name."""

EXTENDED_FLAG = 0x8000_0000
"""Added to a 29-bit frame id to tell it from an 11-bit one (as SocketCAN does)."""

RECEIVE_POLL_S = 0.1
"""Longest wall time the reader thread blocks before it looks at its stop flag."""

MAX_BUFFERED_SAMPLES = 200_000
"""Assembled samples kept for ``read_block``; newer ones are dropped (lost samples)."""

STREAM_KINDS = ("Accel", "Gyro", "Time")
ACCEL, GYRO, TIME = range(3)


@dataclass(frozen=True)
class ImuDbc:
    """A DBC checked to hold the required messages and signals, with node addressing."""

    path: str
    database: Database
    node_count: int

    def message(self, name: str) -> Message:
        """The message ``name`` (one of ``REQUIRED_SIGNALS``)."""
        return self.database.get_message_by_name(name)

    def frame_id(self, name: str, node: int) -> int:
        """The id of message ``name`` sent by or to the unit at ``node``."""
        if not 0 <= node < self.node_count:
            raise ImuError(f"DBC {self.path}: node {node} out of range 0..{self.node_count - 1}")
        return int(self.message(name).frame_id) + node

    def modulus(self, message: str, signal: str) -> int:
        """Number of raw values of an unsigned integer signal (its wrap)."""
        return 1 << int(self.message(message).get_signal_by_name(signal).length)

    def scale(self, message: str, signal: str) -> float:
        """Physical units per raw count of ``signal``."""
        return float(self.message(message).get_signal_by_name(signal).scale)

    def command_value(self, name: str) -> int:
        """The raw value this DBC gives the Command choice ``name`` (one of ``COMMANDS``)."""
        signal = self.message("Command").get_signal_by_name("Command")
        choices: dict[int, object] = dict(signal.choices or {})
        for value, choice in choices.items():
            if str(choice) == name:
                return int(value)
        raise ImuError(f"DBC {self.path}: signal 'Command' has no choice {name!r}")

    @property
    def model(self) -> str:
        """The unit's model: the DBC node that sends Identity, else the file name."""
        senders = self.message("Identity").senders
        return str(senders[0]) if senders else Path(self.path).stem


def load_imu_dbc(path: str | None = None) -> ImuDbc:
    """Load and check a DBC (default ``DEFAULT_DBC``); ImuError names what is missing."""
    where = str(path or DEFAULT_DBC)
    try:
        database = cantools.database.load_file(where)
    except (OSError, CantoolsError) as error:
        raise ImuError(f"DBC {where}: cannot load: {error}") from None
    if not isinstance(database, Database):
        raise ImuError(f"DBC {where}: not a CAN database")
    names = {message.name: message for message in database.messages}
    for name, signals in REQUIRED_SIGNALS.items():
        if name not in names:
            raise ImuError(f"DBC {where}: no message {name!r} (required: {', '.join(signals)})")
        message = names[name]
        if message.length > 8 or message.is_container or message.is_multiplexed():
            raise ImuError(f"DBC {where}: message {name!r} must be a plain classic CAN frame")
        have = {signal.name for signal in message.signals}
        for signal in signals:
            if signal not in have:
                raise ImuError(f"DBC {where}: message {name!r} has no signal {signal!r}")
    choices = names["Command"].get_signal_by_name("Command").choices
    missing = set(COMMANDS) - {str(choice) for choice in (choices or {}).values()}
    if missing:
        raise ImuError(f"DBC {where}: signal 'Command' lacks choices {sorted(missing)}")
    for owner, signal in (("Accel", "Sequence"), ("Gyro", "Sequence"), ("Time", "SampleCounter")):
        definition = names[owner].get_signal_by_name(signal)
        if definition.is_signed or definition.is_float or definition.scale != 1:
            raise ImuError(f"DBC {where}: {owner}.{signal} must be an unsigned raw count")
    bits = {names[m].get_signal_by_name("Sequence").length for m in ("Accel", "Gyro")}
    if len(bits) != 1 or bits.pop() > names["Time"].get_signal_by_name("SampleCounter").length:
        raise ImuError(f"DBC {where}: Accel and Gyro Sequence must have one width <= SampleCounter")
    bases = sorted(int(names[name].frame_id) for name in REQUIRED_SIGNALS)
    node_count = min(b - a for a, b in itertools.pairwise(bases))
    if node_count < 1:
        raise ImuError(f"DBC {where}: two required messages share frame id {bases}")
    return ImuDbc(where, database, node_count)


class Assembled(NamedTuple):
    """Samples assembled since the last take: raw counter and time ticks, SI values."""

    counter: NDArray[np.int64]
    ticks: NDArray[np.int64]
    temperature_c: NDArray[np.float64]
    specific_force: NDArray[np.float64]
    angular_rate: NDArray[np.float64]
    host_time_s: NDArray[np.float64]
    rejected_frames: int


class FrameAssembler:
    """Frames of one node in, whole samples out; ``feed`` and ``take`` may run on two threads."""

    def __init__(self, dbc: ImuDbc, node: int) -> None:
        self._routes: dict[int, tuple[int, Message]] = {}
        for kind, name in enumerate((*STREAM_KINDS, "Identity")):
            message = dbc.message(name)
            flag = EXTENDED_FLAG if message.is_extended_frame else 0
            self._routes[dbc.frame_id(name, node) | flag] = (kind, message)
        self._axes = tuple(
            tuple(f"{prefix}{axis}" for axis in "XYZ") for prefix in ("Accel", "Gyro")
        )
        self._sequences = dbc.modulus("Accel", "Sequence")
        self._tick_s = dbc.scale("Time", "SampleTime")
        self._lock = threading.Lock()
        self.identity: dict[str, Any] | None = None
        self.identities = 0
        self.reset()

    def reset(self) -> None:
        """Forget partial and assembled samples and the rejected count (a new stream)."""
        with self._lock:
            self._pending: tuple[int, list[dict[str, Any] | None]] | None = None
            self._samples: list[tuple[float, ...]] = []
            self._rejected = 0

    @property
    def buffered(self) -> int:
        """Assembled samples not yet taken."""
        return len(self._samples)

    def feed(self, frame_id: int, data: bytes | bytearray, host_time_s: float) -> bool:
        """One frame (``frame_id`` | EXTENDED_FLAG for 29-bit ids); True when it completed
        a sample or is an Identity."""
        route = self._routes.get(frame_id)
        if route is None:
            return False
        kind, message = route
        with self._lock:
            if len(data) != message.length:
                self._rejected += 1
                return False
            values = cast(dict[str, Any], message.decode(bytes(data), decode_choices=False))
            if kind == len(STREAM_KINDS):
                self.identity = values
                self.identities += 1
                return True
            if kind == TIME:
                sequence = int(values["SampleCounter"]) % self._sequences
            else:
                sequence = int(values["Sequence"])
            # A unit sends the frames of one sample back to back: a frame of another
            # sample, or a second frame of a kind, means the pending sample is incomplete.
            pending = self._pending
            if pending is None or pending[0] != sequence or pending[1][kind] is not None:
                if pending is not None:
                    self._rejected += sum(part is not None for part in pending[1])
                pending = (sequence, [None, None, None])
                self._pending = pending
            parts = pending[1]
            parts[kind] = values
            accel, gyro, sample = parts
            if accel is None or gyro is None or sample is None:
                return False
            self._pending = None
            if len(self._samples) >= MAX_BUFFERED_SAMPLES:
                return False
            accel_axes, gyro_axes = self._axes
            self._samples.append(
                (
                    sample["SampleCounter"],
                    sample["SampleTime"],
                    sample["Temperature"],
                    *(accel[name] for name in accel_axes),
                    *(gyro[name] for name in gyro_axes),
                    host_time_s,
                )
            )
            return True

    def take(self) -> Assembled:
        """Every sample assembled since the last take, and the frames rejected meanwhile."""
        with self._lock:
            samples, self._samples = self._samples, []
            rejected, self._rejected = self._rejected, 0
        rows = np.array(samples, dtype=np.float64).reshape(-1, 10)
        return Assembled(
            counter=rows[:, 0].astype(np.int64),
            ticks=np.rint(rows[:, 1] / self._tick_s).astype(np.int64),
            temperature_c=rows[:, 2],
            specific_force=rows[:, 3:6],
            angular_rate=rows[:, 6:9],
            host_time_s=rows[:, 9],
            rejected_frames=rejected,
        )


def unwrap_ticks(
    ticks: NDArray[np.int64],
    counter: NDArray[np.int64],
    modulus: int,
    ticks_per_sample: float | None,
    previous: tuple[int, int] | None,
) -> NDArray[np.int64]:
    """Wrapping sample-time ticks as int64, continuing ``previous`` (counter, ticks).

    Steps are taken forward modulo ``modulus``; with ``ticks_per_sample`` known, the
    counter step also restores the whole wraps a long gap of lost samples hides.
    """
    if ticks.size == 0:
        return ticks
    last_counter, last_ticks = previous or (int(counter[0]), int(ticks[0]))
    steps = np.diff(ticks, prepend=last_ticks % modulus) % modulus
    if ticks_per_sample is not None:
        expected = np.diff(counter, prepend=last_counter) * ticks_per_sample
        steps = steps + modulus * np.rint((expected - steps) / modulus).astype(np.int64)
    result: NDArray[np.int64] = last_ticks + np.cumsum(steps)
    return result


class CanImu:
    """A DBC-described unit at ``node`` on the CAN bus ``bus_url``; waits bounded by
    ``timeout_s`` (s)."""

    def __init__(
        self, bus_url: str, node: int, timeout_s: float, dbc_path: str | None = None
    ) -> None:
        self.bus_url = bus_url
        self.node = node
        self.timeout_s = timeout_s
        self.dbc = load_imu_dbc(dbc_path)
        self.dbc.frame_id("Command", node)  # checks the node address
        self._name = f"CAN IMU {bus_url} node {node}"
        self._assembler = FrameAssembler(self.dbc, node)
        self._counter_modulus = self.dbc.modulus("Time", "SampleCounter")
        self._tick_modulus = self.dbc.modulus("Time", "SampleTime")
        self._tick_s = self.dbc.scale("Time", "SampleTime")
        self._bus: can.BusABC | None = None
        self._reader: threading.Thread | None = None
        self._closing = threading.Event()
        self._bus_error: Exception | None = None
        self._waiter_lock = threading.Lock()
        self._waiter: tuple[asyncio.AbstractEventLoop, asyncio.Future[None]] | None = None
        self._rate_hz: float | None = None
        self._previous: tuple[int, int] | None = None  # last unwrapped (counter, ticks)
        self._side_routes: dict[int, Callable[[bytes], bool]] = {}
        """Frame id -> a handler of frames other than samples and Identity (reader thread);
        True wakes the waiting coroutine."""

    async def connect(self) -> None:
        """Open the bus and start the reader thread (a fresh bus, so a reconnect starts clean)."""
        await self.close()
        try:
            bus = await open_bus_within(self.bus_url, self.timeout_s)
        except (CanUrlError, can.CanError, OSError) as error:
            raise ImuError(f"{self._name}: cannot open the bus: {error}") from None
        self._bus, self._bus_error = bus, None
        self._closing.clear()
        self._reader = threading.Thread(
            target=self._receive, args=(bus,), name=f"{self._name} reader", daemon=True
        )
        self._reader.start()

    async def identify(self) -> ImuInfo:
        """Ask for Identity; serial = SerialNumber as 8 upper-case hex digits."""
        seen = self._assembler.identities
        self._send("Command", {"Command": self.dbc.command_value("Identify"), "RateHz": 0})
        answered = await self._wait(lambda: self._assembler.identities > seen, self.timeout_s)
        identity = self._assembler.identity
        if not answered or identity is None:
            raise ImuTimeout(f"{self._name}: no Identity within {self.timeout_s:g} s")
        firmware = ".".join(
            str(int(identity[name])) for name in ("FirmwareMajor", "FirmwareMinor", "FirmwarePatch")
        )
        serial = f"{int(identity['SerialNumber']):08X}"
        return ImuInfo(serial=serial, model=self.dbc.model, firmware=firmware)

    async def start(self, rate_hz: float) -> None:
        """Command Start at ``rate_hz`` (a whole number of Hz within the RateHz signal)."""
        signal = self.dbc.message("Command").get_signal_by_name("RateHz")
        low, high = max(1.0, float(signal.minimum or 1.0)), float(signal.maximum or 0.0)
        if not (math.isfinite(rate_hz) and rate_hz == round(rate_hz) and low <= rate_hz <= high):
            raise ImuError(
                f"{self._name}: output rate {rate_hz:g} Hz is not a whole number in"
                f" {low:g}..{high:g} (signal RateHz)"
            )
        self._assembler.reset()
        self._previous = None
        self._rate_hz = rate_hz
        self._send("Command", {"Command": self.dbc.command_value("Start"), "RateHz": int(rate_hz)})

    async def read_block(self, timeout_s: float) -> SampleBlock:
        """Wait up to ``timeout_s`` (s) for a sample, then return every assembled one."""
        if not await self._wait(lambda: self._assembler.buffered > 0, timeout_s):
            raise ImuTimeout(f"{self._name}: no complete sample within {timeout_s:g} s")
        return self._take_block()

    async def stop(self) -> None:
        """Command Stop (streaming stops)."""
        self._rate_hz = None
        self._send("Command", {"Command": self.dbc.command_value("Stop"), "RateHz": 0})

    async def close(self) -> None:
        """Stop the reader thread and shut the bus down."""
        bus, reader, self._bus, self._reader = self._bus, self._reader, None, None
        self._closing.set()
        if reader is not None:
            await asyncio.to_thread(reader.join, 2.0 * RECEIVE_POLL_S + 1.0)
        if bus is not None:
            bus.shutdown()

    def _take_block(self) -> SampleBlock:
        """Assembled samples as one block, counter and time unwrapped after the last block."""
        raw = self._assembler.take()
        previous_counter = None if self._previous is None else self._previous[0]
        counter = unwrap(raw.counter, self._counter_modulus, previous_counter)
        per_sample = None if self._rate_hz is None else 1.0 / (self._rate_hz * self._tick_s)
        ticks = unwrap_ticks(raw.ticks, counter, self._tick_modulus, per_sample, self._previous)
        lost = lost_samples(counter, previous_counter)
        self._previous = (int(counter[-1]), int(ticks[-1]))
        return SampleBlock(
            counter=counter,
            sample_time_s=ticks.astype(np.float64) * self._tick_s,
            host_time_s=raw.host_time_s,
            specific_force=raw.specific_force,
            angular_rate=raw.angular_rate,
            temperature_c=raw.temperature_c,
            rejected_frames=raw.rejected_frames,
            lost_samples=lost,
        )

    def _send(self, name: str, values: dict[str, float]) -> None:
        """Encode and send message ``name`` to this node; a send failure raises ImuError."""
        bus = self._live_bus()
        message = self.dbc.message(name)
        frame = can.Message(
            arbitration_id=self.dbc.frame_id(name, self.node),
            data=message.encode(values),
            is_extended_id=message.is_extended_frame,
        )
        try:
            bus.send(frame, timeout=self.timeout_s)
        except (can.CanError, OSError) as error:  # socketcand raises the socket's own errors
            raise ImuError(f"{self._name}: sending {name} {values}: {error}") from None

    def _live_bus(self) -> can.BusABC:
        """The open bus whose reader still runs, else ImuError."""
        if self._bus is None or self._reader is None:
            raise ImuError(f"{self._name}: not connected")
        if self._bus_error is not None or not self._reader.is_alive():
            raise ImuError(f"{self._name}: bus failed: {self._bus_error or 'reader stopped'}")
        return self._bus

    async def _wait(self, ready: Any, timeout_s: float) -> bool:
        """Wait up to ``timeout_s`` (s) for ``ready()``; a failed bus raises ImuError."""
        loop = asyncio.get_running_loop()
        deadline = loop.time() + timeout_s
        while True:
            self._live_bus()
            if ready():
                return True
            future: asyncio.Future[None] = loop.create_future()
            with self._waiter_lock:
                self._waiter = (loop, future)
            remaining = deadline - loop.time()
            if ready():
                return True
            if remaining <= 0:
                return False
            with contextlib.suppress(TimeoutError):  # asyncio.timeout keeps cancellations
                async with asyncio.timeout(min(remaining, RECEIVE_POLL_S)):
                    await future

    def _notify(self) -> None:
        """Wake the waiting coroutine (reader thread)."""
        with self._waiter_lock:
            waiter, self._waiter = self._waiter, None
        if waiter is not None:
            loop, future = waiter
            with contextlib.suppress(RuntimeError):  # the loop closed meanwhile
                loop.call_soon_threadsafe(_resolve, future)

    def _receive(self, bus: can.BusABC) -> None:
        """Reader thread: stamp, route and assemble frames until closed or the bus fails."""
        feed = self._assembler.feed
        while not self._closing.is_set():
            try:
                frame = bus.recv(RECEIVE_POLL_S)
            except (can.CanError, OSError) as error:
                if not self._closing.is_set():
                    self._bus_error = error
                    self._notify()
                return
            if frame is None or frame.is_error_frame:
                continue
            stamp = time.monotonic()
            frame_id = frame.arbitration_id | (EXTENDED_FLAG if frame.is_extended_id else 0)
            data = b"" if frame.is_remote_frame else bytes(frame.data)
            side = self._side_routes.get(frame_id)
            if side is not None:
                if side(data):
                    self._notify()
            elif feed(frame_id, data, stamp):
                self._notify()


def _resolve(future: asyncio.Future[None]) -> None:
    if not future.done():
        future.set_result(None)
