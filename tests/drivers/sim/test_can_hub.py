"""CanHub with stock python-can socketcand clients: relay order, channels, inject, bad input."""

from __future__ import annotations

import socket
import threading
import time

import can
import pytest

from tests.support.can import hub_thread
from turncal.drivers.sim.can_hub import frame_line, parse_send

RECEIVE_TIMEOUT_S = 2.0


def frames() -> list[can.Message]:
    """Standard and extended ids (python-can's default), 0 to 8 data bytes."""
    out: list[can.Message] = []
    for n in range(9):
        standard = can.Message(arbitration_id=0x100 + n, data=bytes(range(n)), is_extended_id=False)
        out.append(standard)
        out.append(can.Message(arbitration_id=0x1ABCDE00 + n, data=bytes([0xFF - n] * n)))
    out.append(can.Message(arbitration_id=0x7FF, data=b"\x00\x10\xa0", is_extended_id=False))
    return out


def receive_all(bus: can.BusABC, count: int) -> list[can.Message]:
    received: list[can.Message] = []
    while len(received) < count:
        message = bus.recv(RECEIVE_TIMEOUT_S)
        assert message is not None, f"only {len(received)} of {count} frames arrived"
        received.append(message)
    return received


def same(message: can.Message, sent: can.Message) -> bool:
    return (message.arbitration_id, message.is_extended_id, bytes(message.data)) == (
        sent.arbitration_id,
        sent.is_extended_id,
        bytes(sent.data),
    )


def test_wire_elements_match_socketcand() -> None:
    assert frame_line(0x181, b"\x27\x06", False, 12.5) == b"< frame 181 12.500000 2706 >"
    assert frame_line(0x1F, b"", True, 3.0) == b"< frame 0000001F 3.000000  >"
    assert parse_send("< send 601 3 40 0 a1 >") == (0x601, False, b"\x40\x00\xa1")
    assert parse_send("< send 0000001F 0 >") == (0x1F, True, b"")
    for bad in (
        "< send 800 0 >",  # beyond 11 bits
        "< send 123 2 1 >",  # fewer bytes than LEN
        "< send 123 9 0 0 0 0 0 0 0 0 0 >",  # LEN above 8
        "< send 12G 0 >",
        "< send 123 1 100 >",
        "< frame 123 0.0 00 >",
    ):
        assert parse_send(bad) is None, bad


def test_two_clients_exchange_frames_in_order_without_echo() -> None:
    with hub_thread() as hub:
        first, second = hub.bus(), hub.bus()
        try:
            sent = frames()
            for message in sent:
                first.send(message)
            received = receive_all(second, len(sent))
            assert all(same(r, s) for r, s in zip(received, sent, strict=True))
            reply = can.Message(
                arbitration_id=0x581, data=b"\x60\x17\x10\x00", is_extended_id=False
            )
            second.send(reply)
            answer = first.recv(RECEIVE_TIMEOUT_S)
            assert answer is not None and same(answer, reply)
            assert first.recv(0.1) is None  # its own frames never came back
            assert second.recv(0.1) is None
        finally:
            first.shutdown()
            second.shutdown()


def test_channels_are_isolated() -> None:
    with hub_thread() as hub:
        can0, other0, can1 = hub.bus("can0"), hub.bus("can0"), hub.bus("can1")
        try:
            can0.send(can.Message(arbitration_id=0x80, data=b"", is_extended_id=False))
            can1.send(can.Message(arbitration_id=0x701, data=b"\x05", is_extended_id=False))
            on0 = other0.recv(RECEIVE_TIMEOUT_S)
            assert on0 is not None and on0.arbitration_id == 0x80
            assert can0.recv(0.1) is None
            assert can1.recv(0.1) is None
            assert other0.recv(0.1) is None
        finally:
            for bus in (can0, other0, can1):
                bus.shutdown()


