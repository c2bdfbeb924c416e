"""The raw sample file: every block back bit for bit, a torn tail cut, never fatal."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from turncal.drivers.imu import SampleBlock
from turncal.service.station.raw_file import (
    HEADER,
    RawFileError,
    RawWriter,
    encode_block,
    read_raw,
    sha256_of,
)


def block(rng: np.random.Generator, start: int, n: int) -> SampleBlock:
    counter = np.arange(start, start + n, dtype=np.int64)
    return SampleBlock(
        counter=counter,
        sample_time_s=counter / 400.0,
        host_time_s=counter / 400.0 + 1e3 + rng.uniform(0, 1e-3, n),
        specific_force=rng.standard_normal((n, 3)),
        angular_rate=rng.standard_normal((n, 3)),
        temperature_c=25.0 + rng.standard_normal(n),
    )


def write(path: Path, blocks: list[tuple[int, SampleBlock]]) -> str:
    writer = RawWriter(path)
    for slot, each in blocks:
        writer.append(slot, each)
    return writer.close()


def test_every_block_comes_back_per_slot_bit_for_bit(tmp_path: Path) -> None:
    rng = np.random.default_rng(1)
    blocks = [(slot, block(rng, 100 * k, 100)) for k in range(5) for slot in (1, 2)]
    path = tmp_path / "run-1.raw"
    digest = write(path, blocks)
    assert digest == sha256_of(path)
    contents = read_raw(path)
    assert (contents.records, contents.torn) == (10, False)
    for slot in (1, 2):
        mine = [b for s, b in blocks if s == slot]
        for name in ("counter", "sample_time_s", "host_time_s", "angular_rate"):
            expected = np.concatenate([getattr(b, name) for b in mine])
            np.testing.assert_array_equal(contents.slots[slot][name], expected)


def test_a_torn_tail_is_reported_then_cut_and_the_run_appends_after_it(tmp_path: Path) -> None:
    rng = np.random.default_rng(2)
    path = tmp_path / "run-1.raw"
    write(path, [(1, block(rng, 0, 50)), (1, block(rng, 50, 50))])
    intact = path.stat().st_size
    torn = encode_block(1, block(rng, 100, 50))
    with path.open("ab") as stream:  # power lost mid-write
        stream.write(torn[: HEADER.size + 7])
    contents = read_raw(path)
    assert contents.torn and contents.good_bytes == intact and contents.records == 2

    writer = RawWriter(path)  # the resumed run
    assert writer.cut_bytes == HEADER.size + 7
    writer.append(1, block(rng, 100, 50))
    writer.close()
    again = read_raw(path)
    assert not again.torn and again.records == 3
    assert np.all(np.diff(again.slots[1]["counter"]) == 1)


def test_a_corrupt_block_ends_the_readable_file(tmp_path: Path) -> None:
    rng = np.random.default_rng(3)
    path = tmp_path / "run-1.raw"
    write(path, [(1, block(rng, 0, 50)), (1, block(rng, 50, 50)), (1, block(rng, 100, 50))])
    data = bytearray(path.read_bytes())
    first = HEADER.size + HEADER.unpack_from(data)[3]
    data[first + HEADER.size + 3] ^= 0xFF  # a flipped byte in the second payload
    path.write_bytes(bytes(data))
    contents = read_raw(path)
    assert contents.torn and contents.records == 1 and contents.good_bytes == first


def test_a_file_that_is_not_raw_samples_is_refused(tmp_path: Path) -> None:
    path = tmp_path / "other.raw"
    path.write_bytes(b"PK\x03\x04" + bytes(64))
    with pytest.raises(RawFileError, match="not a turncal raw sample file"):
        read_raw(path)
