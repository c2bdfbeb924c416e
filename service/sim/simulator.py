"""``turncal sim``: the simulated bench served on real byte streams, as its own process.

The turntable speaks ACL on TCP at the port of the station file (0 = a free
port), and optionally on a pty; at the same time its axes are Oriental AZ
drives on Modbus TCP and Modbus RTU (over TCP) and CiA 402 nodes on a
socketcand hub, all on free ports. Every slot speaks its IMU format: Xsens
MTData2 or VectorNav binary on TCP, or DBC frames on the hub's IMU channel
at the slot's ``can_node``. ``turncal run`` in another process then
calibrates through the production drivers, over whichever transport it names.
"""

from __future__ import annotations

import asyncio
import json
import os
import signal
import sys
import zlib
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any
from urllib.parse import urlsplit

from turncal.drivers.sim import SimBench
from turncal.drivers.sim.faults import Faults
from turncal.drivers.sim.fieldbus import FieldbusServers
from turncal.drivers.sim.servers import ImuFormat, ServerUrls, SimServers
from turncal.service.plans.station_file import StationConfig, StationConfigError, parse_station
from turncal.service.station.simulated_bench import build_bench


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


@dataclass(frozen=True)
class _Plan:
    """What the simulator serves where: host, fixed TCP ports, serial formats, CAN nodes."""

    host: str
    ports: dict[str, int]
    formats: dict[int, ImuFormat]
    can_nodes: dict[int, int]


def _plan(station: StationConfig) -> _Plan:
    table_url = station.turntable.url if station.turntable.driver == "acl" else ""
    host, table_port = _port(table_url, "turntable.url")
    plan = _Plan(host, {"turntable": table_port}, {}, {})
    for slot in station.slot:
        if slot.format == "can-dbc":
            plan.can_nodes[slot.id] = slot.can_node
            continue
        slot_host, plan.ports[str(slot.id)] = _port(slot.url, f"slot {slot.id} url")
        if slot_host != host:
            raise StationConfigError(f"slot {slot.id}: the simulator serves one host, {host}")
        plan.formats[slot.id] = "vectornav" if slot.format == "vectornav" else "xsens"
    if station.chamber is not None and station.sim.chamber is not None:
        chamber_host, plan.ports["chamber"] = _port(station.chamber.url, "chamber.url")
        if chamber_host != host:
            raise StationConfigError(f"chamber: the simulator serves one host, {host}")
    return plan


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


def watch_lifeline(loop: asyncio.AbstractEventLoop, stop: asyncio.Event) -> None:
    """Set ``stop`` when standard input reaches its end (what it carries is discarded)."""
    descriptor = sys.stdin.fileno()

    def readable() -> None:
        if not os.read(descriptor, 4096):
            loop.remove_reader(descriptor)
            stop.set()

    loop.add_reader(descriptor, readable)


async def serve_simulator(
    station: StationConfig,
    ptys: bool,
    ready: Callable[[dict[str, Any]], None],
    truth_path: Path | None = None,
    stop: asyncio.Event | None = None,
    lifeline: bool = False,
) -> None:
    """Serve until SIGINT/SIGTERM (or ``stop``); then write the truth file if asked.

    ``lifeline``: also stop when standard input reaches its end. A parent that
    keeps the write end of a pipe open there is dead when it closes, however it
    died (SIGKILL included), since the kernel closes a dead process's files.
    """
    if not station.slot:
        raise StationConfigError("the station has no [[slot]]: nothing to simulate")
    plan = _plan(station)
    serials = sim_serials(station)
    bench = build_bench(station, serials)
    table = station.turntable
    axes = (table.axes[0], table.axes[1], table.axes[2])
    faults = Faults()
    servers = SimServers(bench, faults, acl_axes=axes, formats=plan.formats)
    fieldbus = FieldbusServers(
        bench,
        faults,
        drive_ids=axes,
        steps_per_degree=[drive.steps_per_degree for drive in table.drive],
        word_order=table.drive[0].word_order,
        can_nodes=plan.can_nodes,
    )
    urls = await servers.start(plan.host, ptys, plan.ports)
    buses = await fieldbus.start(plan.host)
    stop = stop or asyncio.Event()
    loop = asyncio.get_running_loop()
    for signum in (signal.SIGINT, signal.SIGTERM):
        loop.add_signal_handler(signum, stop.set)
    if lifeline:
        watch_lifeline(loop, stop)
    pty = urls.get("turntable_pty")
    try:
        ready(
            {
                "turntable": "acl+" + urls["turntable"],
                "turntable_pty": None if pty is None else "acl+" + pty,
                "turntables": {
                    "acl": "acl+" + urls["turntable"],
                    "modbus-tcp": "modbus-az+" + buses["modbus_tcp"],
                    "modbus-rtu": "modbus-az+" + buses["modbus_rtu"],
                    "canopen": "canopen-402+" + buses["canopen"],
                },
                "imu": {
                    **{
                        str(slot): f"{plan.formats[slot]}+{url}"
                        for slot, url in urls["imu"].items()
                    },
                    **{str(slot): "can-dbc+" + buses["can_imu"] for slot in plan.can_nodes},
                },
                "serials": {str(slot): serial for slot, serial in serials.items()},
                "chamber": urls.get("chamber"),
                "speed": station.sim.speed,
            }
        )
        await stop.wait()
    finally:
        await fieldbus.stop()
        await servers.stop()
        if truth_path is not None:
            truth_path.write_text(json.dumps(truth_json(bench)), encoding="utf-8")
