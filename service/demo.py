"""``turncal demo``: calibrate two simulated units end to end on the simulated bench."""

from __future__ import annotations

import secrets
import time
from collections.abc import Callable
from datetime import UTC, datetime
from pathlib import Path

from service.profiles import load_profile
from service.runner import RunResult, SlotRequest, execute_run
from service.sequencer import Progress
from service.simulated import bench_truths, build_bench
from service.station import StationConfig, default_sim_station
from service.store import Store

DEMO_PROFILES = ("paper-accel-72", "paper-gyro-21")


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
    station: StationConfig | None = None,
    profiles: tuple[str, ...] = DEMO_PROFILES,
) -> tuple[RunResult, dict[int, dict[str, float]]]:
    """Run the paper's plans for two slots on the simulated bench; returns result and truths."""
    station = station or default_sim_station(2)
    station = station.model_copy(update={"sim": station.sim.model_copy(update={"speed": speed})})
    requests = demo_requests(len(station.slot))
    bench = build_bench(station, {r.slot: r.serial for r in requests})
    started = time.monotonic()
    result = await execute_run(
        station,
        store,
        bench.turntable(station.turntable.timeout_s),
        {slot: bench.imu(slot) for slot in bench.slots},
        requests,
        [load_profile(name) for name in profiles],
        raw_dir=raw_dir,
        on_progress=on_progress,
    )
    result.wall_s = time.monotonic() - started
    return result, bench_truths(bench, store, result.run_id)
