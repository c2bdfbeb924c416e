"""VectorNav binary output and ASCII commands: framing, CRC, encoding, a stream parser.

The one binary layout turncal configures (register 75, groups 0x05):

- ``FA`` sync, groups ``05`` (bit0 Common, bit2 IMU), masks ``0001`` and ``0610`` as u16 LE,
  so the header is ``FA 05 01 00 10 06``;
- payload, little-endian: TimeStartup u64 (ns since startup), Temp f32 (degC),
  Accel 3 x f32 (m/s^2), AngularRate 3 x f32 (rad/s): 36 bytes;
- CRC16-CCITT (poly 0x1021, init 0, no reflection) of groups..payload, big-endian: 44 bytes.

ASCII messages are ``$<body>*XX\\r\\n``, XX the XOR of the body's characters in upper-case hex.
"""

from __future__ import annotations

import bisect
import re
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

SYNC = 0xFA
GROUPS = 0x05
COMMON_MASK = 0x0001
IMU_MASK = 0x0610
HEADER = bytes([SYNC, GROUPS, 0x01, 0x00, 0x10, 0x06])
PACKET_DTYPE = np.dtype(
    [
        ("header", "V6"),
        ("time_startup_ns", "<u8"),
        ("temperature_c", "<f4"),
        ("accel", "<f4", (3,)),
        ("angular_rate", "<f4", (3,)),
        ("crc", ">u2"),
    ]
)
PACKET_SIZE = PACKET_DTYPE.itemsize
MAX_ASCII_LINE = 256
"""Longest ASCII message kept waiting for its end, bytes."""


def _crc_table() -> tuple[int, ...]:
    table = []
    for byte in range(256):
        crc = byte << 8
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1021) if crc & 0x8000 else crc << 1
        table.append(crc & 0xFFFF)
    return tuple(table)


_TABLE = _crc_table()
_TABLE_NP = np.array(_TABLE, dtype=np.uint16)
_HEADER_NP = np.frombuffer(HEADER, dtype=np.uint8)
_ASCII_LINE = re.compile(rb"\$([\x20-\x23\x25-\x29\x2b-\x7e]{1,250})\*([0-9A-Fa-f]{2})\r?\n")
_ASCII_TAIL = re.compile(rb"\$[\x20-\x7e\r]*\Z")


def crc16_ccitt(data: bytes, crc: int = 0) -> int:
    """CRC16-CCITT (XMODEM: poly 0x1021, init ``crc``, no reflection) of ``data``."""
    for byte in data:
        crc = ((crc << 8) & 0xFFFF) ^ _TABLE[(crc >> 8) ^ byte]
    return crc


def _crc_rows(rows: NDArray[np.uint8]) -> NDArray[np.uint16]:
    """CRC16-CCITT of every row of a 2-D byte array (loops over columns, not rows)."""
    crc = np.zeros(rows.shape[0], dtype=np.uint16)
    for column in rows.T:
        crc = (crc << 8) ^ _TABLE_NP[(crc >> 8) ^ column]
    return crc


def packet(groups: int, masks: Sequence[int], payload: bytes) -> bytes:
    """One binary packet: sync, groups, u16 LE masks, payload and its big-endian CRC."""
    body = bytes([groups]) + b"".join(m.to_bytes(2, "little") for m in masks) + payload
    return bytes([SYNC]) + body + crc16_ccitt(body).to_bytes(2, "big")


def encode_packets(
    time_startup_ns: ArrayLike,
    temperature_c: ArrayLike,
    accel: ArrayLike,
    angular_rate: ArrayLike,
) -> bytes:
    """Back-to-back packets: times (n,) ns, degC (n,), m/s^2 and rad/s (n, 3)."""
    times = np.atleast_1d(np.asarray(time_startup_ns, dtype=np.uint64))
    records = np.zeros(times.shape[0], dtype=PACKET_DTYPE)
    records["header"] = HEADER
    records["time_startup_ns"] = times
    records["temperature_c"] = temperature_c
    records["accel"] = accel
    records["angular_rate"] = angular_rate
    rows = records.view(np.uint8).reshape(-1, PACKET_SIZE)
    records["crc"] = _crc_rows(rows[:, 1:-2])
    return records.tobytes()


