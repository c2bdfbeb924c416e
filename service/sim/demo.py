"""``turncal demo``: calibrate two simulated units end to end, through the wire protocols.

``turncal sim`` runs as its own process and serves the simulated bench on
loopback TCP (ACL turntable, an Xsens unit in slot 1, a VectorNav unit in
slot 2); the run uses the production drivers, exactly as against hardware,
and compares the result with the truth the simulator writes when it stops.
"""

from __future__ import annotations

import json
import secrets
import select
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from turncal.drivers.sim.servers import ImuFormat
from turncal.service.plans.acceptance import accept_plan
from turncal.service.plans.search_path import SearchPath
from turncal.service.plans.station_file import StationConfig, load_station
from turncal.service.station.connections import apply_overrides, build_drivers
from turncal.service.station.run_control import Progress, RunHooks
from turncal.service.station.runner import RunContext, RunError, RunResult, execute_run
from turncal.service.station.simulated_bench import file_truths
from turncal.service.store import Store
from turncal.service.store.runs import SlotRequest

DEMO_PROFILES = ("paper-accel-72", "paper-gyro-21")
DEMO_FORMATS: dict[int, ImuFormat] = {1: "xsens", 2: "vectornav"}
STARTUP_TIMEOUT_S = 30.0


DEMO_PART = "SIM-IMU"


def demo_requests(slots: int = 2) -> list[SlotRequest]:
    """Fresh serials (8 upper-case hex digits) in a lot of the demo's own."""
    lot = "DEMO-" + datetime.now(UTC).strftime("%Y%m%dT%H%M%S")
    return [
        SlotRequest(slot, f"{secrets.randbits(32):08X}", lot, DEMO_PART)
        for slot in range(1, slots + 1)
    ]


DEMO_STATION = """\
name = "sim-demo"
[site]
latitude_deg = 44.82
height_m = 117.0
[turntable]
driver = "acl"
url = "socket://127.0.0.1:0"
[sim]
speed = {speed!r}
"""

DEMO_SLOT = """\
[[slot]]
id = {slot}
format = "{format}"
url = "socket://127.0.0.1:0"
sim_serial = "{serial}"
"""


def demo_station(speed: float, requests: list[SlotRequest]) -> str:
    """The simulated station as TOML: free loopback ports, the demo's serials on the units."""
    slots = (
        DEMO_SLOT.format(slot=r.slot, format=DEMO_FORMATS[r.slot], serial=r.serial)
        for r in requests
    )
    return DEMO_STATION.format(speed=float(speed)) + "".join(slots)


class SimulatorProcess:
    """``turncal sim`` as a child process; ``where`` is what it printed first.

    The child's standard input is a pipe this process holds open (``--lifeline``):
    when this process dies, however it dies, the child sees the pipe close and stops.
    """

    def __init__(self, station_file: Path, truth_file: Path) -> None:
        command = [
            sys.executable,
            "-m",
            "turncal.service.cli",
            "sim",
            "--config",
            str(station_file),
            "--lifeline",
        ]
        self.truth_file = truth_file
        self.process = subprocess.Popen(
            [*command, "--truth", str(truth_file)],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            text=True,
        )
        assert self.process.stdout is not None
        ready, _, _ = select.select([self.process.stdout], [], [], STARTUP_TIMEOUT_S)
        line = self.process.stdout.readline() if ready else ""
        if not line:
            self.process.kill()
            raise RunError(
                f"the simulator did not say where it listens within {STARTUP_TIMEOUT_S} s"
            )
        self.where: dict[str, Any] = json.loads(line)

    def stop(self, timeout_s: float = 30.0) -> dict[str, Any]:
        """Stop it (SIGTERM) and read the truth it wrote."""
        self.process.terminate()
        try:
            self.process.wait(timeout_s)
        except subprocess.TimeoutExpired:
            self.process.kill()
            raise RunError("the simulator did not stop within its timeout") from None
        finally:
            if self.process.stdin is not None:
                self.process.stdin.close()
        record: dict[str, Any] = json.loads(self.truth_file.read_text(encoding="utf-8"))
        return record

    def station(self, station: StationConfig) -> StationConfig:
        """``station`` pointed at the servers this simulator started (table, IMUs, chamber)."""
        imus = [f"{slot}={target}" for slot, target in self.where["imu"].items()]
        station = apply_overrides(station, self.where["turntable"], imus)
        if station.chamber is not None and self.where.get("chamber"):
            chamber = station.chamber.model_copy(update={"url": self.where["chamber"]})
            station = station.model_copy(update={"chamber": chamber})
        return station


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
    with tempfile.TemporaryDirectory(prefix="turncal-demo-") as folder:
        station_file = Path(folder) / "station.toml"
        station_file.write_text(demo_station(speed, requests), encoding="utf-8")
        simulator = SimulatorProcess(station_file, Path(folder) / "truth.json")
        try:
            station = simulator.station(load_station(station_file))
            search = SearchPath.of(station)
            plan = accept_plan(
                [search.profile(name) for name in profiles], station, search.part(DEMO_PART)
            )
            context = RunContext(
                station, build_drivers(station, serials), store, raw_dir, search.part
            )
            started = time.monotonic()
            result = await execute_run(context, requests, plan, RunHooks(progress=on_progress))
            result.wall_s = time.monotonic() - started
        finally:
            truth = simulator.stop()
    return result, file_truths(truth, store, result.run_id)
