"""VectorNav IMU over its binary output (see ``vnbinary`` for the wire format).

Configuration is ASCII, one command at a time, each awaited with a timeout:
``$VNRRG,01/03/04`` read model, serial and firmware; ``$VNWRG,75,1,<divisor>,05,0001,0610``
starts binary output on port 1 at 800 Hz / divisor, mode 0 stops it. The device reports no
packet counter here, so the counter is TimeStartup x rate, rounded.

User compensation: register 25 (accelerometer) and 84 (gyro) hold C00..C22, B0..B2, and
the outputs configured here are ``C (raw - B)``; ``$VNWNV`` saves the registers to
non-volatile memory.
"""

from __future__ import annotations

import time

import numpy as np

from turncal.drivers.imu.base import ImuError, ImuInfo, ImuTimeout, SampleBlock
from turncal.drivers.imu.compensation import Compensation, Triad
from turncal.drivers.imu.vnbinary import (
    COMMON_MASK,
    GROUPS,
    IMU_MASK,
    Parsed,
    VnParser,
    ascii_command,
)
from turncal.drivers.link import ByteLink, Chunk, LinkError, LinkTimeout, SerialSettings

IMU_RATE_HZ = 800
"""The IMU's internal sample rate that the output divisor divides, Hz."""

_OUTPUTS = f"{GROUPS:02X},{COMMON_MASK:04X},{IMU_MASK:04X}"
COMPENSATION_REGISTERS: dict[Triad, int] = {"accel": 25, "gyro": 84}
"""The compensation register of each triad."""
ECHO_TOLERANCE = 1e-6
"""How far (relative) an echoed compensation value may be from the one written."""


