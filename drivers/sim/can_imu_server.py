"""The simulated CAN IMU: a bench IMU link's samples as DBC frames, host Commands obeyed.

Frames leave through ``send(frame_id, data)`` (wire it to a CAN hub's ``inject`` or
a python-can bus's ``send``; the DBC's frames are 11-bit) and host frames come in
through ``receive(frame_id, data)``, which any thread may call. ``run()`` is the
unit powered up: it sends Identity once, then obeys Commands until cancelled:
Start at RateHz starts the link at that rate and streams every sample as its Accel,
Gyro and Time frames (in that order, encoded with cantools), Stop stops it, Identify
sends Identity. Samples go out in blocks as ``streaming.stream_blocks`` paces them.
When the DBC describes the compensation (``can_compensation``), the unit keeps its
registers in ``memory``, answers CompensationSet, ReadCompensation and SaveCompensation,
and sends ``C (raw - B)``.
``drop_fraction`` (read live) is the probability that a frame is not sent,
drawn from an rng seeded by ``seed``.
"""

from __future__ import annotations

import asyncio
import contextlib
import math
import re
from collections import deque
from collections.abc import Callable
from typing import cast

import numpy as np
from cantools.database.can import Message
from numpy.typing import NDArray

from turncal.drivers.imu.base import SampleBlock
from turncal.drivers.imu.can_compensation import (
    COMPENSATION_COMMANDS,
    IN_EFFECT,
    SAVED,
    takes_compensation,
)
from turncal.drivers.imu.can_imu import COMMANDS, ImuDbc, load_imu_dbc
from turncal.drivers.imu.compensation import TRIADS, Compensation
from turncal.drivers.sim.compensation_memory import CompensationMemory
from turncal.drivers.sim.streaming import StreamingLink, stream_blocks

FIRMWARE = (1, 0, 0)
"""Firmware version (major, minor, patch) the unit reports."""

Send = Callable[[int, bytes], None]