def test_inject_reaches_clients_and_subscribers_see_client_frames() -> None:
    with hub_thread() as hub:
        seen: list[tuple[int, bytes, str]] = []

        def record(arbitration_id: int, data: bytes) -> None:
            seen.append((arbitration_id, data, threading.current_thread().name))

        hub.call(lambda: hub.hub.subscribe("can0", record))
        listener, other_channel = hub.bus("can0"), hub.bus("can1")
        try:
            hub.hub.inject("can0", 0x18FF0102, b"\x01\x02\x03", is_extended=True)  # test thread
            hub.call(lambda: hub.hub.inject("can0", 0x123, b"\xaa"))  # hub loop
            got = receive_all(listener, 2)
            assert [(m.arbitration_id, m.is_extended_id, bytes(m.data)) for m in got] == [
                (0x18FF0102, True, b"\x01\x02\x03"),
                (0x123, False, b"\xaa"),
            ]
            assert other_channel.recv(0.1) is None
            listener.send(can.Message(arbitration_id=0x202, data=b"\x0f\x00", is_extended_id=False))
            other_channel.send(
                can.Message(arbitration_id=0x303, data=b"\x01", is_extended_id=False)
            )
            deadline = time.monotonic() + RECEIVE_TIMEOUT_S
            while not seen and time.monotonic() < deadline:
                time.sleep(0.01)
            time.sleep(0.05)
            hub_thread_name = hub.call(lambda: threading.current_thread().name)
            assert seen == [(0x202, b"\x0f\x00", hub_thread_name)]
            with pytest.raises(ValueError, match="0x800"):
                hub.hub.inject("can0", 0x800, b"")
            with pytest.raises(ValueError, match="at most 8"):
                hub.hub.inject("can0", 0x100, bytes(9))
        finally:
            listener.shutdown()
            other_channel.shutdown()


def raw_client(port: int) -> socket.socket:
    sock = socket.create_connection(("127.0.0.1", port), timeout=RECEIVE_TIMEOUT_S)
    assert sock.recv(256) == b"< hi >"
    return sock


def test_malformed_input_is_refused_or_dropped_and_the_hub_survives() -> None:
    with hub_thread() as hub:
        handshake = raw_client(hub.port)
        handshake.sendall(b"< rawmode >")
        assert handshake.recv(256).startswith(b"< error ")
        handshake.sendall(b"< open bad channel >")
        assert handshake.recv(256).startswith(b"< error ")
        handshake.close()

        listener = hub.bus()
        try:
            rogue = raw_client(hub.port)
            rogue.sendall(b"< open can0 >")
            assert rogue.recv(256) == b"< ok >"
            rogue.sendall(b"< rawmode >")
            assert rogue.recv(256) == b"< ok >"
            rogue.sendall(
                b"no brackets at all < send 12G 0 > < send 123 2 1 > < send 800 0 >"
                b"< send 123 9 0 0 0 0 0 0 0 0 0 >\xff\xfe< bogus > < send 321 1 7f >"
            )
            message = listener.recv(RECEIVE_TIMEOUT_S)
            assert message is not None
            assert (message.arbitration_id, bytes(message.data)) == (0x321, b"\x7f")
            assert listener.recv(0.1) is None
            rogue.sendall(b"x" * 500)  # no element at all
            rogue.sendall(b"<" + b"y" * 500)  # an element that never ends
            rogue.close()  # a client that leaves is removed
            deadline = time.monotonic() + RECEIVE_TIMEOUT_S
            while hub.call(lambda: hub.hub.client_count("can0")) != 1:
                assert time.monotonic() < deadline, "the departed client was not removed"
                time.sleep(0.01)
            late = hub.bus()
            try:
                late.send(can.Message(arbitration_id=0x10, data=b"\x01", is_extended_id=False))
                arrived = listener.recv(RECEIVE_TIMEOUT_S)
                assert arrived is not None and arrived.arbitration_id == 0x10
                assert listener.recv(0.1) is None
            finally:
                late.shutdown()
        finally:
            listener.shutdown()