def ascii_checksum(body: str) -> int:
    """The 8-bit XOR of the characters between '$' and '*'."""
    checksum = 0
    for char in body.encode("ascii"):
        checksum ^= char
    return checksum


def ascii_command(text: str) -> bytes:
    """``$<body>*XX\\r\\n`` for ``text`` given with or without its leading '$'."""
    body = text.removeprefix("$")
    if not body.isascii() or not body.isprintable() or any(c in body for c in "$*"):
        raise ValueError(f"not a VectorNav ASCII command body: {text!r}")
    return f"${body}*{ascii_checksum(body):02X}\r\n".encode("ascii")


class AsciiLine(NamedTuple):
    """A checked ASCII message body; ``position`` = samples of the same parse that preceded it."""

    position: int
    text: str


@dataclass(frozen=True)
class Parsed:
    """What one parse found: n samples (arrays share n), ASCII lines, and the discards."""

    time_startup_ns: NDArray[np.uint64]
    temperature_c: NDArray[np.float64]
    accel: NDArray[np.float64]
    angular_rate: NDArray[np.float64]
    host_time_s: NDArray[np.float64]
    lines: list[AsciiLine]
    rejected: int
    skipped_bytes: int

    def __len__(self) -> int:
        return int(self.time_startup_ns.shape[0])

    def samples_from(self, start: int) -> Parsed:
        """The samples from index ``start`` on, without lines or counts."""
        return Parsed(
            time_startup_ns=self.time_startup_ns[start:],
            temperature_c=self.temperature_c[start:],
            accel=self.accel[start:],
            angular_rate=self.angular_rate[start:],
            host_time_s=self.host_time_s[start:],
            lines=[],
            rejected=0,
            skipped_bytes=0,
        )


class VnParser:
    """Splits a byte stream into turncal-layout packets and ASCII lines.

    A packet is accepted only with the exact header and a good CRC, so a 0xFA inside a
    payload or garbage cannot start one. ``rejected`` counts header matches with a bad CRC
    and ASCII lines with a bad checksum; ``skipped_bytes`` counts every byte that belongs to
    no accepted packet or good line. Incomplete packets and lines wait for the next feed.
    Each sample's host time is the arrival time (s) of the chunk holding its last byte.
    """

    def __init__(self) -> None:
        self._buffer = bytearray()
        self._chunk_ends: list[int] = []
        self._chunk_times: list[float] = []

    def feed(self, data: bytes, host_time_s: float) -> Parsed:
        """Add one chunk that arrived at ``host_time_s`` and parse."""
        return self.feed_chunks([(data, host_time_s)])

    def feed_chunks(self, chunks: Iterable[tuple[bytes, float]]) -> Parsed:
        """Add chunks (bytes, host arrival time in s) in arrival order and parse once."""
        for data, host_time_s in chunks:
            if data:
                self._buffer += data
                self._chunk_ends.append(len(self._buffer))
                self._chunk_times.append(host_time_s)
        return self._parse()

    def _parse(self) -> Parsed:
        raw = bytes(self._buffer)
        data = np.frombuffer(raw, dtype=np.uint8)
        n = data.shape[0]
        starts = _header_positions(data)
        complete = starts[starts + PACKET_SIZE <= n]
        rows = data[complete[:, None] + np.arange(PACKET_SIZE)]
        good = _crc_rows(rows[:, 1:]) == 0
        accepted = _non_overlapping(complete[good])
        rows = rows[good][np.isin(complete[good], accepted)]
        rejected = _outside(complete[~good], accepted)

        tail_start = int(accepted[-1]) + PACKET_SIZE if accepted.size else 0
        keep = _keep_from(raw, starts, tail_start)
        lines, bad_lines, skipped = _between(raw, accepted, keep)
        ends = np.asarray(self._chunk_ends)
        chunk = np.searchsorted(ends, accepted + PACKET_SIZE - 1, side="right")
        host_time = np.asarray(self._chunk_times, dtype=np.float64)[chunk]
        self._trim(keep)
        records = rows.reshape(-1).view(PACKET_DTYPE)
        return Parsed(
            time_startup_ns=records["time_startup_ns"].astype(np.uint64),
            temperature_c=records["temperature_c"].astype(np.float64),
            accel=records["accel"].astype(np.float64).reshape(-1, 3),
            angular_rate=records["angular_rate"].astype(np.float64).reshape(-1, 3),
            host_time_s=host_time,
            lines=lines,
            rejected=rejected + bad_lines,
            skipped_bytes=skipped,
        )

    def _trim(self, keep: int) -> None:
        del self._buffer[:keep]
        first = bisect.bisect_right(self._chunk_ends, keep)
        self._chunk_ends = [end - keep for end in self._chunk_ends[first:]]
        self._chunk_times = self._chunk_times[first:]


