"""Run a calibration on the simulated bench and compare it with the recorded truth."""

import asyncio
from collections.abc import Sequence

import numpy as np

from turncal.service.plans.profiles import load_profile
from turncal.service.plans.station_file import StationConfig
from turncal.service.station.runner import RunResult, SlotRequest, execute_run
from turncal.service.station.simulated_bench import bench_truths, build_bench
from turncal.service.store import Store


def calibrate(
    station: StationConfig, store: Store, serials: Sequence[str], profiles: Sequence[str]
) -> tuple[RunResult, dict[int, dict[str, float]]]:
    requests = [SlotRequest(slot, serial, "LOT-T", "P-1") for slot, serial in enumerate(serials, 1)]
    bench = build_bench(station, {r.slot: r.serial for r in requests})
    result = asyncio.run(
        execute_run(
            station,
            store,
            bench.turntable(),
            {slot: bench.imu(slot) for slot in bench.slots},
            requests,
            [load_profile(p) for p in profiles],
        )
    )
    return result, bench_truths(bench, store, result.run_id)


def normalised_errors(result: RunResult, truths: dict[int, dict[str, float]]) -> np.ndarray:
    """(estimate - true) / sigma for every parameter of every unit."""
    return np.array(
        [
            (value.estimate - truths[slot][name]) / value.sigma
            for slot, record in result.calibrations.items()
            for name, value in record.params.items()
        ]
    )