class VectorNavImu:
    """A VectorNav unit on ``url`` (any pyserial URL); commands wait ``timeout_s`` (s)."""

    def __init__(
        self, url: str, timeout_s: float = 2.0, settings: SerialSettings | None = None
    ) -> None:
        self.url = url
        self.timeout_s = timeout_s
        self._link = ByteLink(url, settings)
        self._parser = VnParser()
        self._samples: list[Parsed] = []
        self._rate_hz: float | None = None
        self._divisor = 1
        self._last_counter: int | None = None
        self._rejected = 0
        self._skipped = 0

    async def connect(self) -> None:
        """Open the link."""
        try:
            await self._link.open(self.timeout_s)
        except LinkError as error:
            raise ImuError(f"VectorNav: {error}") from None

    async def identify(self) -> ImuInfo:
        """Read model (register 1), serial number (3) and firmware version (4)."""
        model = await self._read_register(1)
        serial = await self._read_register(3)
        firmware = await self._read_register(4)
        return ImuInfo(serial=serial, model=model, firmware=firmware)

    async def start(self, rate_hz: float) -> None:
        """Stream at ``rate_hz`` (800 Hz / an integer); samples before the echo are dropped."""
        divisor = round(IMU_RATE_HZ / rate_hz) if rate_hz > 0 else 0
        if not 1 <= divisor <= 0xFFFF or abs(IMU_RATE_HZ / divisor - rate_hz) > 1e-9 * rate_hz:
            raise ImuError(f"VectorNav: rate {rate_hz:g} Hz is not {IMU_RATE_HZ} Hz / an integer")
        self._rate_hz, self._divisor, self._last_counter = None, divisor, None
        self._samples.clear()
        self._rejected = self._skipped = 0
        after_echo = await self._write_outputs(1)
        self._rate_hz = IMU_RATE_HZ / divisor
        self._samples = [after_echo] if len(after_echo) else []

    async def read_block(self, timeout_s: float) -> SampleBlock:
        """Wait up to ``timeout_s`` (s) for a sample; return every sample received so far."""
        rate_hz = self._rate_hz
        if rate_hz is None:
            raise ImuError("VectorNav: read_block before start")
        self._absorb(self._pending())
        deadline = time.monotonic() + timeout_s
        while not self._samples:
            what = f"binary packet within {timeout_s:g} s"
            if self._skipped:
                what += f" ({self._skipped} bytes of other data skipped)"
            self._absorb([await self._next_chunk(deadline, what)])
        self._absorb(self._pending())
        return self._block(rate_hz)

    async def stop(self) -> None:
        """Stop the binary output (mode 0) and drop buffered samples."""
        self._rate_hz = None
        await self._write_outputs(0)
        self._samples.clear()

    async def close(self) -> None:
        """Close the link (streaming is left as it is)."""
        await self._link.close()

    async def read_compensation(self, triad: Triad) -> Compensation:
        """The triad's compensation register (25 or 84) as the unit holds it now."""
        register = COMPENSATION_REGISTERS[triad]
        reply, _ = await self._command(f"VNRRG,{register:02d}", "VNRRG", register)
        return _compensation(reply, f"register {register}")

    async def write_compensation(self, triad: Triad, compensation: Compensation) -> None:
        """Write the triad's compensation register; the echo must carry the values written."""
        register = COMPENSATION_REGISTERS[triad]
        values = ",".join(f"{value:.9g}" for value in compensation.values)
        reply, _ = await self._command(f"VNWRG,{register:02d},{values}", "VNWRG", register)
        echoed = _compensation(reply, f"the echo of register {register}")
        if echoed.largest_difference(compensation) > ECHO_TOLERANCE:
            raise ImuError(f"VectorNav: register {register} was echoed as {','.join(reply[2:])}")

    async def save_compensation(self) -> None:
        """``$VNWNV``: every register, compensation included, saved to non-volatile memory."""
        await self._command("VNWNV", "VNWNV", None)

    async def _read_register(self, register: int) -> str:
        reply, _ = await self._command(f"VNRRG,{register:02d}", "VNRRG", register)
        return ",".join(reply[2:])

    async def _write_outputs(self, mode: int) -> Parsed:
        """Write register 75; return the samples that followed the echo in its parse."""
        args = f"{mode},{self._divisor},{_OUTPUTS}"
        reply, after = await self._command(f"VNWRG,75,{args}", "VNWRG", 75)
        if _normalised(reply[2:]) != _normalised(args.split(",")):
            raise ImuError(f"VectorNav: $VNWRG,75,{args} was echoed as {','.join(reply)}")
        return after

    async def _command(
        self, body: str, verb: str, register: int | None
    ) -> tuple[list[str], Parsed]:
        """Send ``$body``; its reply's fields (verb, register, values...) and later samples.

        ``register`` None: the reply is the bare verb (``$VNWNV``)."""
        self._absorb(self._pending())  # replies that arrive before the command are stale
        try:
            await self._link.write(ascii_command(body))
        except LinkError as error:
            raise ImuError(f"VectorNav: ${body}: {error}") from None
        deadline = time.monotonic() + self.timeout_s
        what = f"reply to ${body} within {self.timeout_s:g} s"
        while True:
            parsed = self._absorb([await self._next_chunk(deadline, what)])
            for line in parsed.lines:
                fields = line.text.split(",")
                if fields[0] == "VNERR":
                    raise ImuError(f"VectorNav rejected ${body}: error {','.join(fields[1:])}")
                if fields[0] != verb:
                    continue
                if register is None or (len(fields) > 1 and _is_register(fields[1], register)):
                    return fields, parsed.samples_from(line.position)

    async def _next_chunk(self, deadline: float, what: str) -> Chunk:
        try:
            return await self._link.read(max(deadline - time.monotonic(), 0.0))
        except LinkTimeout:
            raise ImuTimeout(f"VectorNav: no {what}") from None
        except LinkError as error:
            raise ImuError(f"VectorNav: {error}") from None

    def _pending(self) -> list[Chunk]:
        try:
            return self._link.pending()
        except LinkError as error:
            raise ImuError(f"VectorNav: {error}") from None

    def _absorb(self, chunks: list[Chunk]) -> Parsed:
        """Parse chunks, keeping the samples while streaming."""
        parsed = self._parser.feed_chunks((chunk.data, chunk.host_time_s) for chunk in chunks)
        self._rejected += parsed.rejected
        self._skipped += parsed.skipped_bytes
        if self._rate_hz is not None and len(parsed):
            self._samples.append(parsed)
        return parsed

    def _block(self, rate_hz: float) -> SampleBlock:
        samples, self._samples = self._samples, []
        time_ns = np.concatenate([parsed.time_startup_ns for parsed in samples])
        sample_time_s = time_ns.astype(np.float64) / 1e9
        counter = np.rint(sample_time_s * rate_hz).astype(np.int64)
        previous = counter[:1] - 1 if self._last_counter is None else [self._last_counter]
        steps = np.diff(np.concatenate((previous, counter)))
        self._last_counter = int(counter[-1])
        block = SampleBlock(
            counter=counter,
            sample_time_s=sample_time_s,
            host_time_s=np.concatenate([parsed.host_time_s for parsed in samples]),
            specific_force=np.concatenate([parsed.accel for parsed in samples]),
            angular_rate=np.concatenate([parsed.angular_rate for parsed in samples]),
            temperature_c=np.concatenate([parsed.temperature_c for parsed in samples]),
            rejected_frames=self._rejected,
            lost_samples=int(np.sum(np.maximum(steps - 1, 0))),
        )
        self._rejected = self._skipped = 0
        return block


def _compensation(reply: list[str], what: str) -> Compensation:
    """The 12 values after verb and register in a reply, as a compensation."""
    try:
        return Compensation.of_values([float(field) for field in reply[2:]])
    except ValueError:
        raise ImuError(
            f"VectorNav: {what} is {','.join(reply[2:])!r}, not 12 finite numbers"
        ) from None


def _is_register(field: str, register: int) -> bool:
    return field.isdigit() and int(field) == register


def _normalised(fields: list[str]) -> list[int]:
    """Register 75 values as numbers: mode and divisor decimal, groups and masks hex."""
    try:
        return [int(f, 10 if i < 2 else 16) for i, f in enumerate(fields)]
    except ValueError:
        return []
