"""``turncal sim``: the simulated bench served on real byte streams, as its own process.

The turntable speaks ACL and every slot its IMU format (Xsens MTData2 or
VectorNav binary) on TCP at the ports of the station file (0 = a free
port), and optionally on a pty, so that ``turncal run`` in another process
calibrates through the production drivers.
"""

from __future__ import annotations

import asyncio
import json
import signal
import zlib
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any
from urllib.parse import urlsplit

from drivers.sim import SimBench
from drivers.sim.faults import Faults
from drivers.sim.servers import ImuFormat, ServerUrls, SimServers
from service.simulated import build_bench
from service.station import StationConfig, StationConfigError, parse_station


def sim_serials(station: StationConfig) -> dict[int, str]:
    """The serial each simulated unit reports: the slot's ``sim_serial`` or one from the seed."""
    return {
        slot.id: slot.sim_serial or f"{zlib.crc32(f'{station.sim.seed}:{slot.id}'.encode()):08X}"
        for slot in station.slot
    }


def _port(url: str, what: str) -> tuple[str, int]:
    """Host and port of ``socket://HOST:PORT`` ("" means 127.0.0.1 and a free port)."""
    if not url:
        return "127.0.0.1", 0
    parts = urlsplit(url)
    if parts.scheme != "socket" or parts.port is None:
        raise StationConfigError(
            f"{what}: the simulator listens on socket://HOST:PORT, got {url!r}"
        )
    return parts.hostname or "127.0.0.1", parts.port


def _plan(station: StationConfig) -> tuple[str, dict[str, int], dict[int, ImuFormat]]:
    host, table_port = _port(station.turntable.url, "turntable.url")
    ports = {"turntable": table_port}
    formats: dict[int, ImuFormat] = {}
    for slot in station.slot:
        slot_host, ports[str(slot.id)] = _port(slot.url, f"slot {slot.id} url")
        if slot_host != host:
            raise StationConfigError(f"slot {slot.id}: the simulator serves one host, {host}")
        formats[slot.id] = "vectornav" if slot.format == "vectornav" else "xsens"
    return host, ports, formats


def wire_station(
    speed: float, formats: Mapping[int, ImuFormat], urls: ServerUrls | None = None
) -> StationConfig:
    """A station of the simulated bench reached through its protocol servers.

    Before the servers start (``urls`` None) every URL is a placeholder.
    """
    placeholder = "socket://127.0.0.1:0"
    return parse_station(
        {
            "name": "sim-wire",
            "site": {"latitude_deg": 44.82, "height_m": 117.0},
            "turntable": {"driver": "acl", "url": urls["turntable"] if urls else placeholder},
            "sim": {"speed": speed},
            "slot": [
                {"id": slot, "format": fmt, "url": urls["imu"][slot] if urls else placeholder}
                for slot, fmt in formats.items()
            ],
        },
        "simulated station",
    )


def truth_json(bench: SimBench) -> dict[str, Any]:
    """Every unit's truth record, by slot, for tests and the demo to compare with."""
    return {str(slot): bench.unit_truth(slot).to_json() for slot in bench.slots}


async def serve_simulator(
    station: StationConfig,
    ptys: bool,
    ready: Callable[[dict[str, Any]], None],
    truth_path: Path | None = None,
    stop: asyncio.Event | None = None,
) -> None:
    """Serve until SIGINT/SIGTERM (or ``stop``); then write the truth file if asked."""
    if not station.slot:
        raise StationConfigError("the station has no [[slot]]: nothing to simulate")
    host, ports, formats = _plan(station)
    serials = sim_serials(station)
    bench = build_bench(station, serials)
    axes = (station.turntable.axes[0], station.turntable.axes[1], station.turntable.axes[2])
    servers = SimServers(bench, Faults(), acl_axes=axes, formats=formats)
    urls = await servers.start(host, ptys, ports)
    stop = stop or asyncio.Event()
    loop = asyncio.get_running_loop()
    for signum in (signal.SIGINT, signal.SIGTERM):
        loop.add_signal_handler(signum, stop.set)
    pty = urls.get("turntable_pty")
    try:
        ready(
            {
                "turntable": "acl+" + urls["turntable"],
                "turntable_pty": None if pty is None else "acl+" + pty,
                "imu": {str(slot): f"{formats[slot]}+{url}" for slot, url in urls["imu"].items()},
                "serials": {str(slot): serial for slot, serial in serials.items()},
                "speed": station.sim.speed,
            }
        )
        await stop.wait()
    finally:
        await servers.stop()
        if truth_path is not None:
            truth_path.write_text(json.dumps(truth_json(bench)), encoding="utf-8")
