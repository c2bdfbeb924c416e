"""Abort and faults: the table ends in a safe stop and committed windows stay."""

import asyncio
from collections.abc import Callable

import pytest

from tests.support.stations import sim_station
from turncal.drivers.sim import SimBench
from turncal.service.plans.acceptance import accept_plan
from turncal.service.plans.search_path import load_profile
from turncal.service.station.connections import StationDrivers
from turncal.service.station.run_control import Progress, RunControl, RunHooks
from turncal.service.station.runner import RunContext, RunError, execute_run
from turncal.service.station.simulated_bench import build_bench
from turncal.service.store import Store
from turncal.service.store.runs import SlotRequest

pytestmark = pytest.mark.system  # whole calibrations, processes or the browser

SERIAL = "0388A1F2"


def run_with(
    store: Store,
    react: Callable[[SimBench, Progress, asyncio.Event], None],
    safe_stop_retry_s: float = 0.5,
    link_grace_s: float = 0.3,
) -> tuple[SimBench, int]:
    """Run accel-24 on one slot, calling ``react`` on every progress event; expect RunError
    (a lost link is waited for ``link_grace_s``)."""
    station = sim_station(1)
    table = station.turntable.model_copy(
        update={"safe_stop_retry_s": safe_stop_retry_s, "link_grace_s": link_grace_s}
    )
    station = station.model_copy(update={"turntable": table})
    bench = build_bench(station, {1: SERIAL})
    abort = asyncio.Event()

    async def go() -> None:
        await execute_run(
            RunContext(
                station, StationDrivers(bench.turntable(0.2), {1: bench.imu(1)}, bench), store
            ),
            [SlotRequest(1, SERIAL, "L", "P")],
            accept_plan([load_profile("accel-24"), load_profile("gyro-quick")], station),
            RunHooks(progress=lambda progress: react(bench, progress, abort)),
            RunControl(abort=abort),
        )

    with pytest.raises(RunError) as failure:
        asyncio.run(go())
    (run,) = store.runs()
    assert str(run.id) in str(failure.value)
    return bench, run.id


def test_abort_stops_the_table_and_keeps_committed_windows(store: Store) -> None:
    def react(bench: SimBench, progress: Progress, abort: asyncio.Event) -> None:
        if progress.step == 4:
            abort.set()

    bench, run_id = run_with(store, react)
    run = store.run(run_id)
    assert (run.status, run.reason) == ("aborted", "aborted by request")
    assert [w.step_index for w in store.windows(run_id)] == [1, 2, 3]
    assert bench.commands[-1].name == "safe_stop"
    assert store.history(SERIAL) == []


def test_interlock_fault_while_recording_fails_the_run_with_its_reason(store: Store) -> None:
    def react(bench: SimBench, progress: Progress, abort: asyncio.Event) -> None:
        # At the first recording event of step 2, whatever its fraction (often still in the
        # settle before the window): on a loaded host a 30 s window at 200x can pass between
        # two polls, so "fraction > 0.3" may never be seen, and every recording event comes
        # before the recording's closing interlock check.
        if progress.step == 2 and progress.phase == "recording":
            bench.open_interlock_fault()

    bench, run_id = run_with(store, react)
    run = store.run(run_id)
    assert run.status == "failed" and "interlock fault during a window" in run.reason
    assert [w.step_index for w in store.windows(run_id)] == [1]
    assert bench.commands[-1].name == "safe_stop"


def test_lost_link_times_out_and_says_so(store: Store) -> None:
    def react(bench: SimBench, progress: Progress, abort: asyncio.Event) -> None:
        if progress.step == 3:
            bench.drop_link()

    _, run_id = run_with(store, react)
    run = store.run(run_id)
    assert run.status == "failed"
    assert "TurntableTimeout: no reply from the table within 0.2 s" in run.reason
    assert "safe stop failed" in run.reason
    assert [w.step_index for w in store.windows(run_id)] == [1, 2]


def test_safe_stop_is_delivered_when_the_link_returns(store: Store) -> None:
    dropped: list[bool] = []

    def react(bench: SimBench, progress: Progress, abort: asyncio.Event) -> None:
        if progress.step == 3 and not dropped:
            dropped.append(True)
            bench.drop_link()
            asyncio.get_running_loop().call_later(1.0, bench.restore_link)

    bench, run_id = run_with(store, react, safe_stop_retry_s=5.0)
    run = store.run(run_id)
    assert run.status == "failed" and "no reply from the table" in run.reason
    assert "safe stop failed" not in run.reason
    assert bench.commands[-1].name == "safe_stop"
