"""VectorNav framing: CRC, a golden packet, ASCII checksums and the stream parser."""

import binascii

import numpy as np
import pytest

from turncal.drivers.imu.vnbinary import (
    AsciiLine,
    Parsed,
    VnParser,
    ascii_command,
    crc16_ccitt,
    encode_packets,
    packet,
)

# TimeStartup 1e9 ns, Temp 25.0 degC, Accel (0.5, -1.0, 9.75), AngularRate (0.0, 0.25, -0.125).
# CRC 0x9824 = binascii.crc_hqx(GOLDEN[1:42], 0) (the standard library's CRC-CCITT/XMODEM).
GOLDEN = bytes.fromhex(
    "fa 05 01 00 10 06"  # sync, groups Common+IMU, masks 0x0001 and 0x0610 (LE)
    "00 ca 9a 3b 00 00 00 00"  # TimeStartup u64 LE = 1_000_000_000 ns
    "00 00 c8 41"  # Temp f32 = 25.0
    "00 00 00 3f 00 00 80 bf 00 00 1c 41"  # Accel f32 x 3
    "00 00 00 00 00 00 80 3e 00 00 00 be"  # AngularRate f32 x 3
    "98 24"  # CRC, big-endian
)
GOLDEN_PAYLOAD = GOLDEN[6:42]


def reference_crc(data: bytes) -> int:
    """Bitwise CRC16-CCITT: poly 0x1021, init 0, no reflection."""
    crc = 0
    for byte in data:
        crc ^= byte << 8
        for _ in range(8):
            crc = (crc << 1) ^ 0x1021 if crc & 0x8000 else crc << 1
            crc &= 0xFFFF
    return crc


