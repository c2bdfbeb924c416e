"""Xsens MTi over Xbus (MTData2 stream) on any pyserial URL: the ``Imu`` contract.

Handshake: GoToConfig, ReqDID (the DeviceID is the serial), SetOutputConfiguration
(PacketCounter, SampleTimeFine, Temperature, Acceleration, RateOfTurn) and
GoToMeasurement, each awaiting its acknowledgement (request MID + 1).
"""

from __future__ import annotations

import asyncio
from collections import deque

from turncal.drivers.imu.base import ImuError, ImuInfo, ImuTimeout, SampleBlock, lost_samples
from turncal.drivers.imu.mtdata2 import (
    COUNTER_MODULUS,
    TICKS_PER_SECOND,
    TIME_MODULUS,
    FrameParser,
    Message,
    Mid,
    Samples,
    Xdi,
    message,
    output_configuration,
    unwrap,
)
from turncal.drivers.link import ByteLink, Chunk, LinkError, LinkTimeout, SerialSettings

EVERY_FRAME = 0xFFFF  # output frequency: in every MTData2 frame
MODEL = "Xsens MTi"

# Error codes an MTi may report in an Error (0x42) message (Xsens XsResultValue)
ERROR_CODES: dict[int, str] = {
    0x03: "invalid period",
    0x04: "invalid or unimplemented message",
    0x20: "baud rate out of range",
    0x21: "invalid parameter",
    0x28: "device error",
    0x29: "data overflow",
    0x2A: "sample buffer overflow",
}


def describe_error(data: bytes) -> str:
    """``0x21 (invalid parameter)`` for the data of an Error message."""
    if not data:
        return "without an error code"
    code = data[0]
    name = ERROR_CODES.get(code)
    return f"0x{code:02X}" + (f" ({name})" if name else "")


