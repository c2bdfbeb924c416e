"""Run a calibration on the simulated bench and compare it with the recorded truth."""

import asyncio
import dataclasses
from collections.abc import Sequence

import numpy as np

from turncal.service.calibration.records import SolverMode
from turncal.service.plans.acceptance import accept_plan
from turncal.service.plans.search_path import SearchPath, load_profile
from turncal.service.plans.station_file import StationConfig
from turncal.service.station.connections import build_drivers
from turncal.service.station.runner import RunContext, RunResult, execute_run, solve_run
from turncal.service.station.simulated_bench import bench_truths
from turncal.service.store import Store
from turncal.service.store.runs import SlotRequest


def calibrate(
    station: StationConfig,
    store: Store,
    serials: Sequence[str],
    profiles: Sequence[str],
    part: str = "",
) -> tuple[RunResult, dict[int, dict[str, float]]]:
    """Calibrate ``serials`` in slots 1.. on the in-process bench; with ``part``, the shipped
    limits file of that part gives the stated noise and the verdict."""
    requests = [SlotRequest(slot, serial, "LOT-T", part) for slot, serial in enumerate(serials, 1)]
    drivers = build_drivers(station, {r.slot: r.serial for r in requests})
    parts = SearchPath.of(environ={}).part if part else None
    plan = accept_plan([load_profile(p) for p in profiles], station, parts(part) if parts else None)
    context = RunContext(station, drivers, store, parts=parts)
    result = asyncio.run(execute_run(context, requests, plan))
    assert drivers.bench is not None
    return result, bench_truths(drivers.bench, store, result.run_id)


def resolved(store: Store, result: RunResult, mode: SolverMode, part: str = "") -> RunResult:
    """The run solved again from its stored windows in ``mode`` (new versions), as a result."""
    parts = SearchPath.of(environ={}).part if part else None
    calibrations = solve_run(store, result.run_id, parts, mode)
    return dataclasses.replace(result, calibrations=calibrations)


def normalised_errors(result: RunResult, truths: dict[int, dict[str, float]]) -> np.ndarray:
    """(estimate - true) / sigma for every parameter of every unit."""
    return np.array(
        [
            (value.estimate - truths[slot][name]) / value.sigma
            for slot, record in result.calibrations.items()
            for name, value in record.params.items()
        ]
    )


def assert_within_4_sigma(result: RunResult, truths: dict[int, dict[str, float]]) -> None:
    """Every parameter of every unit of ``result`` within 4 sigma of its truth; the worst
    is printed (``pytest -rP`` shows it: the fault matrix's figures)."""
    errors = normalised_errors(result, truths)
    assert len(errors) == 24 * len(result.calibrations), len(errors)
    print(f"worst |error|/sigma {np.max(np.abs(errors)):.2f} over {len(errors)} parameters")
    assert np.max(np.abs(errors)) < 4.0, np.round(errors, 1)
