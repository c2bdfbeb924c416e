"""Drive faults mid-window fail the run with the drive's reason; a pause of the drives'
answers is ridden through, and so is a CANopen heartbeat lost once.

The table is three per-axis drives (Modbus AZ, CANopen 402) served in-process by
``FieldbusServers``; the IMUs stream Xsens and VectorNav over TCP. At step 5 the
middle axis's drive faults (an AZ alarm, a CiA 402 EMCY) while a window records.
"""

import asyncio
from collections.abc import Callable

import pytest

from tests.support.calibration import assert_within_4_sigma
from turncal.drivers.sim import SimBench
from turncal.drivers.sim.faults import Faults
from turncal.drivers.sim.fieldbus import FieldbusServers
from turncal.drivers.sim.servers import ImuFormat, SimServers
from turncal.service.plans.acceptance import accept_plan
from turncal.service.plans.search_path import load_profile
from turncal.service.sim.simulator import wire_station
from turncal.service.station.connections import build_drivers
from turncal.service.station.run_control import Progress, RunHooks
from turncal.service.station.runner import RunContext, RunError, RunResult, execute_run
from turncal.service.station.simulated_bench import bench_truths, build_bench
from turncal.service.store import Store
from turncal.service.store.runs import SlotRequest

pytestmark = pytest.mark.system  # whole calibrations, processes or the browser

SERIALS = {1: "0388A1F2", 2: "0100012345"}
FORMATS: dict[int, ImuFormat] = {1: "xsens", 2: "vectornav"}
SPEED = 50.0
OVERLOAD = 0x30
"""AZ alarm code the test injects (overload)."""
MOTOR_BLOCKED = 0x7121
"""CiA 402 EMCY code the test injects (motor blocked)."""

Inject = Callable[[FieldbusServers], None]


def drive_run(
    store: Store,
    driver: str,
    url_of: str,
    react: Callable[[SimBench, FieldbusServers, Faults, Progress], None],
    link_grace_s: float = 0.5,
) -> tuple[SimBench, RunResult | RunError]:
    """accel-24 + gyro-quick on the per-axis drives, ``react`` on every progress event."""
    bench = build_bench(wire_station(SPEED, FORMATS), SERIALS)
    faults = Faults()

    async def go() -> RunResult | RunError:
        servers = SimServers(bench, faults, formats=FORMATS)
        fieldbus = FieldbusServers(bench, faults)
        urls = await servers.start()
        buses = await fieldbus.start()
        config = wire_station(SPEED, FORMATS, urls)
        table = config.turntable.model_copy(
            update={
                "driver": driver,
                "url": buses[url_of],
                "timeout_s": 0.5,
                "link_grace_s": link_grace_s,
            }
        )
        config = config.model_copy(update={"turntable": table})
        drivers = build_drivers(config, SERIALS)
        try:
            return await execute_run(
                RunContext(config, drivers, store),
                [SlotRequest(slot, serial, "L", "P") for slot, serial in SERIALS.items()],
                accept_plan([load_profile("accel-24"), load_profile("gyro-quick")], config),
                RunHooks(progress=lambda progress: react(bench, fieldbus, faults, progress)),
            )
        except RunError as error:
            return error
        finally:
            await fieldbus.stop()
            await servers.stop()

    return bench, asyncio.run(go())


def faulting_run(store: Store, driver: str, url_of: str, inject: Inject) -> RunResult | RunError:
    """``inject`` at step 5 while its window records; every axis must come to rest."""
    injected: list[float] = []

    def react(bench: SimBench, fieldbus: FieldbusServers, _: Faults, progress: Progress) -> None:
        recording = progress.phase == "recording" and progress.window_fraction > 0.3
        if progress.step == 5 and recording and not injected:
            injected.append(bench.now())
            inject(fieldbus)

    bench, result = drive_run(store, driver, url_of, react)
    assert injected, "the fault was never injected"
    after = [c for c in bench.commands if c.sim_time_s > injected[0]]
    stopped = {int(c.args[0]) for c in after if c.name == "drive_stop"}
    assert stopped == {0, 1, 2}, after  # every axis brought to rest
    assert not any(c.name == "drive_position" and c.accepted for c in after), after
    return result


