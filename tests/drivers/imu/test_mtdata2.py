"""Xbus framing and the MTData2 parser against hand-built golden frames and noisy streams."""

import numpy as np
import pytest
from numpy.typing import NDArray

from turncal.drivers.imu.mtdata2 import (
    COUNTER_MODULUS,
    TIME_MODULUS,
    FrameParser,
    Message,
    Samples,
    checksum,
    encode_mtdata2,
    message,
    output_configuration,
    unwrap,
)

# MTData2: counter 0x0102, SampleTimeFine 100000 (10 s), 25.0 degC,
# acceleration (1, -2, 9.8125) m/s^2, rate of turn (0.5, 0, -0.25) rad/s.
# Byte sums from BID: header FF+36+31 = 0x166; counter item 0x35; SampleTimeFine
# item 0x19B; temperature item 0x125; acceleration item 0x249; rate item 0x229;
# total 0x8CD, so CS = 0x100 - 0xCD = 0x33.
GOLDEN = bytes.fromhex(
    "fa ff 36 31"
    " 10 20 02 01 02"
    " 10 60 04 00 01 86 a0"
    " 08 10 04 41 c8 00 00"
    " 40 20 0c 3f 80 00 00 c0 00 00 00 41 1d 00 00"
    " 80 20 0c 3f 00 00 00 00 00 00 00 be 80 00 00"
    " 33"
)
FRAME_SIZE = len(GOLDEN)


def stream_values(n: int, seed: int = 7) -> dict[str, NDArray[np.float64]]:
    rng = np.random.default_rng(seed)
    return {
        "counter": (np.arange(n, dtype=np.float64) + 65000) % COUNTER_MODULUS,
        "sample_time_fine": (np.arange(n, dtype=np.float64) * 100 - 20_000) % TIME_MODULUS,
        "temperature": rng.normal(25.0, 2.0, n).astype(np.float32).astype(np.float64),
        "acceleration": rng.normal(0.0, 9.8, (n, 3)).astype(np.float32).astype(np.float64),
        "rate_of_turn": rng.normal(0.0, 1.0, (n, 3)).astype(np.float32).astype(np.float64),
    }


def encode(values: dict[str, NDArray[np.float64]]) -> bytes:
    return encode_mtdata2(
        values["counter"].astype(np.uint16),
        values["sample_time_fine"].astype(np.uint32),
        values["temperature"],
        values["acceleration"],
        values["rate_of_turn"],
    )


def assert_samples(samples: Samples, values: dict[str, NDArray[np.float64]]) -> None:
    for name, expected in values.items():
        np.testing.assert_array_equal(getattr(samples, name), expected, err_msg=name)


def test_checksum_and_golden_messages() -> None:
    assert checksum(b"\xff\x30") == 0xD1  # FF+30 = 0x12F -> 0x100 - 0x2F
    assert message(0x30) == bytes.fromhex("fa ff 30 00 d1")  # GoToConfig
    # DeviceID 0388A1F2: FF+01+04+03+88+A1+F2 = 0x322 -> CS = 0x100 - 0x22 = 0xDE
    assert message(0x01, bytes.fromhex("0388a1f2")) == bytes.fromhex("fa ff 01 04 03 88 a1 f2 de")
    assert output_configuration([(0x1020, 0xFFFF), (0x4020, 100)]) == bytes.fromhex(
        "10 20 ff ff 40 20 00 64"
    )
    assert encode_mtdata2([0x0102], [100_000], [25.0], [[1, -2, 9.8125]], [[0.5, 0, -0.25]]) == (
        GOLDEN
    )
    parsed = FrameParser().feed(GOLDEN, 12.5)
    assert (parsed.rejected, parsed.skipped, parsed.messages) == (0, 0, [])
    samples = parsed.samples
    assert len(samples) == 1
    assert (samples.counter[0], samples.sample_time_fine[0]) == (0x0102, 100_000)
    assert samples.counter.dtype == np.uint16 and samples.sample_time_fine.dtype == np.uint32
    np.testing.assert_array_equal(samples.temperature, [25.0])
    np.testing.assert_array_equal(samples.acceleration, [[1.0, -2.0, 9.8125]])
    np.testing.assert_array_equal(samples.rate_of_turn, [[0.5, 0.0, -0.25]])
    np.testing.assert_array_equal(samples.host_time, [12.5])


def test_extended_length() -> None:
    assert len(message(0x36, bytes(254))) == 4 + 254 + 1
    # FF+36+FF+01+2C = 0x261 -> CS = 0x9F; the 300 zero bytes add nothing
    assert message(0x36, bytes(300)) == bytes.fromhex("fa ff 36 ff 01 2c") + bytes(300) + b"\x9f"
    with pytest.raises(ValueError, match="exceed"):
        message(0x36, bytes(9000))
    # the golden items plus an unknown 250-byte item: 302 data bytes, extended length
    data = GOLDEN[4:-1] + bytes.fromhex("77 77 fa") + b"\xfa\xff" * 125
    parsed = FrameParser().feed(b"\x00" + message(0x36, data) + GOLDEN, 1.0)
    assert (len(parsed.samples), parsed.rejected, parsed.skipped) == (2, 0, 1)
    np.testing.assert_array_equal(parsed.samples.counter, [0x0102, 0x0102])
    np.testing.assert_array_equal(parsed.samples.acceleration[0], [1.0, -2.0, 9.8125])


