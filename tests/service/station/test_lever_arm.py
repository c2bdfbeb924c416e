"""A slot's lever arm that the station file has wrong: estimated in the samples mode."""

import asyncio

import numpy as np
import pytest

from tests.support.calibration import normalised_errors, resolved
from tests.support.stations import sim_station
from turncal.service.plans.acceptance import accept_plan
from turncal.service.plans.search_path import load_profile
from turncal.service.station.connections import build_drivers
from turncal.service.station.runner import RunContext, execute_run
from turncal.service.station.simulated_bench import bench_truths
from turncal.service.store import Store
from turncal.service.store.runs import SlotRequest

pytestmark = pytest.mark.system  # whole calibrations, processes or the browser

LEVER_ARMS_M = np.array([[0.03, -0.02, 0.05], [-0.04, 0.01, 0.02]])
"""Where the simulated units really sit (body frame); the station file says zero."""


def test_a_lever_arm_the_station_file_does_not_know_is_estimated(store: Store) -> None:
    """accel-24 + gyro-quick, two units at 100x that sit centimetres off the rotation
    centre. The windows mode uses no rotating specific force, so it does not notice; the
    samples mode uses every accelerometer sample of the rate windows, estimates each
    slot's lever-arm error with them, and stays within 4 sigma of the truth."""
    station = sim_station(2, speed=100.0, seed=7)
    slots = [
        slot.model_copy(update={"lever_arm_m": list(lever)})
        for slot, lever in zip(station.slot, LEVER_ARMS_M, strict=True)
    ]
    bench_station = station.model_copy(update={"slot": slots})
    requests = [SlotRequest(1, "0388C001", "LOT-T", ""), SlotRequest(2, "0388C002", "LOT-T", "")]
    drivers = build_drivers(bench_station, {r.slot: r.serial for r in requests})
    plan = accept_plan([load_profile(p) for p in ("accel-24", "gyro-quick")], station, None)
    result = asyncio.run(execute_run(RunContext(station, drivers, store), requests, plan))
    assert drivers.bench is not None
    truths = bench_truths(drivers.bench, store, result.run_id)
    samples = resolved(store, result, "samples")
    for solved in (result, samples):
        errors = normalised_errors(solved, truths)
        print(f"{solved.calibrations[1].solver_mode}: worst {np.max(np.abs(errors)):.2f}")
        assert len(errors) == 48 and np.max(np.abs(errors)) < 4.0, np.round(errors, 1)
    assert all(not record.lever_arm_error for record in result.calibrations.values())
    for slot, record in samples.calibrations.items():
        stored = store.calibration(record.serial, record.version)
        assert stored.lever_arm_error == record.lever_arm_error
        for axis, true in zip("xyz", LEVER_ARMS_M[slot - 1], strict=True):
            estimate = record.lever_arm_error[f"accel.lever_arm_error.{axis}"]
            error = (estimate.estimate - true) / estimate.sigma
            print(f"slot {slot} lever arm {axis}: {estimate.estimate * 1e3:.3f} mm, {error:+.2f}")
            assert abs(error) < 4.0 and estimate.sigma < 1e-3
