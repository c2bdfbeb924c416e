"""``turncal serve`` as a process of its own beside ``turncal sim``, and waiting on its runs."""

from __future__ import annotations

import json
import select
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import IO, Any

import httpx

from turncal.service.sim.demo import demo_station
from turncal.service.store import Store
from turncal.service.store.keys import issue_key
from turncal.service.store.runs import SlotRequest

TIMEOUT_S = 180.0  # a run of the tests' plans that has not ended by then has hung


@contextmanager
def serve(
    station: Path,
    db: Path,
    where: dict[str, Any],
    options: tuple[str, ...] = (),
    stderr: IO[str] | None = None,
) -> Iterator[tuple[subprocess.Popen[str], dict[str, Any]]]:
    """``turncal serve`` for the station, pointed at the running simulator, with more
    ``options``; its standard error to ``stderr`` (None: this process's)."""
    command = [sys.executable, "-m", "turncal.service.cli", "serve", "--config", str(station)]
    command += ["--db", str(db), "--port", "0", "--turntable", where["turntable"], *options]
    for slot, target in where["imu"].items():
        command += ["--imu", f"{slot}={target}"]
    process = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=stderr, text=True)
    assert process.stdout is not None
    ready, _, _ = select.select([process.stdout], [], [], 60.0)
    line = process.stdout.readline() if ready else ""
    if not line:
        process.kill()
        raise AssertionError("turncal serve did not print its ready line within 60 s")
    try:
        yield process, json.loads(line)
    finally:
        if process.poll() is None:
            process.terminate()
            process.wait(60)


def bearer(key: str) -> dict[str, str]:
    return {"Authorization": f"Bearer {key}"}


def wait_for(
    client: httpx.Client, run_id: int, done: Callable[[dict[str, Any]], bool]
) -> dict[str, Any]:
    """The run's view once ``done`` accepts it; fails after ``TIMEOUT_S``."""
    deadline = time.monotonic() + TIMEOUT_S
    while time.monotonic() < deadline:
        view: dict[str, Any] = client.get(f"/api/v1/runs/{run_id}").json()
        if done(view):
            return view
        time.sleep(0.2)
    raise AssertionError(f"run {run_id} did not get there within {TIMEOUT_S} s: {view}")


def ended(view: dict[str, Any]) -> bool:
    return view["status"] in ("completed", "failed", "aborted")


def demo_bench(
    folder: Path, serials: dict[int, str], speed: float
) -> tuple[Path, Path, dict[str, str]]:
    """The demo station file for ``serials`` at ``speed``, a database beside it, and a
    station and a technician key in it."""
    requests = [SlotRequest(slot, serial) for slot, serial in serials.items()]
    station = folder / "station.toml"
    station.write_text(demo_station(speed, requests), encoding="utf-8")
    db = folder / "turncal.sqlite"
    with Store.open(db) as store:
        keys = {role: issue_key(store, role, role)[1] for role in ("station", "technician")}
    return station, db, keys


def start_body(serials: dict[int, str], lot: str) -> dict[str, Any]:
    """A run of accel-24 + gyro-quick on ``serials`` of the part SIM-IMU."""
    return {
        "slots": [{"slot": slot, "serial": serial} for slot, serial in serials.items()],
        "lot": lot,
        "part": "SIM-IMU",
        "profiles": ["accel-24", "gyro-quick"],
    }
