"""VectorNav subset of a simulated VN-100: ASCII register commands, binary output packets.

Host lines ``$VN<CMD>,<args>*XX`` end with LF (CR LF accepted); XX is the XOR of the
characters between ``$`` and ``*`` in 2 hex digits. Each line gets one reply:
``$VNRRG,03`` -> ``$VNRRG,03,<serial>``, ``$VNRRG,01`` -> ``$VNRRG,01,VN-100-SIM``,
``$VNRRG,04`` -> ``$VNRRG,04,0.1.0.0``; ``$VNWRG,75,<mode>,<divisor>,05,0001,0610`` is echoed
(mode 1 streams at 800/divisor Hz, after the echo; mode 0 stops, before it).
``$VNRRG,25`` / ``$VNRRG,84`` read the accelerometer / gyro compensation (C00..C22, B0..B2 as
``%+.6E``), ``$VNWRG,25,<12 numbers>`` / ``84`` write it (echoed as read), ``$VNWNV`` saves
them (echoed); the packets carry ``C (raw - B)``. A missing or wrong checksum ->
``$VNERR,03``; another command -> ``$VNERR,04``; another register -> ``$VNERR,08``; a
register write with bad values -> ``$VNERR,07``. Replies end with CR LF and carry upper-case
checksums.

Binary packet: FA 05 01 00 10 06 (groups Common + IMU; Common TimeStartup; IMU Temp, Accel,
AngularRate), then little-endian TimeStartup u64 ns, Temp f32 degC, Accel 3 x f32 m/s^2,
AngularRate 3 x f32 rad/s, then CRC16-CCITT of the bytes after FA, big-endian.
"""

from __future__ import annotations

import re
from functools import reduce
from operator import xor

import numpy as np
from numpy.typing import NDArray

from turncal.drivers.imu.base import SampleBlock
from turncal.drivers.imu.compensation import Compensation, Triad
from turncal.drivers.sim.compensation_memory import CompensationMemory

HEADER = bytes.fromhex("FA 05 01 00 10 06")
MODEL = "VN-100-SIM"
FIRMWARE = "0.1.0.0"
BASE_RATE_HZ = 800.0
"""The output rate is BASE_RATE_HZ / divisor."""
ERROR_CHECKSUM = 3
ERROR_COMMAND = 4
ERROR_PARAMETER = 7
ERROR_REGISTER = 8
COMPENSATION_REGISTERS: dict[int, Triad] = {25: "accel", 84: "gyro"}
OUTPUT_GROUPS = (0x05, 0x0001, 0x0610)
"""Register 75's groups and per-group field masks, the only ones served."""

PACKET = np.dtype(
    [
        ("header", "u1", (len(HEADER),)),
        ("time_startup", "<u8"),
        ("temperature", "<f4"),
        ("accel", "<f4", (3,)),
        ("angular_rate", "<f4", (3,)),
        ("crc", ">u2"),
    ]
)
"""One whole binary packet, packed."""

_SENTENCE = re.compile(r"\$([^*]*)\*([0-9A-Fa-f]{2})")


def checksum(body: str) -> int:
    """XOR of the characters of ``body`` (the text between ``$`` and ``*``)."""
    return reduce(xor, body.encode("latin-1"), 0)


def sentence(body: str) -> bytes:
    """``$<body>*XX`` with CR LF."""
    return f"${body}*{checksum(body):02X}\r\n".encode("latin-1")


def crc16(rows: NDArray[np.uint8]) -> NDArray[np.uint32]:
    """CRC16-CCITT (poly 0x1021, init 0) of every row, by VectorNav's byte-wise recurrence."""
    crc = np.zeros(rows.shape[0], np.uint32)
    low, word = np.uint32(0xFF), np.uint32(0xFFFF)
    for column in rows.T.astype(np.uint32):
        crc = ((crc >> np.uint32(8)) | (crc << np.uint32(8))) & word
        crc ^= column
        crc ^= (crc & low) >> np.uint32(4)
        crc ^= (crc << np.uint32(12)) & word
        crc ^= ((crc & low) << np.uint32(5)) & word
    return crc


