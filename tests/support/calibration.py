"""Run a calibration on the simulated bench and compare it with the recorded truth."""

import asyncio
from collections.abc import Sequence

import numpy as np

from turncal.service.plans.design import accept_plan
from turncal.service.plans.search_path import load_profile
from turncal.service.plans.station_file import StationConfig
from turncal.service.station.connections import build_drivers
from turncal.service.station.runner import RunContext, RunResult, execute_run
from turncal.service.station.simulated_bench import bench_truths
from turncal.service.store import Store
from turncal.service.store.runs import SlotRequest


def calibrate(
    station: StationConfig, store: Store, serials: Sequence[str], profiles: Sequence[str]
) -> tuple[RunResult, dict[int, dict[str, float]]]:
    requests = [SlotRequest(slot, serial, "LOT-T", "P-1") for slot, serial in enumerate(serials, 1)]
    drivers = build_drivers(station, {r.slot: r.serial for r in requests})
    plan = accept_plan([load_profile(p) for p in profiles], station)
    result = asyncio.run(execute_run(RunContext(station, drivers, store), requests, plan))
    assert drivers.bench is not None
    return result, bench_truths(drivers.bench, store, result.run_id)


def normalised_errors(result: RunResult, truths: dict[int, dict[str, float]]) -> np.ndarray:
    """(estimate - true) / sigma for every parameter of every unit."""
    return np.array(
        [
            (value.estimate - truths[slot][name]) / value.sigma
            for slot, record in result.calibrations.items()
            for name, value in record.params.items()
        ]
    )