class CanImuSimulator:
    """The unit at ``node`` on ``link`` (a ``SimImuLink``); serial = 8 hex digits."""

    def __init__(
        self,
        link: StreamingLink,
        node: int,
        send: Send,
        dbc_path: str | None = None,
        drop_fraction: float = 0.0,
        seed: int = 0,
        memory: CompensationMemory | None = None,
    ) -> None:
        self.dbc: ImuDbc = load_imu_dbc(dbc_path)
        self.compensated = takes_compensation(self.dbc)
        self.memory = memory if memory is not None else CompensationMemory()
        """The unit's compensation registers (applied only when its DBC describes them)."""
        names: tuple[str, ...] = ("Accel", "Gyro", "Time", "Identity", "Command")
        if self.compensated:
            names += ("CompensationSet", "CompensationValue")
        extended = [name for name in names if self.dbc.message(name).is_extended_frame]
        if extended:
            raise ValueError(f"DBC {self.dbc.path}: {extended} use 29-bit ids; send takes 11-bit")
        if not 0.0 <= drop_fraction <= 1.0:
            raise ValueError(f"drop_fraction must be in [0, 1], got {drop_fraction}")
        self.node = node
        self.drop_fraction = drop_fraction
        self._link = link
        self._send = send
        self._rng = np.random.default_rng(seed)
        self._ids = {name: self.dbc.frame_id(name, node) for name in names}
        self._command = self.dbc.message("Command")
        choices = self._command.get_signal_by_name("Command").choices
        self._commands = {int(code): str(name) for code, name in (choices or {}).items()}
        self._sequences = self.dbc.modulus("Accel", "Sequence")
        self._counters = self.dbc.modulus("Time", "SampleCounter")
        self._ticks = self.dbc.modulus("Time", "SampleTime")
        self._tick_s = self.dbc.scale("Time", "SampleTime")
        self._inbox: deque[tuple[str, tuple[float, ...]]] = deque()
        self._loop: asyncio.AbstractEventLoop | None = None
        self._woken: asyncio.Event | None = None
        self._stream: asyncio.Task[None] | None = None
        self._serial = 0
        self.rate_hz: float | None = None
        """The rate streaming at (Hz), None while stopped."""

    def receive(self, frame_id: int, data: bytes) -> None:
        """A frame from the host (any thread): Commands and compensation values to this node
        are queued for ``run``."""
        if self.compensated and frame_id == self._ids["CompensationSet"]:
            message = self.dbc.message("CompensationSet")
            if len(data) != message.length:
                return
            values = cast(dict[str, float], message.decode(data, decode_choices=False))
            arguments = (values["Triad"], values["Element"], values["Value"])
            self._inbox.append(("CompensationSet", arguments))
        elif frame_id == self._ids["Command"] and len(data) == self._command.length:
            values = cast(dict[str, float], self._command.decode(data, decode_choices=False))
            command = self._commands.get(int(values["Command"]))
            known = COMMANDS + (COMPENSATION_COMMANDS if self.compensated else ())
            if command not in known:
                return
            self._inbox.append((command, (float(values["RateHz"]),)))
        else:
            return
        loop, woken = self._loop, self._woken
        if loop is not None and woken is not None:
            with contextlib.suppress(RuntimeError):  # the loop closed meanwhile
                loop.call_soon_threadsafe(woken.set)

    async def run(self) -> None:
        """Power up: connect the link, announce Identity, obey Commands until cancelled."""
        self._loop = asyncio.get_running_loop()
        self._woken = asyncio.Event()
        await self._link.connect()
        serial = (await self._link.identify()).serial
        if not re.fullmatch(r"[0-9A-Fa-f]{8}", serial):
            raise ValueError(f"a CAN IMU serial must be 8 hex digits, got {serial!r}")
        self._serial = int(serial, 16)
        self._send_identity()
        try:
            while True:
                self._woken.clear()
                while self._inbox:
                    command, arguments = self._inbox.popleft()
                    await self._obey(command, arguments)
                if self._stream is not None and self._stream.done():
                    self._stream.result()  # a failed send ends the unit
                await self._woken.wait()
        finally:
            await self._stop_stream()
            self._loop = None

    async def _obey(self, command: str, arguments: tuple[float, ...]) -> None:
        rate_hz = arguments[0]
        if command == "CompensationSet":
            self._set_value(int(arguments[0]), int(arguments[1]), arguments[2])
        elif command == "ReadCompensation":
            self._send_values(IN_EFFECT)
        elif command == "SaveCompensation":
            self.memory.save()
            self._send_values(SAVED)
        elif command == "Identify":
            self._send_identity()
        elif command == "Stop":
            await self._stop_stream()
        elif rate_hz > 0.0 and rate_hz != self.rate_hz:
            await self._stop_stream()
            await self._link.start(rate_hz)
            self.rate_hz = rate_hz
            self._stream = asyncio.create_task(self._run_stream())
            woken = self._woken
            if woken is not None:
                self._stream.add_done_callback(lambda _: woken.set())

    async def _stop_stream(self) -> None:
        task, self._stream = self._stream, None
        if task is not None:
            task.cancel()
            await asyncio.gather(task, return_exceptions=True)
            await self._link.stop()
            self.rate_hz = None

    async def _run_stream(self) -> None:
        await stream_blocks(self._link, self.send_block)

    def send_block(self, block: SampleBlock) -> None:
        """Send each sample as its Accel, Gyro and Time frames, less the dropped ones."""
        frames = self.encode(block)
        keep = self._rng.random(len(frames)) >= self.drop_fraction
        for (frame_id, data), kept in zip(frames, keep.tolist(), strict=True):
            if kept:
                self._send(frame_id, data)

    def encode(self, block: SampleBlock) -> list[tuple[int, bytes]]:
        """The frames of ``block``: (frame id, data), three per sample in sending order."""
        if self.compensated:
            block = self.memory.apply(block)
        accel_message, gyro_message, time_message = (
            self.dbc.message(name) for name in ("Accel", "Gyro", "Time")
        )
        accel_id, gyro_id, time_id = (self._ids[name] for name in ("Accel", "Gyro", "Time"))
        accel = _saturate(accel_message, ("AccelX", "AccelY", "AccelZ"), block.specific_force)
        gyro = _saturate(gyro_message, ("GyroX", "GyroY", "GyroZ"), block.angular_rate)
        temperature = _saturate(time_message, ("Temperature",), block.temperature_c[:, None])
        ticks = np.rint(block.sample_time_s / self._tick_s).astype(np.int64) % self._ticks
        frames: list[tuple[int, bytes]] = []
        rows = zip(
            block.counter.tolist(),
            (ticks * self._tick_s).tolist(),
            temperature[:, 0].tolist(),
            accel.tolist(),
            gyro.tolist(),
            strict=True,
        )
        for counter, sample_time, temperature_c, (ax, ay, az), (gx, gy, gz) in rows:
            sequence = counter % self._sequences
            accel_values = {"AccelX": ax, "AccelY": ay, "AccelZ": az, "Sequence": sequence}
            gyro_values = {"GyroX": gx, "GyroY": gy, "GyroZ": gz, "Sequence": sequence}
            time_values = {
                "SampleCounter": counter % self._counters,
                "SampleTime": sample_time,
                "Temperature": temperature_c,
            }
            frames.append((accel_id, accel_message.encode(accel_values, strict=False)))
            frames.append((gyro_id, gyro_message.encode(gyro_values, strict=False)))
            frames.append((time_id, time_message.encode(time_values, strict=False)))
        return frames

    def _set_value(self, triad_index: int, element: int, value: float) -> None:
        """One value into effect (out-of-range triads and elements are ignored), echoed."""
        if not (0 <= triad_index < len(TRIADS) and 0 <= element < 12):
            return
        triad = TRIADS[triad_index]
        values = self.memory.active[triad].values
        values[element] = value
        with contextlib.suppress(ValueError):  # not finite: the unit keeps what it had
            self.memory.write(triad, Compensation.of_values(values))
        self._send_value(IN_EFFECT, triad_index, element)

    def _send_values(self, source: int) -> None:
        for triad_index in range(len(TRIADS)):
            for element in range(12):
                self._send_value(source, triad_index, element)

    def _send_value(self, source: int, triad_index: int, element: int) -> None:
        held = self.memory.active if source == IN_EFFECT else self.memory.saved
        value = float(held[TRIADS[triad_index]].values[element])
        message = self.dbc.message("CompensationValue")
        frame = {"Triad": triad_index, "Element": element, "Source": source, "Value": value}
        self._send(self._ids["CompensationValue"], message.encode(frame))

    def _send_identity(self) -> None:
        major, minor, patch = FIRMWARE
        values = {
            "SerialNumber": self._serial,
            "FirmwareMajor": major,
            "FirmwareMinor": minor,
            "FirmwarePatch": patch,
        }
        self._send(self._ids["Identity"], self.dbc.message("Identity").encode(values))


def _saturate(
    message: Message, names: tuple[str, ...], values: NDArray[np.float64]
) -> NDArray[np.float64]:
    """``values`` (n, len(names)) clipped to each signal's DBC range, as a sensor saturates."""
    low = [message.get_signal_by_name(name).minimum for name in names]
    high = [message.get_signal_by_name(name).maximum for name in names]
    return np.clip(
        values,
        [-math.inf if v is None else v for v in low],
        [math.inf if v is None else v for v in high],
    )