def test_modbus_drives_that_stop_answering_for_a_second_cost_a_window(store: Store) -> None:
    """Every Modbus request unanswered for 1 s mid-window: the run rides through (within
    its 10 s grace), takes the window again and completes within 4 sigma."""
    stalled: list[int] = []

    def react(bench: SimBench, _: FieldbusServers, faults: Faults, progress: Progress) -> None:
        if progress.step == 5 and progress.phase == "recording" and not stalled:
            stalled.append(progress.step)
            faults.stall_table = True
            asyncio.get_running_loop().call_later(1.0, setattr, faults, "stall_table", False)

    bench, result = drive_run(store, "modbus-az", "modbus_tcp", react, link_grace_s=10.0)
    assert isinstance(result, RunResult), result
    (run,) = store.runs()
    assert run.status == "completed" and stalled == [5]
    assert [e for e in store.events(run.id) if e["kind"] == "table-link"]
    assert_within_4_sigma(result, bench_truths(bench, store, run.id))


@pytest.mark.parametrize(
    ("driver", "url_of", "inject", "reason"),
    [
        (
            "modbus-az",
            "modbus_tcp",
            lambda servers: servers.modbus.raise_alarm(1, OVERLOAD),
            "middle axis drive fault",
        ),
        (
            "canopen-402",
            "canopen",
            lambda servers: servers.canopen.raise_emcy(1, MOTOR_BLOCKED),  # type: ignore[union-attr]
            "middle axis drive fault",
        ),
    ],
    ids=["modbus-alarm", "canopen-emcy"],
)
def test_a_drive_fault_stops_the_table_and_fails_the_run(
    store: Store, driver: str, url_of: str, inject: Inject, reason: str
) -> None:
    result = faulting_run(store, driver, url_of, inject)
    assert isinstance(result, RunError)
    (run,) = store.runs()
    assert run.status == "failed"
    code = f"0x{OVERLOAD:04X}" if driver == "modbus-az" else f"0x{MOTOR_BLOCKED:04X}"
    assert reason in run.reason and code in run.reason, run.reason
    for slot in SERIALS:  # the windows of steps 1-4 were committed and stay
        assert [w.step_index for w in store.windows(run.id, slot=slot)] == [1, 2, 3, 4]


def test_a_canopen_heartbeat_lost_once_costs_a_window(store: Store) -> None:
    """The middle axis's node falls silent for 0.5 s (five heartbeat periods) mid-window:
    the master finds its heartbeat (or its SYNC reply) missing, reconnects within the
    10 s grace, configuring and enabling every node again, takes the window again and
    completes within 4 sigma; the recovery is journaled."""
    silenced: list[int] = []

    def react(bench: SimBench, fieldbus: FieldbusServers, _: Faults, progress: Progress) -> None:
        recording = progress.phase == "recording" and progress.window_fraction > 0.3
        if progress.step == 5 and recording and not silenced:
            assert fieldbus.canopen is not None
            silenced.append(progress.step)
            fieldbus.canopen.silence(1, True)
            asyncio.get_running_loop().call_later(0.5, fieldbus.canopen.silence, 1, False)

    bench, result = drive_run(store, "canopen-402", "canopen", react, link_grace_s=10.0)
    assert isinstance(result, RunResult), result
    (run,) = store.runs()
    assert run.status == "completed" and silenced == [5]
    recoveries = [e["data"]["fault"] for e in store.events(run.id) if e["kind"] == "table-link"]
    assert recoveries and all("middle axis" in fault for fault in recoveries), recoveries
    for slot in SERIALS:
        assert [w.step_index for w in store.windows(run.id, slot=slot)] == list(range(1, 31))
    assert_within_4_sigma(result, bench_truths(bench, store, run.id))