def random_packets(n: int, seed: int = 0) -> tuple[bytes, np.ndarray, np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    times = (np.arange(n, dtype=np.uint64) + 1000) * 1_250_000
    accel = rng.normal(0.0, 10.0, (n, 3)).astype(np.float32)
    rate = rng.normal(0.0, 1.0, (n, 3)).astype(np.float32)
    return encode_packets(times, np.full(n, 30.5), accel, rate), times, accel, rate


def test_crc_check_value_and_reference() -> None:
    assert crc16_ccitt(b"123456789") == 0x31C3 == reference_crc(b"123456789")
    data = np.random.default_rng(1).integers(0, 256, 500, dtype=np.uint8).tobytes()
    assert crc16_ccitt(data) == reference_crc(data) == binascii.crc_hqx(data, 0)


def test_golden_packet_build_encode_and_parse() -> None:
    assert reference_crc(GOLDEN[1:42]) == 0x9824
    assert reference_crc(GOLDEN[1:]) == 0 == crc16_ccitt(GOLDEN[1:])
    assert packet(0x05, [0x0001, 0x0610], GOLDEN_PAYLOAD) == GOLDEN
    encoded = encode_packets([1_000_000_000], [25.0], [[0.5, -1.0, 9.75]], [[0.0, 0.25, -0.125]])
    assert encoded == GOLDEN
    parsed = VnParser().feed(GOLDEN, 7.5)
    assert parsed.time_startup_ns.tolist() == [1_000_000_000]
    assert parsed.time_startup_ns.dtype == np.uint64
    assert parsed.temperature_c.tolist() == [25.0]
    assert parsed.accel.tolist() == [[0.5, -1.0, 9.75]]
    assert parsed.angular_rate.tolist() == [[0.0, 0.25, -0.125]]
    assert parsed.host_time_s.tolist() == [7.5]
    assert (parsed.rejected, parsed.skipped_bytes, parsed.lines) == (0, 0, [])


def test_ascii_command_checksum() -> None:
    # 'V'^'N'^'R'^'R'^'G'^','^'0'^'3' = 0x70
    assert ascii_command("VNRRG,03") == b"$VNRRG,03*70\r\n"
    assert ascii_command("$VNWRG,75,1,4,05,0001,0610") == b"$VNWRG,75,1,4,05,0001,0610*5E\r\n"
    with pytest.raises(ValueError, match="not a VectorNav"):
        ascii_command("VNRRG,03*70")


def test_stream_of_1000_packets_in_random_chunks() -> None:
    stream, times, accel, rate = random_packets(1000)
    rng = np.random.default_rng(2)
    parser = VnParser()
    results: list[Parsed] = []
    chunk_of_byte = np.empty(len(stream))
    position, chunk_index = 0, 0
    while position < len(stream):
        size = int(rng.integers(1, 200))
        chunk_of_byte[position : position + size] = chunk_index
        results.append(parser.feed(stream[position : position + size], float(chunk_index)))
        position += size
        chunk_index += 1
    assert np.array_equal(np.concatenate([r.time_startup_ns for r in results]), times)
    assert np.array_equal(np.concatenate([r.accel for r in results]), accel)
    assert np.array_equal(np.concatenate([r.angular_rate for r in results]), rate)
    host = np.concatenate([r.host_time_s for r in results])
    assert np.array_equal(host, chunk_of_byte[np.arange(1, 1001) * 44 - 1])
    assert sum(r.rejected for r in results) == 0
    assert sum(r.skipped_bytes for r in results) == 0


def test_whole_stream_at_once_and_several_chunks_per_parse() -> None:
    stream, times, _, _ = random_packets(1000, seed=3)
    parsed = VnParser().feed_chunks([(stream[:1000], 1.0), (stream[1000:], 2.0)])
    assert np.array_equal(parsed.time_startup_ns, times)
    assert parsed.host_time_s[21] == 1.0 and parsed.host_time_s[22] == 2.0  # 22 ends at 1011


def test_garbage_and_corrupted_packet_are_counted_and_skipped() -> None:
    stream, times, _, _ = random_packets(4)
    corrupted = bytearray(stream[44:88])
    corrupted[20] ^= 0x01
    garbage = b"\x00\xfa\xfa\x05\x01\x00\x10hello\xfa\x05"
    parsed = VnParser().feed(garbage + stream[:44] + bytes(corrupted) + stream[88:], 0.0)
    assert parsed.time_startup_ns.tolist() == [times[0], times[2], times[3]]
    assert parsed.rejected == 1
    assert parsed.skipped_bytes == len(garbage) + 44


def test_truncated_packet_then_resync() -> None:
    stream, times, _, _ = random_packets(3)
    parsed = VnParser().feed(stream[:30] + stream[44:], 0.0)
    assert parsed.time_startup_ns.tolist() == [times[1], times[2]]
    assert (parsed.rejected, parsed.skipped_bytes) == (1, 30)


def test_sync_and_header_inside_payload_is_not_a_packet() -> None:
    # TimeStartup bytes FA 05 01 00 10 06 00 00: the whole header again inside the payload.
    tricky = int.from_bytes(bytes.fromhex("fa05010010060000"), "little")
    stream = encode_packets([tricky, tricky + 1], [0.0, 0.0], np.zeros((2, 3)), np.zeros((2, 3)))
    assert stream[6:12] == stream[:6]
    parser = VnParser()
    first = parser.feed(stream[:50], 0.0)
    second = parser.feed(stream[50:], 1.0)
    assert first.time_startup_ns.tolist() == [tricky]
    assert second.time_startup_ns.tolist() == [tricky + 1]
    assert first.rejected + second.rejected + first.skipped_bytes + second.skipped_bytes == 0


def test_interleaved_ascii_reply_even_split_across_feeds() -> None:
    stream, times, _, _ = random_packets(4)
    reply = b"$VNWRG,75,1,4,05,0001,0610*5E\r\n"
    bad = b"$VNRRG,03,123*00\r\n"
    data = stream[:88] + reply + stream[88:132] + bad + stream[132:]
    parser = VnParser()
    first = parser.feed(data[:100], 0.0)
    second = parser.feed(data[100:], 1.0)
    assert first.lines == []
    assert first.skipped_bytes == 0
    assert second.lines == [AsciiLine(0, "VNWRG,75,1,4,05,0001,0610")]
    assert np.array_equal(np.concatenate([first.time_startup_ns, second.time_startup_ns]), times)
    assert (second.rejected, second.skipped_bytes) == (1, len(bad))


def test_partial_packet_waits_for_the_rest() -> None:
    parser = VnParser()
    for piece in (GOLDEN[:1], GOLDEN[1:3], GOLDEN[3:20]):
        parsed = parser.feed(piece, 1.0)
        assert (len(parsed), parsed.rejected, parsed.skipped_bytes) == (0, 0, 0)
    parsed = parser.feed(GOLDEN[20:] + GOLDEN[:10], 2.0)
    assert parsed.time_startup_ns.tolist() == [1_000_000_000]
    assert parsed.host_time_s.tolist() == [2.0]
    parsed = parser.feed(GOLDEN[10:], 3.0)
    assert parsed.host_time_s.tolist() == [3.0]
    assert (parsed.rejected, parsed.skipped_bytes) == (0, 0)
