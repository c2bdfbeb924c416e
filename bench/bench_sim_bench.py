"""Benchmark of the in-process simulated bench (prints figures; not a test).

Two figures. The cost of the IMU simulator's physics per sample (attitudes on a
differencing stencil, noise, bias walk), median over repeats, for blocks of
the sizes a reader takes. And, for one calibration (accel-24 + gyro-quick, two
slots) at the tests' speed of 200x real time, how late the IMU blocks reached
the sequencer: percentiles of each block's arrival after its last sample was
due (host ms; at 200x, 1 ms is 0.2 s of sample clock; measured from the lower
envelope of the arrivals, so the IMU clock's drift is out) and the share of
blocks cut at the simulator's 2 s cap, which is what a reader that fell behind
gets. The figures of the simulator before its attitudes were plain numpy came
from this script run on the ``drivers/sim/imu_model.py`` of that time.
"""

from __future__ import annotations

import argparse
import asyncio
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np

from turncal.drivers.imu import Imu, ImuInfo, SampleBlock
from turncal.drivers.sim.bench import MAX_BLOCK_S, SimBench
from turncal.drivers.sim.imu_model import ImuSimulator, ImuTruth, Site
from turncal.service.calibration.timing import fit_clock
from turncal.service.plans.profiles import load_profile
from turncal.service.plans.station_file import default_sim_station
from turncal.service.station.runner import SlotRequest, execute_run
from turncal.service.station.simulated_bench import build_bench
from turncal.service.store import Store

SPEED = 200.0
RATE_HZ = 100.0


def physics_cost_us(block: int, repeats: int) -> float:
    """Median microseconds per sample of ``ImuSimulator.outputs`` on ``block``-sample blocks."""
    site = Site(44.82, 9.806)
    bench = SimBench(site, speed=SPEED)
    for axis, rate in zip(bench.axes, (200.0, 14.1, 5.8), strict=True):
        axis.command_rate(0.0, rate)
    unit = ImuSimulator(ImuTruth.random(1, "BENCH"), site, bench.geometry, np.random.default_rng(1))
    times = []
    for k in range(repeats):
        t = 10.0 + (k * block + np.arange(block)) / RATE_HZ
        started = time.perf_counter()
        unit.outputs(t, bench.gimbal_deg, RATE_HZ)
        times.append((time.perf_counter() - started) / block * 1e6)
    return statistics.median(times)


class LoggedImu:
    """An IMU link that notes, for every block it delivers, its last sample time, the
    host time it was received and its size."""

    def __init__(self, link: Imu, arrivals: list[tuple[float, float, int]]) -> None:
        self._link = link
        self._arrivals = arrivals

    async def connect(self) -> None:
        await self._link.connect()

    async def identify(self) -> ImuInfo:
        return await self._link.identify()

    async def start(self, rate_hz: float) -> None:
        await self._link.start(rate_hz)

    async def read_block(self, timeout_s: float) -> SampleBlock:
        block = await self._link.read_block(timeout_s)
        if len(block):
            last = (float(block.sample_time_s[-1]), float(block.host_time_s[-1]), len(block))
            self._arrivals.append(last)
        return block

    async def stop(self) -> None:
        await self._link.stop()

    async def close(self) -> None:
        await self._link.close()


def arrival_latencies(seed: int) -> tuple[np.ndarray, np.ndarray]:
    """(arrival lateness of every block, host s; its sample count) over one calibration."""
    station = default_sim_station(2)
    station = station.model_copy(
        update={"sim": station.sim.model_copy(update={"speed": SPEED, "seed": seed})}
    )
    requests = [SlotRequest(slot, f"BE0000{slot:02d}", "BENCH", "P-1") for slot in (1, 2)]
    bench = build_bench(station, {r.slot: r.serial for r in requests})
    profiles = [load_profile(name) for name in ("accel-24", "gyro-quick")]
    arrivals: dict[int, list[tuple[float, float, int]]] = {slot: [] for slot in bench.slots}
    imus: dict[int, Imu] = {
        slot: LoggedImu(bench.imu(slot), arrivals[slot]) for slot in bench.slots
    }
    with tempfile.TemporaryDirectory() as folder:
        store = Store.open(Path(folder) / "bench.sqlite")
        asyncio.run(execute_run(station, store, bench.turntable(), imus, requests, profiles))
        store.close()
    lateness, sizes = [], []
    for rows in (np.array(entries) for entries in arrivals.values()):
        clock = fit_clock(rows[:, 0], rows[:, 1])  # the envelope: the IMU clock's ppm out
        lateness.append(rows[:, 1] - (clock.intercept_s + clock.slope * rows[:, 0]))
        sizes.append(rows[:, 2])
    return np.concatenate(lateness), np.concatenate(sizes)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=200)
    parser.add_argument("--seed", type=int, default=1)
    args = parser.parse_args()
    for block in (11, 100, 200):
        cost = physics_cost_us(block, args.repeats)
        print(
            f"IMU physics, blocks of {block:3d} samples: {cost:6.1f} us per sample, "
            f"{cost * block / 1000:5.2f} ms per block (median)"
        )
    lateness, sizes = arrival_latencies(args.seed)
    p50, p90, p99, worst = 1e3 * np.percentile(lateness, [50, 90, 99, 100])
    capped = float(np.mean(sizes >= MAX_BLOCK_S * RATE_HZ))
    print(
        f"block arrivals at {SPEED:.0f}x, {len(sizes)} blocks: late by p50 {p50:.1f} ms, "
        f"p90 {p90:.1f} ms, p99 {p99:.1f} ms, worst {worst:.1f} ms (host); "
        f"median block {np.median(sizes):.0f} samples, {capped:.1%} cut at the cap"
    )


if __name__ == "__main__":
    main()