def test_stream_in_random_chunks_equals_the_values() -> None:
    values = stream_values(1000)
    stream = encode(values)
    rng = np.random.default_rng(3)
    parser, parts, position, frame_times = FrameParser(), [], 0, np.empty(1000)
    while position < len(stream):
        size = int(rng.integers(1, 300))
        host_time = position / 1000.0
        parsed = parser.feed(stream[position : position + size], host_time)
        assert (parsed.rejected, parsed.skipped) == (0, 0)
        parts.append(parsed.samples)
        # the chunk that holds a frame's last byte completes it
        ends = np.arange(1, 1001) * FRAME_SIZE
        frame_times[(ends > position) & (ends <= position + size)] = host_time
        position += size
    samples = Samples.concatenate(parts)
    assert_samples(samples, values)
    np.testing.assert_array_equal(samples.host_time, frame_times)


def test_garbage_between_frames_is_skipped_and_counted() -> None:
    values = stream_values(4)
    frames = [encode({k: v[i : i + 1] for k, v in values.items()}) for i in range(4)]
    garbage = [b"\x00\x11", b"\xfa\x00\xfa", b"\xff\xff\xfa"]  # no FA FF pair
    parser = FrameParser()
    first = parser.feed(frames[0] + garbage[0] + frames[1] + garbage[1], 1.0)
    second = parser.feed(frames[2] + garbage[2], 2.0)  # ends on a lone preamble: kept
    third = parser.feed(frames[3], 3.0)
    assert [len(p.samples) for p in (first, second, third)] == [2, 1, 1]
    assert first.skipped + second.skipped + third.skipped == sum(map(len, garbage))
    assert first.rejected + second.rejected + third.rejected == 0
    assert_samples(Samples.concatenate([first.samples, second.samples, third.samples]), values)


@pytest.mark.parametrize("offset", [3, 6, 14, 30, FRAME_SIZE - 1])
def test_a_flipped_byte_rejects_that_frame_only(offset: int) -> None:
    values = stream_values(10)
    stream = bytearray(encode(values))
    stream[5 * FRAME_SIZE + offset] ^= 0x40
    parsed = FrameParser().feed(bytes(stream), 1.0)
    assert (parsed.rejected, parsed.skipped) == (1, FRAME_SIZE)
    kept = np.arange(10) != 5
    assert_samples(parsed.samples, {k: v[kept] for k, v in values.items()})


def test_partial_frame_across_feeds() -> None:
    parser = FrameParser()
    for i, byte in enumerate(GOLDEN[:-1]):
        parsed = parser.feed(bytes((byte,)), float(i))
        assert (len(parsed.samples), parsed.skipped, parsed.rejected) == (0, 0, 0)
    parsed = parser.feed(GOLDEN[-1:] + GOLDEN[:2], 99.0)
    np.testing.assert_array_equal(parsed.samples.host_time, [99.0])
    parsed = parser.feed(GOLDEN[2:], 100.0)
    np.testing.assert_array_equal(parsed.samples.host_time, [100.0])


def test_other_messages_are_returned_in_order() -> None:
    stream = message(0x31) + GOLDEN + message(0x42, b"\x21") + GOLDEN + message(0x11)
    parsed = FrameParser().feed(stream, 1.0)
    assert parsed.messages == [Message(0x31, b""), Message(0x42, b"\x21"), Message(0x11, b"")]
    assert len(parsed.samples) == 2


def test_layout_changes_and_malformed_frames() -> None:
    without_temperature = message(0x36, GOLDEN[4:16] + GOLDEN[23:-1])
    no_counter = message(0x36, GOLDEN[9:-1])  # checksum fine, but PacketCounter missing
    truncated = message(0x36, GOLDEN[4:-3])  # the last item overruns the data
    stream = GOLDEN + without_temperature + no_counter + truncated + GOLDEN
    parsed = FrameParser().feed(stream, 1.0)
    assert parsed.rejected == 2
    assert parsed.skipped == len(no_counter) + len(truncated)
    np.testing.assert_array_equal(parsed.samples.temperature, [25.0, np.nan, 25.0])
    np.testing.assert_array_equal(parsed.samples.rate_of_turn[1], [0.5, 0.0, -0.25])


def test_counter_and_sample_time_wrap() -> None:
    values = stream_values(1000)  # counter passes 65535 -> 0, SampleTimeFine 2^32 - 1 -> 0
    parsed = FrameParser().feed(encode(values), 1.0)
    assert_samples(parsed.samples, values)
    counter = unwrap(parsed.samples.counter[:600], COUNTER_MODULUS)
    counter = np.concatenate(
        [counter, unwrap(parsed.samples.counter[600:], COUNTER_MODULUS, int(counter[-1]))]
    )
    np.testing.assert_array_equal(counter, np.arange(1000) + 65000)
    ticks = unwrap(parsed.samples.sample_time_fine, TIME_MODULUS)
    np.testing.assert_array_equal(ticks, np.arange(1000) * 100 + TIME_MODULUS - 20_000)
    # a gap across the wrap keeps its size; an empty input stays empty
    np.testing.assert_array_equal(unwrap([65534, 2], COUNTER_MODULUS, 65533), [65534, 65538])
    assert unwrap([], COUNTER_MODULUS, 5).shape == (0,)
