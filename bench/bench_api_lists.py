"""Listing speed of the station service's paged lists (prints figures; not a test).

Starts ``turncal serve`` on the simulated bench, fills its store directly with
``--runs`` completed runs of two units each (windows and a calibration per unit),
then times, median of ``--repeat``:

- ``GET /api/v1/runs?limit=1000``: one page of 1,000 runs;
- every run, 100 per page, following the ``Link: rel="next"`` headers;
- every unit, 1,000 per page.
"""

from __future__ import annotations

import argparse
import re
import statistics
import tempfile
import time
from pathlib import Path

import httpx
from bench_api import start_service

from turncal.service.calibration.records import CalibrationRecord, ParameterEstimate, WindowRecord
from turncal.service.plans.parts import PARAMETER_NAMES
from turncal.service.plans.search_path import SearchPath
from turncal.service.store import Store
from turncal.service.store.runs import ProfileRef, RunRequest, SlotRequest

NEXT = re.compile(r'<([^>]+)>; rel="next"')
ACCEL_24 = SearchPath.of().profile("accel-24")  # the runs' profile as shipped, hash and all
PROFILES = [ProfileRef("accel-24", ACCEL_24.hash)]
WINDOWS_PER_SLOT = 10


def window(run_id: int, slot: int, sequence: int) -> WindowRecord:
    zero = (0.0, 0.0, 0.0)
    return WindowRecord(
        run_id=run_id,
        slot=slot,
        sequence=sequence,
        profile="accel-24",
        step_index=sequence,
        kind="static",
        sample_count=1000,
        duration_s=10.0,
        measured_specific_force=(0.0, 0.0, 9.8),
        measured_angular_rate=zero,
        specific_force_std=zero,
        angular_rate_std=zero,
        specific_force_standard_error=zero,
        angular_rate_standard_error=zero,
        reference_specific_force=(0.0, 0.0, 9.8),
        reference_angular_rate=zero,
        reference_rate_sigma=zero,
        start_position_deg=zero,
        mean_rate_deg_s=zero,
        temperature_c=25.0,
        time_offset_s=0.0,
        time_offset_sigma_s=0.0,
        rejected_frames=0,
        lost_samples=0,
    )


def calibration(serial: str, run_id: int, window_ids: list[int]) -> CalibrationRecord:
    params = {name: ParameterEstimate(0.0, 1e-5) for name in PARAMETER_NAMES}
    return CalibrationRecord(
        serial=serial,
        version=0,
        run_id=run_id,
        solver_version="bench",
        profile_hash="0" * 64,
        params=params,
        residual_rms={"accel": 1e-3, "gyro": 1e-5},
        condition={"accel": 2.0, "gyro": 2.0},
        window_ids=window_ids,
    )


def fill(store: Store, station: str, runs: int) -> None:
    for number in range(runs):
        serials = [f"B{number:05d}-{slot}" for slot in (1, 2)]
        for serial in serials:
            store.add_unit(serial, "BENCH", f"L-{number // 100}")
        slots = [
            SlotRequest(n + 1, s, f"L-{number // 100}", "BENCH") for n, s in enumerate(serials)
        ]
        request = RunRequest(tuple(slots), ("accel-24",), f"L-{number // 100}", "BENCH")
        run_id = store.create_run(station, PROFILES, ACCEL_24.hash, {}, slots, request)
        store.set_run_status(run_id, "running")
        for slot, serial in enumerate(serials, start=1):
            ids = store.add_windows([window(run_id, slot, n) for n in range(WINDOWS_PER_SLOT)])
            store.add_calibration(calibration(serial, run_id, ids))
        store.set_run_status(run_id, "completed")


def timed(client: httpx.Client, path: str, params: dict[str, int]) -> tuple[float, int]:
    """Seconds to fetch every page of a list, and how many items it had."""
    started = time.perf_counter()
    items = 0
    response = client.get(path, params=params)
    while True:
        response.raise_for_status()
        items += len(response.json())
        found = NEXT.search(response.headers.get("link", ""))
        if found is None:
            return time.perf_counter() - started, items
        response = client.get(found.group(1))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--runs", type=int, default=1000, help="runs to fill the store with")
    parser.add_argument("--repeat", type=int, default=7, help="timings per figure")
    arguments = parser.parse_args()
    with tempfile.TemporaryDirectory(prefix="turncal-bench-") as folder:
        process, base, key = start_service(Path(folder), 10.0)
        try:
            headers = {"Authorization": f"Bearer {key}"}
            with httpx.Client(base_url=base, headers=headers, timeout=120.0) as client:
                station = client.get("/api/v1/health").json()["station"]
                store = Store.open(Path(folder) / "bench.sqlite")
                try:
                    filling = time.perf_counter()
                    fill(store, station, arguments.runs)
                    print(f"filled {arguments.runs} runs in {time.perf_counter() - filling:.1f} s")
                finally:
                    store.close()
                figures = {
                    "GET /runs?limit=1000": ("/api/v1/runs", {"limit": 1000}),
                    "every run, 100 a page": ("/api/v1/runs", {"limit": 100}),
                    "every unit, 1000 a page": ("/api/v1/units", {"limit": 1000}),
                }
                for label, (path, params) in figures.items():
                    times = [timed(client, path, params) for _ in range(arguments.repeat)]
                    seconds = statistics.median(t for t, _ in times)
                    print(f"  {label:<24} {times[0][1]:5d} items  median {seconds * 1e3:8.1f} ms")
        finally:
            process.terminate()
            process.wait(30)


if __name__ == "__main__":
    main()
