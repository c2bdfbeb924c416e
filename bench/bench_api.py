"""Load check of the station service (prints figures; not a test).

Starts ``turncal serve`` on the simulated bench (its own ``turncal sim``
child), creates a station key, starts a run, and asks for the run's status at
a fixed rate (open loop: a request every 1/rate s, whether or not the last
one has answered) while the run ingests IMU samples. Prints the p50 and p99
latency of ``GET /api/v1/runs/{id}``, and of ``GET /api/v1/turntable`` before
the run (idle service). The run is left to the service's shutdown.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import select
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import httpx

SERIALS = ("0000A001", "0000A002")


def start_service(folder: Path, speed: float) -> tuple[subprocess.Popen[str], str, str]:
    """``turncal serve`` on a free port; the process, its base URL and a station key."""
    db = folder / "bench.sqlite"
    command = [sys.executable, "-m", "turncal.service.cli"]
    created = subprocess.run(
        [*command, "keys", "create", "--role", "station", "--name", "bench", "--db", str(db)],
        capture_output=True,
        text=True,
        check=True,
    )
    key = created.stdout.strip().splitlines()[-1]
    serve = [*command, "serve", "--sim", "--port", "0", "--db", str(db), "--speed", str(speed)]
    serve.append("--no-access-log")  # the figures, not a line per request
    process = subprocess.Popen(serve, stdout=subprocess.PIPE, text=True)
    assert process.stdout is not None
    ready, _, _ = select.select([process.stdout], [], [], 60.0)
    if not ready:
        process.kill()
        raise SystemExit("turncal serve did not say where it listens within 60 s")
    url = json.loads(process.stdout.readline())["url"]
    return process, url, key


async def hammer(
    client: httpx.AsyncClient, path: str, rate_hz: float, duration_s: float
) -> list[float]:
    """Latencies (s) of GETs of ``path`` sent every 1/rate_hz s for duration_s."""
    latencies: list[float] = []

    async def one() -> None:
        started = time.perf_counter()
        response = await client.get(path)
        response.raise_for_status()
        latencies.append(time.perf_counter() - started)

    tasks = []
    begin = time.perf_counter()
    for index in range(int(rate_hz * duration_s)):
        delay = begin + index / rate_hz - time.perf_counter()
        if delay > 0:
            await asyncio.sleep(delay)
        tasks.append(asyncio.create_task(one()))
    await asyncio.gather(*tasks)
    return latencies


def describe(label: str, latencies: list[float]) -> str:
    ordered = sorted(latencies)
    p50 = statistics.median(ordered) * 1e3
    p99 = ordered[min(len(ordered) - 1, int(0.99 * len(ordered)))] * 1e3
    return f"  {label:<28} n={len(ordered):5d}  p50 {p50:7.2f} ms  p99 {p99:7.2f} ms"


async def measure(base: str, key: str, rate_hz: float, duration_s: float) -> None:
    headers = {"Authorization": f"Bearer {key}"}
    async with httpx.AsyncClient(base_url=base, headers=headers, timeout=10.0) as client:
        idle = await hammer(client, "/api/v1/turntable", rate_hz, duration_s)
        body = {
            "slots": [{"slot": n + 1, "serial": s} for n, s in enumerate(SERIALS)],
            "lot": "BENCH",
            "part": "SIM-IMU",
            "profiles": ["paper-accel-72", "paper-gyro-21"],
        }
        started = await client.post("/api/v1/runs", json=body)
        started.raise_for_status()
        run_id = started.json()["id"]
        await asyncio.sleep(2.0)
        busy = await hammer(client, f"/api/v1/runs/{run_id}", rate_hz, duration_s)
        status = (await client.get(f"/api/v1/runs/{run_id}")).json()
        print(
            f"run {run_id} was {status['status']} at step {status['progress']['step']}"
            f"/{status['progress']['steps']} when the busy sample ended"
        )
    print(f"{rate_hz:g} requests/s for {duration_s:g} s each")
    print(describe("GET /runs/{id}, run ingesting", busy))
    print(describe("GET /turntable, before it", idle))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--rate", type=float, default=100.0, help="requests per second")
    parser.add_argument("--duration", type=float, default=20.0, help="seconds per sample")
    parser.add_argument("--speed", type=float, default=10.0, help="simulated bench speed-up")
    arguments = parser.parse_args()
    with tempfile.TemporaryDirectory(prefix="turncal-bench-") as folder:
        process, base, key = start_service(Path(folder), arguments.speed)
        try:
            asyncio.run(measure(base, key, arguments.rate, arguments.duration))
        finally:
            process.terminate()
            process.wait(30)


if __name__ == "__main__":
    main()
