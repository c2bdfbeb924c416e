"""``turncal demo``: calibrate two simulated units end to end, through the wire protocols.

The simulated bench is served by its protocol servers on loopback TCP (ACL
turntable, an Xsens unit in slot 1, a VectorNav unit in slot 2) and the run
uses the production drivers, exactly as against hardware.
"""

from __future__ import annotations

import secrets
import time
from collections.abc import Callable
from datetime import UTC, datetime
from pathlib import Path

from drivers.sim.servers import ImuFormat, SimServers
from service.connections import build_drivers
from service.profiles import load_profile
from service.runner import RunResult, SlotRequest, execute_run
from service.sequencer import Progress
from service.simulate import wire_station
from service.simulated import bench_truths, build_bench
from service.store import Store

DEMO_PROFILES = ("paper-accel-72", "paper-gyro-21")
DEMO_FORMATS: dict[int, ImuFormat] = {1: "xsens", 2: "vectornav"}


def demo_requests(slots: int = 2) -> list[SlotRequest]:
    """Fresh serials (8 upper-case hex digits) in a lot of the demo's own."""
    lot = "DEMO-" + datetime.now(UTC).strftime("%Y%m%dT%H%M%S")
    return [
        SlotRequest(slot, f"{secrets.randbits(32):08X}", lot, "SIM-IMU")
        for slot in range(1, slots + 1)
    ]


async def run_demo(
    store: Store,
    raw_dir: Path | None,
    speed: float,
    on_progress: Callable[[Progress], None] | None = None,
    profiles: tuple[str, ...] = DEMO_PROFILES,
) -> tuple[RunResult, dict[int, dict[str, float]]]:
    """Run the paper's plans for two slots on the simulated bench; returns result and truths."""
    requests = demo_requests(len(DEMO_FORMATS))
    serials = {r.slot: r.serial for r in requests}
    bench = build_bench(wire_station(speed, DEMO_FORMATS), serials)
    servers = SimServers(bench, formats=DEMO_FORMATS)
    started = time.monotonic()
    station = wire_station(speed, DEMO_FORMATS, await servers.start())
    drivers = build_drivers(station, serials)
    try:
        result = await execute_run(
            station,
            store,
            drivers.turntable,
            drivers.imus,
            requests,
            [load_profile(name) for name in profiles],
            raw_dir=raw_dir,
            on_progress=on_progress,
        )
    finally:
        await servers.stop()
    result.wall_s = time.monotonic() - started
    return result, bench_truths(bench, store, result.run_id)