class XsensImu:
    """An Xsens MTi streaming MTData2; every wait is bounded by ``timeout_s`` (s)."""

    def __init__(
        self, url: str, timeout_s: float = 2.0, settings: SerialSettings | None = None
    ) -> None:
        self.url = url
        self.timeout_s = timeout_s
        self._settings = settings
        self._link = ByteLink(url, settings)
        self._parser = FrameParser()
        self._replies: deque[Message] = deque(maxlen=64)
        self._reset_stream()

    def _reset_stream(self) -> None:
        """Forget buffered samples, unwrapping state and error counts (a new stream)."""
        self._parts: list[Samples] = []
        self._counter: int | None = None  # last unwrapped PacketCounter
        self._ticks: int | None = None  # last unwrapped SampleTimeFine
        self._rejected = 0
        self._skipped = 0

    async def connect(self) -> None:
        """Open the link (a fresh one, so a reconnect starts clean)."""
        self._link = ByteLink(self.url, self._settings)
        self._parser = FrameParser()
        try:
            await self._link.open(self.timeout_s)
        except LinkError as error:
            raise ImuError(f"Xsens {self.url}: {error}") from None

    async def identify(self) -> ImuInfo:
        """Go to config and read the DeviceID: serial = 8 upper-case hex digits."""
        await self._exchange("GoToConfig", Mid.GO_TO_CONFIG)
        data = await self._exchange("ReqDID", Mid.REQ_DID)
        if len(data) != 4:
            raise ImuError(f"Xsens {self.url}: DeviceID has {len(data)} bytes, expected 4")
        return ImuInfo(serial=f"{int.from_bytes(data, 'big'):08X}", model=MODEL)

    async def start(self, rate_hz: float) -> None:
        """Configure the five outputs at ``rate_hz`` (Hz) and go to measurement."""
        hz = int(rate_hz)
        if not 1 <= hz < EVERY_FRAME:
            raise ImuError(f"Xsens {self.url}: output rate {rate_hz:g} Hz out of range")
        await self._exchange("GoToConfig", Mid.GO_TO_CONFIG)
        self._reset_stream()
        config = output_configuration(
            [
                (Xdi.PACKET_COUNTER, EVERY_FRAME),
                (Xdi.SAMPLE_TIME_FINE, EVERY_FRAME),
                (Xdi.TEMPERATURE, hz),
                (Xdi.ACCELERATION, hz),
                (Xdi.RATE_OF_TURN, hz),
            ]
        )
        applied = await self._exchange(
            "SetOutputConfiguration", Mid.SET_OUTPUT_CONFIGURATION, config
        )
        if applied != config:
            raise ImuError(
                f"Xsens {self.url}: SetOutputConfiguration applied {applied.hex(' ')}"
                f" instead of {config.hex(' ')}"
            )
        await self._exchange("GoToMeasurement", Mid.GO_TO_MEASUREMENT)

    async def read_block(self, timeout_s: float) -> SampleBlock:
        """Wait up to ``timeout_s`` (s) for a sample, then return every buffered one."""
        loop = asyncio.get_running_loop()
        deadline = loop.time() + timeout_s
        self._ingest(self._pending())
        while not self._parts:
            remaining = deadline - loop.time()
            if remaining <= 0:
                raise ImuTimeout(
                    f"Xsens {self.url}: no MTData2 sample within {timeout_s:g} s"
                    f" ({self._rejected} frames rejected)"
                )
            self._ingest(await self._read(remaining, "MTData2 samples"))
        self._ingest(self._pending())
        return self._take_block()

    async def stop(self) -> None:
        """Back to configuration state (streaming stops)."""
        await self._exchange("GoToConfig", Mid.GO_TO_CONFIG)

    async def close(self) -> None:
        """Close the link."""
        await self._link.close()

    def _take_block(self) -> SampleBlock:
        """Every buffered sample as one block, unwrapped after the previous block."""
        samples = Samples.concatenate(self._parts)
        counter = unwrap(samples.counter, COUNTER_MODULUS, self._counter)
        ticks = unwrap(samples.sample_time_fine, TIME_MODULUS, self._ticks)
        lost = lost_samples(counter, self._counter)
        block = SampleBlock(
            counter=counter,
            sample_time_s=ticks / TICKS_PER_SECOND,
            host_time_s=samples.host_time,
            specific_force=samples.acceleration,
            angular_rate=samples.rate_of_turn,
            temperature_c=samples.temperature,
            rejected_frames=self._rejected,
            lost_samples=lost,
            extra={"skipped_bytes": float(self._skipped)},
        )
        self._parts, self._rejected, self._skipped = [], 0, 0
        self._counter, self._ticks = int(counter[-1]), int(ticks[-1])
        return block

    async def _exchange(self, step: str, mid: Mid, data: bytes = b"") -> bytes:
        """Send one request and return the data of its acknowledgement (MID + 1)."""
        self._ingest(self._pending())
        self._replies.clear()
        try:
            await self._link.write(message(mid, data))
        except LinkError as error:
            raise ImuError(f"Xsens {self.url}: {step}: {error}") from None
        ack = mid + 1
        loop = asyncio.get_running_loop()
        deadline = loop.time() + self.timeout_s
        while True:
            while self._replies:
                reply = self._replies.popleft()
                if reply.mid == ack:
                    return reply.data
                if reply.mid == Mid.ERROR:
                    raise ImuError(
                        f"Xsens {self.url}: {step} refused: Error {describe_error(reply.data)}"
                    )
            remaining = deadline - loop.time()
            if remaining <= 0:
                raise ImuTimeout(
                    f"Xsens {self.url}: {step}: no reply 0x{ack:02X} within {self.timeout_s:g} s"
                )
            self._ingest(await self._read(remaining, f"{step} reply"))

    async def _read(self, timeout_s: float, awaited: str) -> list[Chunk]:
        """The next chunk within ``timeout_s`` (s), or none; a lost link raises ImuError."""
        try:
            return [await self._link.read(timeout_s)]
        except LinkTimeout:
            return []
        except LinkError as error:
            raise ImuError(f"Xsens {self.url}: awaiting {awaited}: {error}") from None

    def _pending(self) -> list[Chunk]:
        """The chunks already received (no waiting); a lost link raises ImuError."""
        try:
            return self._link.pending()
        except LinkError as error:
            raise ImuError(f"Xsens {self.url}: {error}") from None

    def _ingest(self, chunks: list[Chunk]) -> None:
        """Parse chunks: samples are buffered, other messages queued for the handshake."""
        for chunk in chunks:
            parsed = self._parser.feed(chunk.data, chunk.host_time_s)
            if len(parsed.samples):
                self._parts.append(parsed.samples)
            self._replies.extend(parsed.messages)
            self._rejected += parsed.rejected
            self._skipped += parsed.skipped
