"""Benchmark of the demo profile on the simulated bench (prints figures; not a test).

Figures: wall time, simulated time, samples ingested per second of wall time,
and the sequencer's overhead: (run time - sum of dwell windows) / run time,
with run time on the simulated clock.
"""

from __future__ import annotations

import argparse
import asyncio
import statistics
import tempfile
import time
from pathlib import Path

from turncal.service.sim.demo import DEMO_PROFILES, run_demo
from turncal.service.store import Store


async def one_run(speed: float, profiles: tuple[str, ...]) -> dict[str, float]:
    with tempfile.TemporaryDirectory() as folder:
        store = Store.open(Path(folder) / "bench.sqlite")
        started = time.monotonic()
        result, _ = await run_demo(store, None, speed, profiles=profiles)
        wall = time.monotonic() - started
        store.close()
    simulated = wall * speed
    return {
        "wall_s": wall,
        "simulated_s": simulated,
        "samples_per_s": result.samples / wall,
        "overhead": (simulated - result.dwell_s) / simulated,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--speed", type=float, default=100.0)
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--profiles", nargs="*", default=list(DEMO_PROFILES))
    arguments = parser.parse_args()
    runs = [
        asyncio.run(one_run(arguments.speed, tuple(arguments.profiles)))
        for _ in range(arguments.repeat)
    ]
    plan = " + ".join(arguments.profiles)
    print(f"demo profiles {plan}, 2 slots at 100 Hz, speed {arguments.speed:g}x")
    for key, unit in (
        ("wall_s", "s"),
        ("simulated_s", "s"),
        ("samples_per_s", "/s"),
        ("overhead", ""),
    ):
        values = [r[key] for r in runs]
        spread = f"(min {min(values):.3f}, max {max(values):.3f})"
        print(f"  {key:<14} median {statistics.median(values):12.3f} {unit}  {spread}")


if __name__ == "__main__":
    main()