def _template() -> NDArray[np.void]:
    row = np.zeros(1, PACKET)
    row["header"] = tuple(HEADER)
    return row


_TEMPLATE = _template()


class VectorNavSession:
    """One client of the simulated VN-100: answers register commands, encodes sample blocks."""

    corruptible = slice(len(HEADER), PACKET.itemsize - 2)
    """Bytes of a packet that a corruption fault may flip: the payload."""

    def __init__(self, serial: str, memory: CompensationMemory | None = None) -> None:
        self.stream_hz: float | None = None
        self.memory = memory if memory is not None else CompensationMemory()
        self._registers = {1: MODEL, 3: serial, 4: FIRMWARE}
        self._buffer = bytearray()

    def feed(self, data: bytes) -> None:
        """Bytes from the host."""
        self._buffer += data

    def next_reply(self) -> bytes | None:
        """Handle the next complete host line; its reply, or None when no line is complete."""
        while (end := self._buffer.find(b"\n")) >= 0:
            line = self._buffer[:end].decode("latin-1").strip()
            del self._buffer[: end + 1]
            if line:
                return self._handle(line)
        return None

    def _handle(self, line: str) -> bytes:
        match = _SENTENCE.fullmatch(line)
        if match is None or checksum(match[1]) != int(match[2], 16):
            return sentence(f"VNERR,{ERROR_CHECKSUM:02d}")
        body = match[1]
        fields = body.split(",")
        command = fields[0].upper()
        if command == "VNWNV" and len(fields) == 1:
            self.memory.save()
            return sentence("VNWNV")
        if command not in ("VNRRG", "VNWRG") or len(fields) < 2 or not fields[1].isdigit():
            return sentence(f"VNERR,{ERROR_COMMAND:02d}")
        register = int(fields[1])
        if register in COMPENSATION_REGISTERS:
            return self._compensation(command, register, fields[2:])
        if command == "VNRRG" and len(fields) == 2 and register in self._registers:
            return sentence(f"VNRRG,{register:02d},{self._registers[register]}")
        if command == "VNWRG" and register == 75:
            return self._outputs(body, fields[2:])
        return sentence(f"VNERR,{ERROR_REGISTER:02d}")

    def _outputs(self, body: str, values: list[str]) -> bytes:
        """Register 75: mode 0 or 1, divisor, and the one layout served."""
        try:
            mode, divisor = int(values[0]), int(values[1])
            groups = tuple(int(field, 16) for field in values[2:])
        except (ValueError, IndexError):
            return sentence(f"VNERR,{ERROR_PARAMETER:02d}")
        if mode not in (0, 1) or divisor < 1 or groups != OUTPUT_GROUPS:
            return sentence(f"VNERR,{ERROR_PARAMETER:02d}")
        self.stream_hz = BASE_RATE_HZ / divisor if mode else None
        return sentence(body)

    def _compensation(self, command: str, register: int, values: list[str]) -> bytes:
        """Registers 25 and 84: read them, or write 12 finite numbers into them."""
        triad = COMPENSATION_REGISTERS[register]
        if command == "VNWRG":
            try:
                written = Compensation.of_values([float(value) for value in values])
            except ValueError:
                return sentence(f"VNERR,{ERROR_PARAMETER:02d}")
            self.memory.write(triad, written)
        elif values:
            return sentence(f"VNERR,{ERROR_PARAMETER:02d}")
        held = ",".join(f"{value:+.6E}" for value in self.memory.active[triad].values)
        return sentence(f"{command},{register:02d},{held}")

    def encode(self, block: SampleBlock) -> NDArray[np.uint8]:
        """One binary packet per sample, as rows of bytes."""
        n = len(block)
        block = self.memory.apply(block)
        packets = np.repeat(_TEMPLATE, n)
        packets["time_startup"] = np.round(block.sample_time_s * 1e9).astype(np.uint64)
        packets["temperature"] = block.temperature_c
        packets["accel"] = block.specific_force
        packets["angular_rate"] = block.angular_rate
        raw: NDArray[np.uint8] = packets.view(np.uint8).reshape(n, PACKET.itemsize)
        packets["crc"] = crc16(raw[:, 1:-2])
        return raw
