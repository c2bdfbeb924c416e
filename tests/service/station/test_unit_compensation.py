"""A calibration written into a VectorNav unit and verified on the table, over the wire.

The simulated VN-100 keeps its compensation registers and corrects its packets with
them, so every step here is seen in the unit's own output: the calibration runs on
the raw sensor although the unit arrives with a factory correction, the correction
is back after the run, the written calibration is saved and read back, and the
verification run finds K = I and b = 0 (and fails a unit that lost the write)."""

import asyncio

import numpy as np
import pytest

from tests.support.calibration import assert_within_4_sigma
from turncal.drivers.imu.compensation import Compensation
from turncal.drivers.sim.compensation_memory import CompensationMemory, as_float32
from turncal.drivers.sim.faults import Faults
from turncal.drivers.sim.servers import ImuFormat, SimServers
from turncal.service.plans.acceptance import accept_plan
from turncal.service.plans.search_path import load_profile
from turncal.service.sim.simulator import wire_station
from turncal.service.station.connections import build_drivers
from turncal.service.station.runner import RunContext, RunResult, execute_run
from turncal.service.station.simulated_bench import bench_truths, build_bench
from turncal.service.station.unit_compensation import (
    CompensationRefused,
    WriteReport,
    compensation_of,
)
from turncal.service.station.write_unit import VERIFY_PROFILE, write_approved
from turncal.service.store import Store
from turncal.service.store.runs import RunRequest, SlotRequest

pytestmark = pytest.mark.system  # whole calibrations over the wire
SERIALS = {1: "0100012345", 2: "0388A1F2"}
FORMATS: dict[int, ImuFormat] = {1: "vectornav", 2: "xsens"}
SPEED = 50.0
FACTORY = {
    "accel": Compensation.of_values([1.01, 0.002, 0, -0.003, 0.99, 0, 0, 0.001, 1.0, 0.1, -0.2, 0]),
    "gyro": Compensation.of_values([0.98, 0, 0.004, 0, 1.02, 0, 0.002, 0, 1.0, 0.001, 0, -0.002]),
}


def test_a_written_calibration_is_saved_read_back_and_verified(store: Store) -> None:
    bench = build_bench(wire_station(SPEED, FORMATS), SERIALS)
    memory = CompensationMemory(FACTORY)

    async def go() -> tuple[RunResult, WriteReport, RunResult, RunResult, str]:
        servers = SimServers(bench, Faults(), formats=FORMATS)
        servers.compensation[1] = memory
        urls = await servers.start()
        config = wire_station(SPEED, FORMATS, urls)
        drivers = build_drivers(config, SERIALS)
        context = RunContext(config, drivers, store)
        try:
            calibration = await execute_run(
                context,
                [SlotRequest(1, SERIALS[1], "L", "P")],
                accept_plan([load_profile("rapid")], config),
            )
            assert memory.active == {t: as_float32(c) for t, c in FACTORY.items()}
            with pytest.raises(CompensationRefused, match="v1 is pending"):
                await write_approved(
                    drivers.imus[1], "vectornav", store, 1, SERIALS[1], None, "qa", 1
                )
            store.review_calibration(SERIALS[1], 1, "approve", "qa")
            imu = drivers.imus[1]
            await imu.connect()
            report = await write_approved(imu, "vectornav", store, 1, SERIALS[1], None, "qa", 1.0)
            await imu.close()
            verified = await verification(context, 1)
            memory.power_cycle()  # saved: the unit keeps the calibration
            memory.active = {t: Compensation.identity() for t in FACTORY}  # ... or lost it
            lost = await verification(context, 1)
            xsens = drivers.imus[2]
            await xsens.connect()
            with pytest.raises(CompensationRefused) as refused:
                await write_approved(xsens, "xsens", store, 2, SERIALS[2], None, "qa", 1.0)
            await xsens.close()
            return calibration, report, verified, lost, str(refused.value)
        finally:
            await servers.stop()

    calibration, report, verified, lost, refusal = asyncio.run(go())
    # calibrated on the raw sensor, not on top of the factory correction
    assert_within_4_sigma(calibration, bench_truths(bench, store, calibration.run_id))
    (found,) = [e["data"] for e in store.events(calibration.run_id) if e["kind"] == "compensation"]
    assert np.allclose(found["found"]["accel"], FACTORY["accel"].values, rtol=1e-6)
    record = store.calibration(SERIALS[1], 1)
    expected = compensation_of(record)
    for triad in FACTORY:
        assert memory.saved[triad].largest_difference(expected[triad]) < 1e-6
    assert report.readback_difference < 1e-6
    assert report.previous["gyro"].largest_difference(FACTORY["gyro"]) < 1e-6
    writes = [entry for entry in store.audit(limit=100) if entry["method"] == "WRITE"]
    purposes = sorted(entry["detail"]["purpose"] for entry in writes)
    assert (
        purposes
        == ["calibration v1"] * 2
        + ["identity while calibrating"] * 2
        + ["restored after calibrating"] * 2
    ), purposes
    assert all(e["detail"]["version"] == 1 for e in writes if e["detail"]["purpose"][0] == "c")

    (check,) = verified.verifications.values()
    worst = check.parameters[check.worst]
    normalised = [p.normalised for p in check.parameters.values()]
    print(check.summary(), f"; std of the 24 normalised errors {np.std(normalised):.2f}")
    assert check.passed and verified.failed_slots == {}, check.summary()
    assert abs(worst.normalised) <= 4.0
    assert store.run_calibrations(verified.run_id) == []  # a check is not a version

    (not_in_effect,) = lost.verifications.values()
    print(not_in_effect.summary())
    assert not not_in_effect.passed
    assert abs(not_in_effect.parameters[not_in_effect.worst].normalised) > 100
    assert "NOT in effect" in lost.failed_slots[1]
    assert "xsens unit takes no user calibration" in refusal


async def verification(context: RunContext, slot: int) -> RunResult:
    """The verification run of the unit in ``slot`` (the ``verify`` profile)."""
    serial = SERIALS[slot]
    request = SlotRequest(slot, serial, "L", "P")
    run = RunRequest((request,), (VERIFY_PROFILE,), "L", "P", verify=True)
    plan = accept_plan([load_profile(VERIFY_PROFILE)], context.station)
    try:
        return await execute_run(context, [request], plan, request=run)
    except Exception as error:  # a failed check fails the run: its result is in the journal
        raise AssertionError(error) from error
