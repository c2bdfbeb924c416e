"""Xsens Xbus / MTData2 subset of a simulated MTi: configuration handshake, then one MTData2
message per sample.

A message is FA (preamble), FF (BID), MID, LEN, data, checksum; LEN >= 255 is sent as FF and
a u16 BE; the sum of BID..checksum is 0 mod 256. Each host message gets one reply:
GoToConfig 0x30 -> 0x31 (streaming stops before the ack), ReqDID 0x00 -> DeviceID 0x01 (u32
BE), SetOutputConfiguration 0xC0 -> 0xC1 echoing the data (the output rate is the frequency of
the Acceleration 0x4020 entry; without one, or with a length not a multiple of 4, Error 0x42
code 0x21), GoToMeasurement 0x10 -> 0x11 (streaming starts after the ack), anything else ->
Error 0x42 code 0x04. Bytes that do not frame, or fail the checksum, are skipped silently.
The output configuration is not otherwise checked: MTData2 always carries the five XDIs of
``OUTPUTS``, big-endian.
"""

from __future__ import annotations

import re
from typing import Any

import numpy as np
from numpy.typing import NDArray

from turncal.drivers.imu.base import SampleBlock

PREAMBLE = 0xFA
BID = 0xFF
MID_GO_TO_CONFIG = 0x30
MID_REQ_DID = 0x00
MID_DEVICE_ID = 0x01
MID_SET_OUTPUT_CONFIGURATION = 0xC0
MID_GO_TO_MEASUREMENT = 0x10
MID_ERROR = 0x42
MID_MTDATA2 = 0x36
ERROR_INVALID_MESSAGE = 0x04
ERROR_INVALID_PARAMETER = 0x21
XDI_ACCELERATION = 0x4020
MAX_MESSAGE_DATA = 2048
"""A host message announcing more data than this is taken for noise."""

OUTPUTS: tuple[tuple[str, int, str, tuple[int, ...]], ...] = (
    ("packet_counter", 0x1020, ">u2", ()),
    ("sample_time_fine", 0x1060, ">u4", ()),
    ("temperature", 0x0810, ">f4", ()),
    ("acceleration", XDI_ACCELERATION, ">f4", (3,)),
    ("rate_of_turn", 0x8020, ">f4", (3,)),
)
"""MTData2 contents in order: field name, XDI, big-endian type, shape."""


def _mtdata2() -> np.dtype[np.void]:
    fields: list[Any] = [("head", "u1", (4,))]
    for name, _, fmt, shape in OUTPUTS:
        fields += [(f"{name}_xdi", ">u2"), (f"{name}_size", "u1"), (name, fmt, shape)]
    return np.dtype([*fields, ("checksum", "u1")])


MTDATA2 = _mtdata2()
"""One whole MTData2 message, packed."""


def _template() -> NDArray[np.void]:
    row = np.zeros(1, MTDATA2)
    row["head"] = (PREAMBLE, BID, MID_MTDATA2, MTDATA2.itemsize - 5)
    for name, xdi, _, _ in OUTPUTS:
        row[f"{name}_xdi"] = xdi
        row[f"{name}_size"] = MTDATA2[name].itemsize
    return row


_TEMPLATE = _template()


def device_id(serial: str) -> int:
    """The DeviceID of a unit: its serial read as 8 hex digits."""
    if not re.fullmatch(r"[0-9A-Fa-f]{8}", serial):
        raise ValueError(f"an Xsens DeviceID needs an 8-hex-digit serial, got {serial!r}")
    return int(serial, 16)


def message(mid: int, data: bytes = b"") -> bytes:
    """One Xbus message (BID FF) with its checksum."""
    size = len(data)
    length = bytes([size]) if size < 0xFF else bytes([0xFF]) + size.to_bytes(2, "big")
    body = bytes([BID, mid]) + length + data
    return bytes([PREAMBLE]) + body + bytes([-sum(body) & 0xFF])


class XsensSession:
    """One client of the simulated MTi: parses host messages, encodes sample blocks."""

    corruptible = slice(4, MTDATA2.itemsize - 1)
    """Bytes of a frame that a corruption fault may flip: the MTData2 data."""

    def __init__(self, device: int, rate_hz: float) -> None:
        self.stream_hz: float | None = None
        self._device = device
        self._rate_hz = rate_hz
        self._buffer = bytearray()

    def feed(self, data: bytes) -> None:
        """Bytes from the host."""
        self._buffer += data

    def next_reply(self) -> bytes | None:
        """Handle the next complete host message; its reply, or None when none is complete."""
        buffer = self._buffer
        while (start := buffer.find(PREAMBLE)) >= 0:
            del buffer[:start]
            if len(buffer) < 4:
                return None
            size, header = buffer[3], 4
            if size == 0xFF:
                if len(buffer) < 6:
                    return None
                size, header = int.from_bytes(buffer[4:6], "big"), 6
            end = header + size + 1
            if buffer[1] != BID or size > MAX_MESSAGE_DATA:
                del buffer[0]
                continue
            if len(buffer) < end:
                return None
            if sum(buffer[1:end]) % 256:
                del buffer[0]
                continue
            mid, data = buffer[2], bytes(buffer[header : end - 1])
            del buffer[:end]
            return self._handle(mid, data)
        buffer.clear()
        return None

    def _handle(self, mid: int, data: bytes) -> bytes:
        if mid == MID_GO_TO_CONFIG:
            self.stream_hz = None
            return message(mid + 1)
        if mid == MID_REQ_DID:
            return message(MID_DEVICE_ID, self._device.to_bytes(4, "big"))
        if mid == MID_SET_OUTPUT_CONFIGURATION:
            entries = [data[k : k + 4] for k in range(0, len(data), 4)]
            rates = [
                int.from_bytes(entry[2:], "big")
                for entry in entries
                if int.from_bytes(entry[:2], "big") == XDI_ACCELERATION
            ]
            if len(data) % 4 or not rates or rates[0] == 0:
                return message(MID_ERROR, bytes([ERROR_INVALID_PARAMETER]))
            self._rate_hz = float(rates[0])
            return message(mid + 1, data)
        if mid == MID_GO_TO_MEASUREMENT:
            self.stream_hz = self._rate_hz
            return message(mid + 1)
        return message(MID_ERROR, bytes([ERROR_INVALID_MESSAGE]))

    def encode(self, block: SampleBlock) -> NDArray[np.uint8]:
        """One MTData2 message per sample, as rows of bytes."""
        n = len(block)
        frames = np.repeat(_TEMPLATE, n)
        frames["packet_counter"] = block.counter % 65536
        frames["sample_time_fine"] = np.round(block.sample_time_s * 1e4).astype(np.int64) % 2**32
        frames["temperature"] = block.temperature_c
        frames["acceleration"] = block.specific_force
        frames["rate_of_turn"] = block.angular_rate
        raw: NDArray[np.uint8] = frames.view(np.uint8).reshape(n, MTDATA2.itemsize)
        raw[:, -1] = -raw[:, 1:-1].sum(axis=1, dtype=np.int64) & 0xFF
        return raw
