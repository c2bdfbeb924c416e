"""The Xsens and VectorNav servers, spoken to with raw streams and parsed independently here."""

from __future__ import annotations

import asyncio
import re
import struct
from collections.abc import Awaitable, Callable
from functools import reduce
from operator import xor

import numpy as np

from turncal.drivers.sim.bench import SimBench
from turncal.drivers.sim.faults import Faults
from turncal.drivers.sim.imu_model import ImuTruth, Site
from turncal.drivers.sim.servers import ServerUrls, SimServers
from turncal.drivers.sim.vectornav_server import crc16
from turncal.drivers.sim.xsens_server import XsensSession, message

SITE = Site(latitude_deg=44.82, gravity_m_s2=9.80605)
SPEED = 100.0
XSENS_SERIAL, VN_SERIAL = "0388A1F2", "0388A1F3"
TIMEOUT_S = 2.0
XDIS = [0x1020, 0x1060, 0x0810, 0x4020, 0x8020]
VN_HEADER = bytes.fromhex("FA 05 01 00 10 06")
VN_PACKET_BYTES = 44

Streams = tuple[asyncio.StreamReader, asyncio.StreamWriter]
Body = Callable[[SimServers, ServerUrls], Awaitable[None]]


def run(body: Body, faults: Faults | None = None) -> None:
    """Slot 1 an Xsens unit, slot 2 a VectorNav unit, on fresh servers."""

    async def main() -> None:
        bench = SimBench(
            SITE,
            imus={1: ImuTruth.random(101, XSENS_SERIAL), 2: ImuTruth.random(102, VN_SERIAL)},
            speed=SPEED,
        )
        servers = SimServers(bench, faults, formats={1: "xsens", 2: "vectornav"})
        urls = await servers.start()
        try:
            await asyncio.wait_for(body(servers, urls), 5.0)
        finally:
            await servers.stop()

    asyncio.run(main())


async def connect(url: str) -> Streams:
    host, port = url.removeprefix("socket://").rsplit(":", 1)
    return await asyncio.open_connection(host, int(port))


async def silent(reader: asyncio.StreamReader, wait_s: float = 0.1) -> bool:
    """Nothing arrives for ``wait_s``."""
    try:
        await asyncio.wait_for(reader.read(1), wait_s)
    except TimeoutError:
        return True
    return False


async def closed_by_server(reader: asyncio.StreamReader) -> bool:
    try:
        return await asyncio.wait_for(reader.read(100), TIMEOUT_S) == b""
    except ConnectionError:
        return True


# ------------------------------------------------------------------ Xsens
def xbus(mid: int, data: bytes = b"") -> bytes:
    body = bytes([0xFF, mid, len(data)]) + data
    return b"\xfa" + body + bytes([(256 - sum(body)) % 256])


async def read_xbus(reader: asyncio.StreamReader) -> tuple[int, bytes, bool]:
    """The next message, framed strictly: MID, data, checksum good."""
    head = await asyncio.wait_for(reader.readexactly(4), TIMEOUT_S)
    assert head[:2] == b"\xfa\xff" and head[3] < 255, head.hex()
    rest = await reader.readexactly(head[3] + 1)
    return head[2], rest[:-1], (sum(head[1:]) + sum(rest)) % 256 == 0


def mtdata2(data: bytes) -> dict[int, bytes]:
    fields = {}
    offset = 0
    while offset < len(data):
        xdi, size = struct.unpack_from(">HB", data, offset)
        fields[xdi] = data[offset + 3 : offset + 3 + size]
        offset += 3 + size
    return fields


