"""Listing speed of the station service's paged lists (prints figures; not a test).

Starts ``turncal serve`` on the simulated bench, fills its store directly with
``--runs`` completed runs of two units each (windows and a calibration per unit),
then times, median of ``--repeat``. The first ``TEMPLATE_RUNS`` runs go through
the store; the others are copies of their rows with new ids, serials and lots,
inserted in large transactions (a store write a run takes about 80 ms: 100,000
runs would take two hours). Timed:

- ``GET /api/v1/runs?limit=1000``: the first page of 1,000 runs;
- the first 11 pages of 1,000 runs, following the ``Link: rel="next"`` headers;
- every run, 1,000 and 100 per page;
- every unit, 1,000 per page.
"""

from __future__ import annotations

import argparse
import re
import statistics
import tempfile
import time
from pathlib import Path
from typing import Any

import httpx
from bench_api import start_service
from sqlalchemy import create_engine, insert, select

from turncal.service.calibration.records import CalibrationRecord, ParameterEstimate, WindowRecord
from turncal.service.plans.parts import PARAMETER_NAMES
from turncal.service.plans.search_path import SearchPath
from turncal.service.store import Store
from turncal.service.store.runs import ProfileRef, RunRequest, SlotRequest
from turncal.service.store.schema import (
    active_calibrations,
    calibrations,
    run_slots,
    units,
    windows,
)
from turncal.service.store.schema import runs as runs_table

NEXT = re.compile(r'<([^>]+)>; rel="next"')
ACCEL_24 = SearchPath.of().profile("accel-24")  # the runs' profile as shipped, hash and all
PROFILES = [ProfileRef("accel-24", ACCEL_24.hash)]
WINDOWS_PER_SLOT = 10
TEMPLATE_RUNS = 10
BATCH_RUNS = 5000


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


def copy_runs(database: Path, first: int, runs: int) -> None:
    """Runs ``first`` .. ``runs - 1`` as copies of the rows of run 1 (ids from 1)."""
    engine = create_engine(f"sqlite:///{database}")
    tables = (units, runs_table, run_slots, windows, calibrations, active_calibrations)
    with engine.begin() as conn:
        template = {
            table.name: [dict(row) for row in conn.execute(select(table)).mappings()]
            for table in tables
        }
        window_id = max(row["id"] for row in template["windows"])
        calibration_id = max(row["id"] for row in template["calibrations"])
    run_rows = [row for row in template["runs"] if row["id"] == 1]
    slot_rows = [row for row in template["run_slots"] if row["run_id"] == 1]
    window_rows = [row for row in template["windows"] if row["run_id"] == 1]
    calibration_rows = [row for row in template["calibrations"] if row["run_id"] == 1]
    for start in range(first, runs, BATCH_RUNS):
        batch: dict[str, list[dict[str, Any]]] = {table.name: [] for table in tables}
        for number in range(start, min(start + BATCH_RUNS, runs)):
            run_id, lot = number + 1, f"L-{number // 100}"
            serial = {row["slot"]: f"B{number:06d}-{row['slot']}" for row in slot_rows}
            batch["runs"] += [row | {"id": run_id} for row in run_rows]
            for row in slot_rows:
                batch["units"].append(
                    {
                        "serial": serial[row["slot"]],
                        "part": "BENCH",
                        "lot": lot,
                        "created_at": run_rows[0]["created_at"],
                    }
                )
                batch["run_slots"].append(
                    row | {"run_id": run_id, "serial": serial[row["slot"]], "lot": lot}
                )
            new_ids: dict[int, int] = {}
            for row in window_rows:
                window_id += 1
                new_ids[row["id"]] = window_id
                batch["windows"].append(row | {"id": window_id, "run_id": run_id})
            for row in calibration_rows:
                calibration_id += 1
                slot = next(s["slot"] for s in slot_rows if s["serial"] == row["serial"])
                ids = [new_ids[i] for i in row["window_ids"]]
                batch["calibrations"].append(
                    row
                    | {
                        "id": calibration_id,
                        "run_id": run_id,
                        "serial": serial[slot],
                        "window_ids": ids,
                    }
                )
                batch["active_calibrations"].append(
                    {"serial": serial[slot], "calibration_id": calibration_id}
                )
        with engine.begin() as conn:
            for table in tables:
                conn.execute(insert(table), batch[table.name])
    engine.dispose()


def timed(
    client: httpx.Client, path: str, params: dict[str, int], pages: int | None
) -> tuple[float, int]:
    """Seconds to fetch the first ``pages`` pages of a list (None: every page), and how many
    items they had."""
    started = time.perf_counter()
    items, fetched = 0, 0
    response = client.get(path, params=params)
    while True:
        response.raise_for_status()
        items += len(response.json())
        fetched += 1
        found = NEXT.search(response.headers.get("link", ""))
        if found is None or fetched == pages:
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
                database = Path(folder) / "bench.sqlite"
                store = Store.open(database)
                filling = time.perf_counter()
                try:
                    fill(store, station, min(arguments.runs, TEMPLATE_RUNS))
                finally:
                    store.close()
                copy_runs(database, TEMPLATE_RUNS, arguments.runs)
                print(f"filled {arguments.runs} runs in {time.perf_counter() - filling:.1f} s")
                figures = {
                    "GET /runs?limit=1000": ("/api/v1/runs", {"limit": 1000}, 1),
                    "page 11 of 1000 runs": ("/api/v1/runs", {"limit": 1000}, 11),
                    "every run, 1000 a page": ("/api/v1/runs", {"limit": 1000}, None),
                    "every run, 100 a page": ("/api/v1/runs", {"limit": 100}, None),
                    "every unit, 1000 a page": ("/api/v1/units", {"limit": 1000}, None),
                }
                for label, (path, params, pages) in figures.items():
                    times = [timed(client, path, params, pages) for _ in range(arguments.repeat)]
                    seconds = statistics.median(t for t, _ in times)
                    print(f"  {label:<24} {times[0][1]:5d} items  median {seconds * 1e3:8.1f} ms")
        finally:
            process.terminate()
            process.wait(30)


if __name__ == "__main__":
    main()
