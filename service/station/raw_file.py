"""A run's raw samples, streamed to an append-only file as they arrive, a checksum per block.

Every IMU block a run receives is appended as one record:

    magic b"TCRB" | slot u16 | version u16 | payload length u32 | CRC-32 of payload u32
    payload: zlib of n u32, then counter int64[n], sample_time_s f64[n], host_time_s
    f64[n], specific_force f64[n, 3], angular_rate f64[n, 3], temperature_c f64[n]

(little-endian; SI units, times in s on the IMU's sample clock and the host's monotonic
clock). The file is flushed and fsynced at every committed window, so what a window
was reduced from is on disk before the window is, and the memory a run holds stays
bounded. A record cut short or failing its CRC (power lost mid-write) ends the readable
file: ``read_raw`` stops there and says where, and ``RawWriter`` cuts it off before it
appends again, so a resumed run continues the same file and loses nothing committed.
"""

from __future__ import annotations

import hashlib
import os
import struct
import zlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import BinaryIO

import numpy as np
from numpy.typing import NDArray

from turncal.drivers.imu import SampleBlock

MAGIC = b"TCRB"
VERSION = 1
HEADER = struct.Struct("<4sHHII")
FIELDS = (
    ("counter", "<i8", 1),
    ("sample_time_s", "<f8", 1),
    ("host_time_s", "<f8", 1),
    ("specific_force", "<f8", 3),
    ("angular_rate", "<f8", 3),
    ("temperature_c", "<f8", 1),
)


class RawFileError(ValueError):
    """A raw sample file that cannot be read at all (not one of ours)."""


def encode_block(slot: int, block: SampleBlock) -> bytes:
    """One record: header and compressed payload."""
    parts = [struct.pack("<I", len(block))]
    for name, dtype, _ in FIELDS:
        parts.append(np.ascontiguousarray(getattr(block, name), dtype=dtype).tobytes())
    payload = zlib.compress(b"".join(parts), 1)
    return HEADER.pack(MAGIC, slot, VERSION, len(payload), zlib.crc32(payload)) + payload


def _decode(payload: bytes) -> dict[str, NDArray[np.float64] | NDArray[np.int64]]:
    data = zlib.decompress(payload)
    (n,) = struct.unpack_from("<I", data)
    offset, arrays = 4, {}
    for name, dtype, width in FIELDS:
        count = n * width
        values = np.frombuffer(data, dtype=dtype, count=count, offset=offset)
        arrays[name] = values.reshape(n, width) if width > 1 else values
        offset += count * 8
    return arrays


@dataclass
class RawContents:
    """Every slot's samples, concatenated in arrival order; ``good_bytes`` is where the
    readable records end and ``torn`` whether anything followed them."""

    slots: dict[int, dict[str, NDArray[np.float64] | NDArray[np.int64]]] = field(
        default_factory=dict
    )
    records: int = 0
    good_bytes: int = 0
    torn: bool = False


def _records(stream: BinaryIO) -> tuple[list[tuple[int, bytes]], int, bool]:
    """(slot, payload) of every intact record, the end of the last one, and whether a
    torn or corrupt record followed it."""
    records: list[tuple[int, bytes]] = []
    good = 0
    while True:
        header = stream.read(HEADER.size)
        if not header:
            return records, good, False
        if len(header) < HEADER.size:
            return records, good, True
        magic, slot, version, length, crc = HEADER.unpack(header)
        if magic != MAGIC or version != VERSION:
            if good == 0 and not records:
                raise RawFileError(f"not a turncal raw sample file (magic {magic!r})")
            return records, good, True
        payload = stream.read(length)
        if len(payload) < length or zlib.crc32(payload) != crc:
            return records, good, True
        records.append((slot, payload))
        good += HEADER.size + length


def read_raw(path: Path) -> RawContents:
    """The intact records of a raw sample file, per slot (a torn tail is reported, not
    raised)."""
    with path.open("rb") as stream:
        records, good, torn = _records(stream)
    pieces: dict[int, list[dict[str, NDArray[np.float64] | NDArray[np.int64]]]] = {}
    for slot, payload in records:
        pieces.setdefault(slot, []).append(_decode(payload))
    slots = {
        slot: {name: np.concatenate([block[name] for block in blocks]) for name, _, _ in FIELDS}
        for slot, blocks in pieces.items()
    }
    return RawContents(slots, len(records), good, torn)


HASH_CHUNK_BYTES = 1 << 16
"""Read size of ``sha256_of``: below glibc's 128 KiB mmap threshold, so that reading a
large file does not raise the threshold and leave later buffers in the heap."""


def sha256_of(path: Path) -> str:
    digest = hashlib.sha256()
    with path.open("rb") as stream:
        for chunk in iter(lambda: stream.read(HASH_CHUNK_BYTES), b""):
            digest.update(chunk)
    return digest.hexdigest()


class RawWriter:
    """Appends a run's blocks to its raw file; a torn tail left by a crash is cut first."""

    def __init__(self, path: Path) -> None:
        path.parent.mkdir(parents=True, exist_ok=True)
        self.path = path
        self.cut_bytes = 0
        if path.exists():
            with path.open("rb") as stream:
                _, good, torn = _records(stream)
            if torn:
                self.cut_bytes = path.stat().st_size - good
                os.truncate(path, good)
        self._file = path.open("ab")

    def append(self, slot: int, block: SampleBlock) -> None:
        """Write one block (buffered; ``sync`` makes it durable)."""
        if len(block):
            self._file.write(encode_block(slot, block))

    def sync(self) -> None:
        """Flush and fsync what was appended (at each committed window)."""
        self._file.flush()
        os.fsync(self._file.fileno())

    def close(self) -> str:
        """Sync and close; the whole file's SHA-256, for the run record."""
        if not self._file.closed:
            self.sync()
            self._file.close()
        return sha256_of(self.path)
