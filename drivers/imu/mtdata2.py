"""Xsens Xbus framing and MTData2 parsing: pure functions over bytes and numpy arrays.

A message is ``FA FF MID LEN DATA CS``; when DATA is 255 bytes or more, LEN is
``FF`` followed by a u16 big-endian length. CS makes the sum of every byte from
BID to CS zero mod 256. MTData2 data is a series of ``XDI (u16) | size (u8) |
value``, all big-endian.

``FrameParser`` is fed the received chunks. Consecutive MTData2 frames of one
layout (a stream) are checked and decoded as a batch through a 2-D numpy view;
the per-message Python path only runs where the layout changes, at other
messages (acks, errors) and to resynchronise after garbage or a bad frame.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from enum import IntEnum
from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

PREAMBLE = 0xFA
BID = 0xFF
SYNC = bytes((PREAMBLE, BID))
EXTENDED_LENGTH = 0xFF
MAX_DATA_LENGTH = 8185  # XS_MAXDATALEN of the Xsens SDK
TICKS_PER_SECOND = 10_000  # SampleTimeFine
COUNTER_MODULUS = 1 << 16  # PacketCounter is a u16
TIME_MODULUS = 1 << 32  # SampleTimeFine is a u32


class Mid(IntEnum):
    """Message identifiers used here; an acknowledgement is the request MID + 1."""

    REQ_DID = 0x00
    DEVICE_ID = 0x01
    GO_TO_MEASUREMENT = 0x10
    GO_TO_CONFIG = 0x30
    MT_DATA2 = 0x36
    ERROR = 0x42
    SET_OUTPUT_CONFIGURATION = 0xC0


class Xdi(IntEnum):
    """MTData2 data identifiers decoded by the parser."""

    TEMPERATURE = 0x0810
    PACKET_COUNTER = 0x1020
    SAMPLE_TIME_FINE = 0x1060
    ACCELERATION = 0x4020
    RATE_OF_TURN = 0x8020


# XDI -> (field name, big-endian element format, element count)
_FIELDS: dict[int, tuple[str, str, int]] = {
    Xdi.PACKET_COUNTER: ("counter", ">u2", 1),
    Xdi.SAMPLE_TIME_FINE: ("sample_time_fine", ">u4", 1),
    Xdi.TEMPERATURE: ("temperature", ">f4", 1),
    Xdi.ACCELERATION: ("acceleration", ">f4", 3),
    Xdi.RATE_OF_TURN: ("rate_of_turn", ">f4", 3),
}
_REQUIRED = frozenset({"counter", "sample_time_fine"})


class Message(NamedTuple):
    """A non-MTData2 message: its MID and data bytes."""

    mid: int
    data: bytes


def checksum(body: bytes) -> int:
    """The checksum byte for ``body`` = BID..last data byte."""
    return -sum(body) & 0xFF


def message(mid: int, data: bytes = b"") -> bytes:
    """One complete Xbus message, with the extended length form when needed."""
    if len(data) > MAX_DATA_LENGTH:
        raise ValueError(f"{len(data)} data bytes exceed the Xbus maximum {MAX_DATA_LENGTH}")
    if len(data) < EXTENDED_LENGTH:
        length = bytes((len(data),))
    else:
        length = bytes((EXTENDED_LENGTH,)) + len(data).to_bytes(2, "big")
    body = bytes((BID, mid)) + length + data
    return bytes((PREAMBLE,)) + body + bytes((checksum(body),))


def output_configuration(outputs: Sequence[tuple[int, int]]) -> bytes:
    """SetOutputConfiguration data from (XDI, frequency Hz; 0xFFFF = every frame) pairs."""
    return b"".join(xdi.to_bytes(2, "big") + hz.to_bytes(2, "big") for xdi, hz in outputs)


def encode_mtdata2(
    counter: ArrayLike,
    sample_time_fine: ArrayLike,
    temperature: ArrayLike,
    acceleration: ArrayLike,
    rate_of_turn: ArrayLike,
) -> bytes:
    """Concatenated MTData2 messages, one per sample, carrying the five decoded XDIs.

    Inputs have n rows: raw u16 counter, u32 10 kHz ticks, degC, (n,3) m/s^2, (n,3) rad/s.
    """
    values = (counter, sample_time_fine, temperature, acceleration, rate_of_turn)
    n = len(np.asarray(counter))
    items = [(xdi, *_FIELDS[xdi], value) for xdi, value in zip(_FIELDS, values, strict=True)]
    length = sum(3 + np.dtype(fmt).itemsize * count for _, _, fmt, count, _ in items)
    frames = np.empty((n, 4 + length + 1), dtype=np.uint8)
    frames[:, :4] = (PREAMBLE, BID, Mid.MT_DATA2, length)
    offset = 4
    for xdi, _, fmt, count, value in items:
        size = np.dtype(fmt).itemsize * count
        frames[:, offset : offset + 3] = (xdi >> 8, xdi & 0xFF, size)
        wire = np.ascontiguousarray(np.asarray(value).astype(fmt).reshape(n, count))
        frames[:, offset + 3 : offset + 3 + size] = wire.view(np.uint8).reshape(n, size)
        offset += 3 + size
    frames[:, -1] = -frames[:, 1:-1].sum(axis=1, dtype=np.int64) & 0xFF
    return frames.tobytes()


def unwrap(raw: ArrayLike, modulus: int, previous: int | None = None) -> NDArray[np.int64]:
    """A wrapping counter as a monotonic int64; ``previous`` is the last unwrapped value."""
    values = np.asarray(raw, dtype=np.int64)
    if values.size == 0:
        return values
    base = int(values[0]) if previous is None else previous
    steps = np.diff(values, prepend=base % modulus) % modulus
    return base + np.cumsum(steps)


@dataclass(frozen=True)
class Samples:
    """Decoded MTData2 samples; absent float outputs are NaN.

    counter u16 raw, sample_time_fine u32 raw (10 kHz ticks), temperature degC,
    acceleration (n,3) m/s^2, rate_of_turn (n,3) rad/s, host_time (n,) s = arrival
    time of the chunk that completed each frame.
    """

    counter: NDArray[np.uint16]
    sample_time_fine: NDArray[np.uint32]
    temperature: NDArray[np.float64]
    acceleration: NDArray[np.float64]
    rate_of_turn: NDArray[np.float64]
    host_time: NDArray[np.float64]

    def __len__(self) -> int:
        return int(self.counter.shape[0])

    @staticmethod
    def concatenate(parts: Sequence[Samples]) -> Samples:
        """All parts in order as one Samples (no copy for a single part)."""
        if len(parts) == 1:
            return parts[0]
        if not parts:
            vector, triad = np.empty(0), np.empty((0, 3))
            return Samples(
                np.empty(0, np.uint16), np.empty(0, np.uint32), vector, triad, triad, vector
            )
        return Samples(
            np.concatenate([p.counter for p in parts]),
            np.concatenate([p.sample_time_fine for p in parts]),
            np.concatenate([p.temperature for p in parts]),
            np.concatenate([p.acceleration for p in parts]),
            np.concatenate([p.rate_of_turn for p in parts]),
            np.concatenate([p.host_time for p in parts]),
        )


@dataclass(frozen=True)
class Parsed:
    """What one feed produced: samples, other messages in order, and error counts.

    ``rejected`` counts frames dropped for a bad checksum or a malformed length or
    MTData2 layout; ``skipped`` counts discarded bytes (garbage and rejected frames).
    """

    samples: Samples
    messages: list[Message]
    rejected: int
    skipped: int


@dataclass(frozen=True)
class _Layout:
    """The byte layout shared by the frames of one MTData2 stream."""

    size: int  # whole frame, bytes
    head: bytes  # FA FF 36 LEN [LENH LENL]
    columns: NDArray[np.intp]  # offsets of the bytes every frame repeats (header, XDIs, sizes)
    values: NDArray[np.uint8]
    records: np.dtype[np.void]  # one frame; named fields at their offsets

    def count(self, view: NDArray[np.uint8], pos: int) -> int:
        """How many consecutive valid frames of this layout start at ``pos``."""
        m = (view.shape[0] - pos) // self.size
        if m == 0:
            return 0
        rows = view[pos : pos + m * self.size].reshape(m, self.size)
        # BID..CS sums to 0 mod 256, so a whole frame sums to the preamble
        valid = rows.sum(axis=1, dtype=np.uint32) & 0xFF == PREAMBLE
        valid &= (rows[:, self.columns] == self.values).all(axis=1)
        bad = np.flatnonzero(~valid)
        return int(bad[0]) if bad.size else m


def _layout_of(buf: bytes, pos: int, head: int, end: int) -> _Layout | None:
    """The layout of the checksummed MTData2 frame buf[pos:end]; None if malformed."""
    frame = buf[pos:end]
    stop = len(frame) - 1
    columns = list(range(head))
    names: list[str] = []
    formats: list[str | tuple[str, int]] = []
    offsets: list[int] = []
    offset = head
    while offset < stop:
        if stop - offset < 3:
            return None
        xdi, size = int.from_bytes(frame[offset : offset + 2], "big"), frame[offset + 2]
        columns += [offset, offset + 1, offset + 2]
        value = offset + 3
        if value + size > stop:
            return None
        field = _FIELDS.get(xdi)
        if field is not None:
            name, fmt, count = field
            if size != np.dtype(fmt).itemsize * count or name in names:
                return None
            names.append(name)
            formats.append(fmt if count == 1 else (fmt, count))
            offsets.append(value)
        offset = value + size
    if not _REQUIRED.issubset(names):
        return None
    records = np.dtype(
        {"names": names, "formats": formats, "offsets": offsets, "itemsize": len(frame)}
    )
    index = np.array(columns, dtype=np.intp)
    values = np.frombuffer(frame, dtype=np.uint8)[index]
    return _Layout(len(frame), frame[:head], index, values, records)


class FrameParser:
    """Incremental Xbus parser: feed chunks, get samples, messages and error counts.

    Partial messages are kept across feeds; after garbage or a rejected frame it
    resynchronises on the next ``FA FF``.
    """

    def __init__(self) -> None:
        self._pending = b""
        self._chunk_ends: list[tuple[int, float]] = []  # (end offset in pending, host time s)
        self._layout: _Layout | None = None

    def feed(self, data: bytes, host_time_s: float) -> Parsed:
        """Parse ``data`` (arrived at host monotonic time ``host_time_s``) after what is kept."""
        buf = self._pending + data
        self._chunk_ends.append((len(buf), host_time_s))
        view = np.frombuffer(buf, dtype=np.uint8)
        n = len(buf)
        parts: list[Samples] = []
        messages: list[Message] = []
        rejected = skipped = pos = 0
        while pos < n:
            layout = self._layout
            if layout is not None and buf.startswith(layout.head, pos):
                count = layout.count(view, pos)
                if count:
                    parts.append(self._decode(layout, buf, pos, count))
                    pos += count * layout.size
                    continue
            start = buf.find(SYNC, pos)
            if start < 0:  # keep a trailing preamble: its BID may be in the next chunk
                start = n - 1 if buf[n - 1] == PREAMBLE else n
                skipped, pos = skipped + start - pos, start
                break
            if start > pos:
                skipped, pos = skipped + start - pos, start
                continue
            if n - pos < 4:
                break
            head, length = 4, buf[pos + 3]
            if length == EXTENDED_LENGTH:
                if n - pos < 6:
                    break
                head, length = 6, int.from_bytes(buf[pos + 4 : pos + 6], "big")
                if not EXTENDED_LENGTH <= length <= MAX_DATA_LENGTH:
                    rejected, skipped, pos = rejected + 1, skipped + 1, pos + 1
                    continue
            end = pos + head + length + 1
            if end > n:
                break
            if sum(buf[pos + 1 : end]) & 0xFF:  # bad checksum: rescan from the next byte
                rejected, skipped, pos = rejected + 1, skipped + 1, pos + 1
                continue
            mid = buf[pos + 2]
            if mid != Mid.MT_DATA2:
                messages.append(Message(mid, buf[pos + head : end - 1]))
                pos = end
                continue
            new_layout = _layout_of(buf, pos, head, end)
            if new_layout is None:
                rejected, skipped, pos = rejected + 1, skipped + end - pos, end
            else:
                self._layout = new_layout  # the fast path takes this frame next
        self._pending = buf[pos:]
        self._chunk_ends = [(e - pos, t) for e, t in self._chunk_ends if e > pos]
        return Parsed(Samples.concatenate(parts), messages, rejected, skipped)

    def _decode(self, layout: _Layout, buf: bytes, pos: int, count: int) -> Samples:
        records = np.frombuffer(buf, dtype=layout.records, count=count, offset=pos)
        names = layout.records.names or ()

        def floats(name: str, shape: tuple[int, ...]) -> NDArray[np.float64]:
            if name in names:
                return records[name].astype(np.float64)
            return np.full(shape, np.nan)

        ends = pos + layout.size * np.arange(1, count + 1)
        chunk_ends = np.array([e for e, _ in self._chunk_ends])
        chunk_times = np.array([t for _, t in self._chunk_ends])
        return Samples(
            counter=records["counter"].astype(np.uint16),
            sample_time_fine=records["sample_time_fine"].astype(np.uint32),
            temperature=floats("temperature", (count,)),
            acceleration=floats("acceleration", (count, 3)),
            rate_of_turn=floats("rate_of_turn", (count, 3)),
            host_time=chunk_times[np.searchsorted(chunk_ends, ends)],
        )