async def xsens_measure(reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
    config = struct.pack(">6H", 0x1020, 0xFFFF, 0x4020, 50, 0x8020, 50)
    writer.write(xbus(0x30) + xbus(0xC0, config) + xbus(0x10))
    assert [(await read_xbus(reader))[0] for _ in range(3)] == [0x31, 0xC1, 0x11]


def test_xsens_checksums_match_known_messages() -> None:
    assert message(0x30) == bytes.fromhex("FA FF 30 00 D1")
    assert message(0x10) == bytes.fromhex("FA FF 10 00 F1")
    long = message(0x36, bytes(range(256)) * 2)
    assert long[3:6] == bytes.fromhex("FF 02 00") and sum(long[1:]) % 256 == 0


def test_xsens_session_takes_a_long_message_and_skips_noise() -> None:
    config = struct.pack(">2H", 0x4020, 200) + bytes(300)
    session = XsensSession(0x0388A1F2, 100.0)
    session.feed(b"\x00\xfa\x12" + xbus(0x30)[:-1] + b"\x00" + message(0xC0, config))
    reply = session.next_reply()
    assert reply == message(0xC1, config)
    assert session.next_reply() is None
    session.feed(xbus(0x10))
    assert session.next_reply() == message(0x11) and session.stream_hz == 200.0


def test_xsens_handshake_and_device_id() -> None:
    async def body(servers: SimServers, urls: ServerUrls) -> None:
        reader, writer = await connect(urls["imu"][1])
        writer.write(xbus(0x30))
        assert await read_xbus(reader) == (0x31, b"", True)
        writer.write(xbus(0x00))
        assert await read_xbus(reader) == (0x01, bytes.fromhex(XSENS_SERIAL), True)
        config = struct.pack(">4H", 0x4020, 100, 0x8020, 100)
        writer.write(xbus(0xC0, config))
        assert await read_xbus(reader) == (0xC1, config, True)
        writer.write(xbus(0x1C))
        assert await read_xbus(reader) == (0x42, b"\x04", True)
        assert await silent(reader)
        writer.close()

    run(body)


def test_xsens_frames_parse_and_count() -> None:
    async def body(servers: SimServers, urls: ServerUrls) -> None:
        reader, writer = await connect(urls["imu"][1])
        await xsens_measure(reader, writer)
        samples = []
        for _ in range(60):
            mid, data, ok = await read_xbus(reader)
            assert mid == 0x36 and ok
            fields = mtdata2(data)
            assert list(fields) == XDIS
            (counter,) = struct.unpack(">H", fields[0x1020])
            (fine,) = struct.unpack(">I", fields[0x1060])
            (temperature,) = struct.unpack(">f", fields[0x0810])
            accel = struct.unpack(">3f", fields[0x4020])
            gyro = struct.unpack(">3f", fields[0x8020])
            samples.append((counter, fine, temperature, accel, gyro))
        counters = np.array([s[0] for s in samples])
        fines = np.array([s[1] for s in samples])
        assert np.all(np.diff(counters) % 65536 == 1)
        assert np.all(np.diff(fines) == 10_000 // 50)  # 50 Hz from the Acceleration entry
        assert all(30.0 < s[2] < 40.0 for s in samples)
        assert all(abs(np.linalg.norm(s[3]) - SITE.gravity_m_s2) < 0.5 for s in samples)
        assert all(np.linalg.norm(s[4]) < 0.1 for s in samples)
        writer.write(xbus(0x30))  # frames may precede the ack, none may follow it
        while (message_ := await read_xbus(reader))[0] == 0x36:
            pass
        assert message_ == (0x31, b"", True)
        assert await silent(reader)
        writer.close()

    run(body)


def test_xsens_corrupt_fraction_one_corrupts_every_frame() -> None:
    async def body(servers: SimServers, urls: ServerUrls) -> None:
        reader, writer = await connect(urls["imu"][1])
        await xsens_measure(reader, writer)
        frames = [await read_xbus(reader) for _ in range(100)]
        assert all(mid == 0x36 and not ok for mid, _, ok in frames)
        writer.close()

    run(body, Faults(corrupt_fraction=1.0, seed=3))


def test_imu_clients_one_at_a_time_and_dropped_link() -> None:
    async def body(servers: SimServers, urls: ServerUrls) -> None:
        first = await connect(urls["imu"][1])
        second = await connect(urls["imu"][1])
        assert await closed_by_server(first[0])  # the newest client wins
        second[1].write(xbus(0x00))
        assert (await read_xbus(second[0]))[0] == 0x01
        servers.faults.drop_imu_link = True
        assert await closed_by_server(second[0])
        refused = await connect(urls["imu"][2])
        assert await closed_by_server(refused[0])
        servers.faults.drop_imu_link = False
        third = await connect(urls["imu"][1])
        third[1].write(xbus(0x00))
        assert (await read_xbus(third[0]))[0] == 0x01
        for _, writer in (first, second, refused, third):
            writer.close()

    run(body)


# -------------------------------------------------------------- VectorNav
def vn(body: str) -> bytes:
    return f"${body}*{reduce(xor, body.encode(), 0):02X}\r\n".encode()


def crc_ccitt(data: bytes) -> int:
    """Bitwise CRC16-CCITT, poly 0x1021, init 0."""
    crc = 0
    for byte in data:
        crc ^= byte << 8
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1021 if crc & 0x8000 else crc << 1) & 0xFFFF
    return crc


async def read_vn(reader: asyncio.StreamReader) -> bytes:
    """The next ASCII line or binary packet."""
    first = await asyncio.wait_for(reader.readexactly(1), TIMEOUT_S)
    if first == b"$":
        return first + await reader.readuntil(b"\r\n")
    assert first == b"\xfa", first
    return first + await reader.readexactly(VN_PACKET_BYTES - 1)


def vn_body(line: bytes) -> str:
    """The body of a reply whose checksum holds."""
    match = re.fullmatch(rb"\$([^*]*)\*([0-9A-F]{2})\r\n", line)
    assert match is not None, line
    assert reduce(xor, match[1], 0) == int(match[2], 16)
    return match[1].decode()


def test_vectornav_crc_matches_the_check_value() -> None:
    rows = np.frombuffer(b"123456789", np.uint8).reshape(1, -1)
    assert int(crc16(rows)[0]) == crc_ccitt(b"123456789") == 0x31C3


def test_vectornav_registers_and_errors() -> None:
    async def body(servers: SimServers, urls: ServerUrls) -> None:
        reader, writer = await connect(urls["imu"][2])
        expected = {"03": VN_SERIAL, "01": "VN-100-SIM", "04": "0.1.0.0"}
        for register, value in expected.items():
            writer.write(vn(f"VNRRG,{register}"))
            assert vn_body(await read_vn(reader)) == f"VNRRG,{register},{value}"
        writer.write(b"$VNRRG,03*00\r\n")
        assert vn_body(await read_vn(reader)) == "VNERR,03"
        writer.write(vn("VNFOO,1") + vn("VNRRG,99") + vn("VNWRG,25,1,2"))
        replies = [vn_body(await read_vn(reader)) for _ in range(3)]
        assert replies == ["VNERR,04", "VNERR,08", "VNERR,07"]
        writer.close()

    run(body)


def test_vectornav_streams_packets_with_good_crc_and_time() -> None:
    async def body(servers: SimServers, urls: ServerUrls) -> None:
        reader, writer = await connect(urls["imu"][2])
        start = "VNWRG,75,1,8,05,0001,0610"
        writer.write(vn(start))
        assert await read_vn(reader) == vn(start)
        packets = [await read_vn(reader) for _ in range(80)]
        assert all(p[:6] == VN_HEADER and crc_ccitt(p[1:]) == 0 for p in packets)
        times = np.array([struct.unpack_from("<Q", p, 6)[0] for p in packets])
        assert np.all(np.diff(times) == 1_000_000_000 // 100)  # 800 Hz / 8
        accel = np.array([struct.unpack_from("<3f", p, 18) for p in packets])
        assert np.allclose(np.linalg.norm(accel, axis=1), SITE.gravity_m_s2, atol=0.5)
        stop = "VNWRG,75,0,8,05,0001,0610"
        writer.write(vn(stop))
        while (item := await read_vn(reader))[:1] == b"\xfa":
            pass
        assert item == vn(stop)
        assert await silent(reader)
        writer.close()

    run(body)
