"""Pause at a checkpoint, abort while paused, and skipped steps, on the in-process bench.

The short plan here (written to a folder as profile files) calibrates both
triads in about a sixth of the predicted time of accel-24 + gyro-quick.
"""

from __future__ import annotations

import asyncio
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import pytest

from tests.support.plans import HANG_S, short_plan
from tests.support.stations import sim_station
from turncal.drivers.sim import SimBench
from turncal.drivers.turntable import AxesReading
from turncal.service.plans.acceptance import CheckedPlan, accept_plan
from turncal.service.plans.profiles import RateStep
from turncal.service.plans.station_file import StationConfig
from turncal.service.station.connections import StationDrivers
from turncal.service.station.run_control import Progress, RunControl, RunHooks
from turncal.service.station.runner import RunContext, RunError, RunResult, carry_out_run, queue_run
from turncal.service.station.simulated_bench import build_bench
from turncal.service.store import Store
from turncal.service.store.runs import SlotRequest

pytestmark = pytest.mark.system  # whole calibrations, processes or the browser

SERIAL = "0388A1F2"


@dataclass
class Trace:
    """What the hooks reported, in order: ("windows", sequences), ("paused", []), ..."""

    entries: list[tuple[str, list[int]]] = field(default_factory=list)
    steps: list[int] = field(default_factory=list)
    paused: asyncio.Event = field(default_factory=asyncio.Event)

    def hooks(self, on_progress: Callable[[Progress], None] | None = None) -> RunHooks:
        """Hooks recording into this trace, passing progress on to ``on_progress``."""

        def progress(report: Progress) -> None:
            if not self.steps or self.steps[-1] != report.step:
                self.steps.append(report.step)
            if on_progress is not None:
                on_progress(report)

        def paused() -> None:
            self.entries.append(("paused", []))
            self.paused.set()

        return RunHooks(
            progress=progress,
            windows=lambda records: self.entries.append(
                ("windows", [record.sequence for record in records])
            ),
            paused=paused,
            resumed=lambda: self.entries.append(("resumed", [])),
        )


@dataclass
class Setup:
    station: StationConfig
    bench: SimBench
    run_id: int
    plan: CheckedPlan

    @property
    def steps(self) -> int:
        return self.plan.steps

    def first_rate_step(self) -> int:
        """The 1-based number of the plan's first rate step."""
        steps = [step for profile in self.plan.profiles for step in profile.steps]
        return next(n for n, step in enumerate(steps, 1) if isinstance(step, RateStep))

    def longest_step_s(self) -> float:
        """The longest predicted step (sim s)."""
        return max(self.plan.predicted_s)


def prepare(store: Store, folder: Path) -> Setup:
    station = sim_station(1)
    plan = accept_plan(short_plan(folder), station)
    bench = build_bench(station, {1: SERIAL})
    context = RunContext(station, StationDrivers(bench.turntable(), {}, bench), store)
    run_id = queue_run(context, [SlotRequest(1, SERIAL, "L", "P")], plan)
    return Setup(station, bench, run_id, plan)


async def carry_out(
    setup: Setup, store: Store, hooks: RunHooks, control: RunControl, skip_steps: int = 0
) -> RunResult:
    """carry_out_run on freshly connected in-process links, closed afterwards."""
    table = setup.bench.turntable(setup.station.turntable.timeout_s)
    imu = setup.bench.imu(1)
    await table.connect()
    await imu.connect()
    try:
        context = RunContext(setup.station, StationDrivers(table, {1: imu}, setup.bench), store)
        return await carry_out_run(
            context, setup.run_id, setup.plan, hooks, control, skip_steps=skip_steps
        )
    finally:
        await imu.close()
        await table.close()


async def watch_table(bench: SimBench, sim_s: float) -> list[AxesReading]:
    """Readings of the table through a link of its own for ``sim_s`` of sim time."""
    observer = bench.turntable()
    await observer.connect()
    readings = []
    until = bench.now() + sim_s
    while bench.now() < until:
        readings.append(await observer.read_axes())
        await asyncio.sleep(0.01)
    readings.append(await observer.read_axes())
    await observer.close()
    return readings


def pause_during(step: int, control: RunControl) -> Callable[[Progress], None]:
    """A progress hook asking for a pause once, while ``step`` is recording its window."""
    asked: list[bool] = []

    def progress(report: Progress) -> None:
        if report.step == step and report.phase == "recording" and not asked:
            asked.append(True)
            control.pause.set()

    return progress


