"""A calibration at a chamber temperature: set point, soak on the units' own temperature,
and the parameters the units have there.

The simulated Watlow F4T and the units (Xsens over TCP, ACL table) are served by
``turncal sim``'s servers in this process; each unit's b and K are third-order
polynomials of its own temperature (``[sim] thermal = "polynomial"``). The
chamber's lags are shortened (air 20 s, units 60 s) so that a soak takes minutes
of simulated time, not hours.
"""

import asyncio
import dataclasses

import numpy as np
import pytest

from tests.support.calibration import normalised_errors
from turncal.drivers.sim.imu_model import parameter_truth
from turncal.drivers.sim.servers import ImuFormat, SimServers
from turncal.service.plans.acceptance import PlanRefused, accept_plan
from turncal.service.plans.profiles import Profile, Soak, Temperature
from turncal.service.plans.search_path import load_profile
from turncal.service.plans.station_file import ChamberConfig, SimChamberConfig, StationConfig
from turncal.service.sim.simulator import wire_station
from turncal.service.station.connections import build_drivers
from turncal.service.station.runner import (
    RunContext,
    RunError,
    RunResult,
    execute_run,
    queue_run,
    run_on_links,
)
from turncal.service.station.simulated_bench import bench_truths, build_bench
from turncal.service.store import Store
from turncal.service.store.runs import SlotRequest

pytestmark = pytest.mark.system  # whole calibrations over the wire
SERIALS = {1: "0388A1F2", 2: "0388A1F3"}
FORMATS: dict[int, ImuFormat] = {1: "xsens", 2: "xsens"}
SPEED = 50.0
SOAK = Soak(max_rate_c_per_min=0.05, hold_s=120.0, timeout_s=3000.0)
SELF_HEATING_C = 3.0


def station(urls: dict[str, object] | None = None, chamber: bool = True) -> StationConfig:
    base = wire_station(SPEED, FORMATS, urls)
    simulated = SimChamberConfig(air_tau_s=20.0, unit_tau_s=60.0, self_heating_c=SELF_HEATING_C)
    sim = base.sim.model_copy(update={"chamber": simulated, "thermal": "polynomial"})
    url = str(urls["chamber"]) if urls else "socket://127.0.0.1:0"
    config = ChamberConfig(url=url, poll_interval_s=0.2, timeout_s=0.5) if chamber else None
    return base.model_copy(update={"sim": sim, "chamber": config})


def at(set_point_c: float, name: str) -> Profile:
    return dataclasses.replace(load_profile(name), temperature=Temperature(set_point_c, None, SOAK))


def calibrate_at(store: Store, set_point_c: float) -> tuple[RunResult, SimServers]:
    bench = build_bench(station(), SERIALS)
    plan = [at(set_point_c, "accel-24"), load_profile("gyro-quick")]

    async def go() -> tuple[RunResult, SimServers]:
        servers = SimServers(bench, formats=FORMATS)
        urls = await servers.start()
        config = station(dict(urls))
        drivers = build_drivers(config, SERIALS)
        try:
            result = await execute_run(
                RunContext(config, drivers, store),
                [SlotRequest(slot, serial, "L", "P") for slot, serial in SERIALS.items()],
                accept_plan(plan, config),
            )
        finally:
            await servers.stop()
        return result, servers

    return asyncio.run(go())


@pytest.mark.parametrize("set_point_c", [-20.0, 60.0])
def test_a_run_at_a_set_point_calibrates_the_units_as_they_are_there(
    store: Store, set_point_c: float
) -> None:
    result, servers = calibrate_at(store, set_point_c)
    bench = servers.bench
    events = [e["data"] for e in store.events(result.run_id) if e["kind"] == "soak"]
    assert len(events) == 1
    soak = events[0]
    assert soak["set_point_c"] == set_point_c and soak["profile"] == "accel-24"
    truths = bench_truths(bench, store, result.run_id)
    at_reference = normalised_errors(result, truths)
    for slot in SERIALS:
        windows = store.windows(result.run_id, slot=slot)
        temperatures = np.array([w.temperature_c for w in windows])
        # soaked: every window near the set point plus the unit's own heat, and steady
        assert np.all(np.abs(temperatures - set_point_c - SELF_HEATING_C) < 0.6)
        assert np.ptp(temperatures) < 0.5
        truth = bench.truth(slot)
        warm = parameter_truth(truth, float(temperatures.mean()))
        reference = parameter_truth(truth)
        # the walk the windows saw stays in the truth; the temperature moves it further
        truths[slot] = {name: truths[slot][name] + warm[name] - reference[name] for name in warm}
    errors = normalised_errors(result, truths)
    assert np.max(np.abs(at_reference)) > 20.0  # the temperature matters far beyond the sigma
    print(f"at {set_point_c:g} degC: worst |error|/sigma {np.max(np.abs(errors)):.2f}")
    names = [f"{s}:{n}" for s, r in result.calibrations.items() for n in r.params]
    worst = names[int(np.argmax(np.abs(errors)))]
    assert np.max(np.abs(errors)) < 4.0, (worst, np.round(errors, 1))


def test_a_run_resumed_inside_a_profile_at_a_set_point_soaks_again(store: Store) -> None:
    """The first 20 steps taken as done (a resumed run): the chamber is set and the units
    soaked before step 21, and its windows are at the set point. (Four static windows
    cannot calibrate the accelerometer, so the run itself fails at the solve.)"""
    bench = build_bench(station(), SERIALS)
    plan = [at(40.0, "accel-24"), load_profile("gyro-quick")]

    async def go() -> int:
        servers = SimServers(bench, formats=FORMATS)
        urls = await servers.start()
        config = station(dict(urls))
        context = RunContext(config, build_drivers(config, SERIALS), store)
        requests = [SlotRequest(slot, serial, "L", "P") for slot, serial in SERIALS.items()]
        checked = accept_plan(plan, config)
        run_id = queue_run(context, requests, checked)
        try:
            with pytest.raises(RunError, match="no unit calibrated"):
                await run_on_links(context, run_id, checked, skip_steps=20)
        finally:
            await servers.stop()
        return run_id

    run_id = asyncio.run(go())
    soaks = [e["data"] for e in store.events(run_id) if e["kind"] == "soak"]
    assert [soak["set_point_c"] for soak in soaks] == [40.0]
    static = [w for w in store.windows(run_id, slot=1) if w.kind == "static"]
    assert [w.step_index for w in static] == [21, 22, 23, 24]
    assert all(abs(w.temperature_c - 40.0 - SELF_HEATING_C) < 0.6 for w in static)


def test_a_set_point_needs_a_chamber_inside_its_limits_and_one_per_run() -> None:
    with pytest.raises(PlanRefused, match="accel-24 sets 60 degC: the station has no"):
        accept_plan([at(60.0, "accel-24"), load_profile("gyro-quick")], station(chamber=False))
    with pytest.raises(PlanRefused, match=r"sets 120 degC, outside the chamber's \[-45, 90\]"):
        accept_plan([at(120.0, "accel-24"), load_profile("gyro-quick")], station())
    with pytest.raises(PlanRefused, match="one set point per run, got accel-24 at 60 degC"):
        accept_plan([at(60.0, "accel-24"), at(-20.0, "gyro-quick")], station())