def _header_positions(data: NDArray[np.uint8]) -> NDArray[np.intp]:
    """Positions where the full header starts (the header must fit in ``data``)."""
    limit = data.shape[0] - len(HEADER) + 1
    positions = np.flatnonzero(data[: max(limit, 0)] == SYNC)
    for offset in range(1, len(HEADER)):
        positions = positions[data[positions + offset] == _HEADER_NP[offset]]
    return positions


def _non_overlapping(starts: NDArray[np.intp]) -> NDArray[np.intp]:
    """Greedy earliest-first selection of packets that do not overlap (rarely needed)."""
    if starts.size < 2 or np.all(np.diff(starts) >= PACKET_SIZE):
        return starts
    chosen = [int(starts[0])]
    for start in starts[1:]:
        if start >= chosen[-1] + PACKET_SIZE:
            chosen.append(int(start))
    return np.array(chosen, dtype=np.intp)


def _between(raw: bytes, accepted: NDArray[np.intp], keep: int) -> tuple[list[AsciiLine], int, int]:
    """ASCII lines, bad-checksum lines and skipped bytes in the gaps between packets."""
    gap_starts = np.concatenate(([0], accepted + PACKET_SIZE))
    gap_stops = np.concatenate((accepted, [keep]))
    lines: list[AsciiLine] = []
    bad = skipped = 0
    for index in np.flatnonzero(gap_stops > gap_starts):
        gap = raw[gap_starts[index] : gap_stops[index]]
        skipped += len(gap)
        for match in _ASCII_LINE.finditer(gap):
            body = match[1].decode("ascii")
            if ascii_checksum(body) == int(match[2], 16):
                lines.append(AsciiLine(int(index), body))
                skipped -= len(match[0])
            else:
                bad += 1
    return lines, bad, skipped


def _outside(positions: NDArray[np.intp], accepted: NDArray[np.intp]) -> int:
    """How many ``positions`` lie inside no accepted packet."""
    if not accepted.size:
        return int(positions.size)
    before = np.maximum(np.searchsorted(accepted, positions, side="right") - 1, 0)
    start = accepted[before]
    inside = (start <= positions) & (positions < start + PACKET_SIZE)
    return int(positions.size - np.count_nonzero(inside))


def _keep_from(raw: bytes, starts: NDArray[np.intp], tail: int) -> int:
    """First byte at or after ``tail`` that may begin an incomplete packet or ASCII line."""
    n = len(raw)
    keep = n
    late = starts[(starts >= tail) & (starts + PACKET_SIZE > n)]
    if late.size:
        keep = int(late[0])
    for start in range(max(tail, n - len(HEADER) + 1), min(keep, n)):
        if HEADER.startswith(raw[start:]):
            keep = start
            break
    dollar = raw.rfind(b"$", max(tail, n - MAX_ASCII_LINE))
    if 0 <= dollar < keep and _ASCII_TAIL.match(raw, dollar):
        keep = dollar
    return keep