def test_a_pause_is_taken_at_the_next_checkpoint_at_rest_and_resumed(
    store: Store, tmp_path: Path
) -> None:
    setup = prepare(store, tmp_path)
    pause_step = setup.first_rate_step()  # the table spins there: the pause must stop it
    control = RunControl()
    trace = Trace()

    async def go() -> tuple[RunResult, list[int], list[AxesReading], list[int], bool]:
        task = asyncio.create_task(
            carry_out(setup, store, trace.hooks(pause_during(pause_step, control)), control)
        )
        async with asyncio.timeout(HANG_S):
            await trace.paused.wait()
        at_pause = [w.id or 0 for w in store.windows(setup.run_id)]
        readings = await watch_table(setup.bench, 2 * setup.longest_step_s())
        after_hold = [w.id or 0 for w in store.windows(setup.run_id)]
        held = not task.done()
        control.resume.set()
        async with asyncio.timeout(HANG_S):
            result = await task
        return result, at_pause, readings, after_hold, held

    result, at_pause, readings, after_hold, held = asyncio.run(go())
    assert held
    assert len(at_pause) == pause_step
    assert after_hold == at_pause
    assert all(reading.rate_deg_s == (0.0, 0.0, 0.0) for reading in readings)
    assert len({reading.position_deg for reading in readings}) == 1
    before = [("windows", [sequence]) for sequence in range(pause_step)]
    after = [("windows", [sequence]) for sequence in range(pause_step, setup.steps)]
    assert trace.entries == [*before, ("paused", []), ("resumed", []), *after]
    windows = store.windows(setup.run_id)
    assert [w.sequence for w in windows] == list(range(setup.steps))
    assert [w.step_index for w in windows] == list(range(1, setup.steps + 1))
    assert [w.id for w in windows[:pause_step]] == at_pause
    assert store.run(setup.run_id).status == "completed"
    assert list(result.calibrations) == [1]


def test_abort_while_paused_stops_the_table_safely(store: Store, tmp_path: Path) -> None:
    setup = prepare(store, tmp_path)
    pause_step = setup.first_rate_step()
    control = RunControl()
    trace = Trace()

    async def go() -> tuple[list[AxesReading], bool | None]:
        task = asyncio.create_task(
            carry_out(setup, store, trace.hooks(pause_during(pause_step, control)), control)
        )
        async with asyncio.timeout(HANG_S):
            await trace.paused.wait()
        control.abort.set()
        with pytest.raises(RunError, match=f"run {setup.run_id} aborted: aborted by request"):
            async with asyncio.timeout(HANG_S):
                await task
        readings = await watch_table(setup.bench, setup.longest_step_s())
        observer = setup.bench.turntable()
        await observer.connect()
        closed = (await observer.status()).interlock_closed
        return readings, closed

    readings, interlock_closed = asyncio.run(go())
    run = store.run(setup.run_id)
    assert (run.status, run.reason) == ("aborted", "aborted by request")
    assert run.slots[0].status == "failed"
    assert setup.bench.commands[-1].name == "safe_stop"
    assert interlock_closed is False
    assert all(reading.rate_deg_s == (0.0, 0.0, 0.0) for reading in readings)
    assert [w.sequence for w in store.windows(setup.run_id)] == list(range(pause_step))
    assert ("resumed", []) not in trace.entries
    assert store.history(SERIAL) == []


def test_skipped_steps_are_not_run_and_sequences_continue(store: Store, tmp_path: Path) -> None:
    setup = prepare(store, tmp_path)
    skip = 2
    trace = Trace()

    async def go() -> RunResult:
        async with asyncio.timeout(HANG_S):
            return await carry_out(setup, store, trace.hooks(), RunControl(), skip_steps=skip)

    result = asyncio.run(go())
    windows = store.windows(setup.run_id)
    assert [w.sequence for w in windows] == list(range(skip, setup.steps))
    assert [w.step_index for w in windows] == list(range(skip + 1, setup.steps + 1))
    assert trace.steps == list(range(skip + 1, setup.steps + 1))
    assert store.run(setup.run_id).status == "completed"
    assert result.calibrations[1].window_ids == [w.id for w in windows]
