"""The run engine on the in-process simulated bench: runs, refusals, pause and abort,
interruption and resume, the table between runs.

Each test runs its own event loop (asyncio.run) with its own engine, store and
bench. Runs use the short plan of tests/service/test_sequencer_pause.py.
"""

from __future__ import annotations

import asyncio
import dataclasses
import math
import os
import subprocess
import sys
from collections.abc import AsyncIterator, Callable
from contextlib import asynccontextmanager
from pathlib import Path
from typing import Any

import pytest
import yaml

from tests.support.plans import HANG_S, SHORT_PLAN, write_short_plan
from tests.support.stations import sim_station
from turncal.service.calibration.records import CalibrationRecord
from turncal.service.plans.profiles import parse_profile
from turncal.service.plans.search_path import Folder, SearchPath
from turncal.service.plans.station_file import StationConfig, parse_station
from turncal.service.station.connections import build_drivers
from turncal.service.station.engine import (
    Event,
    IdempotencyConflict,
    InvalidState,
    RunEngine,
    StartRefused,
    TableBusy,
    UnknownRun,
)
from turncal.service.store import Store
from turncal.service.store.runs import RunRequest, SlotRequest

pytestmark = pytest.mark.system  # whole calibrations, processes or the browser

SERIALS = {1: "0388A1F2", 2: "0388B7C4"}
UNIT = {1: SERIALS[1]}  # one unit in slot 1: the runs that need no second slot
PART = "SIM-IMU"
PLAN = list(SHORT_PLAN)
STEPS = sum(len(parse_profile(yaml.safe_load(text)).steps) for text in SHORT_PLAN.values())
ACTOR = "tester"
CRASHED = 17  # exit status of a child process that crashed on purpose
ROOT = Path(__file__).resolve().parents[3]  # the repository: the child imports these tests


def request(serials: dict[int, str], lot: str = "L-ENGINE", part: str = PART) -> RunRequest:
    slots = tuple(SlotRequest(slot, serial, lot, part) for slot, serial in sorted(serials.items()))
    return RunRequest(slots, tuple(PLAN), lot, part)


def new_engine(
    store: Store,
    folder: Path,
    serials: dict[int, str],
    station: StationConfig | None = None,
    parts_dir: Path | None = None,
) -> RunEngine:
    """An engine on a fresh in-process bench carrying ``serials``, the short plan in ``folder``."""
    station = station or sim_station(2)
    profiles = folder / "profiles"
    write_short_plan(profiles)
    drivers = build_drivers(station, serials)
    shipped = SearchPath.of(environ={})
    search = SearchPath(
        (Folder(profiles, "test"),),
        shipped.part_folders if parts_dir is None else (Folder(parts_dir, "test"),),
    )
    return RunEngine(station, store, drivers, search=search)


@asynccontextmanager
async def opened_engine(
    store: Store,
    folder: Path,
    serials: dict[int, str],
    station: StationConfig | None = None,
    parts_dir: Path | None = None,
) -> AsyncIterator[RunEngine]:
    """``new_engine``, opened; closed afterwards."""
    engine = new_engine(store, folder, serials, station, parts_dir)
    await engine.open()
    try:
        yield engine
    finally:
        await engine.close()


async def next_event(events: AsyncIterator[Event], wanted: Callable[[Event], bool]) -> Event:
    """The next event that ``wanted`` accepts."""
    async with asyncio.timeout(HANG_S):
        async for event in events:
            if wanted(event):
                return event
    raise AssertionError("the event stream ended")


def window_of(sequence: int) -> Callable[[Event], bool]:
    return lambda event: event.kind == "window" and event.data["sequence"] == sequence


def state_is(status: str) -> Callable[[Event], bool]:
    return lambda event: event.kind == "state" and event.data["status"] == status


def window_or_pause(sequence: int) -> Callable[[Event], bool]:
    return lambda event: window_of(sequence)(event) or state_is("paused")(event)


async def until(condition: Callable[[], bool], what: str) -> None:
    """Wait until ``condition()`` holds (polling); fail after HANG_S."""
    try:
        async with asyncio.timeout(HANG_S):
            while not condition():
                await asyncio.sleep(0.05)
    except TimeoutError:
        raise AssertionError(f"still waiting for {what}") from None


async def until_ended(engine: RunEngine, run_id: int) -> dict[str, Any]:
    """The run's view once it no longer holds the table."""
    await until(lambda: engine.health()["run_id"] != run_id, f"run {run_id} to end")
    return engine.describe_run(run_id)


async def run_to_end(engine: RunEngine, serials: dict[int, str]) -> dict[str, Any]:
    view, _ = await engine.start_run(request(serials), ACTOR)
    return await until_ended(engine, view.id)


# -- a run ---------------------------------------------------------------------


def test_the_next_run_starts_the_moment_the_last_one_is_seen_ended(
    store: Store, tmp_path: Path
) -> None:
    """A line program that starts the next run as soon as the event stream says the last
    one completed is not refused busy: the engine lets the ended run finish its wrap-up
    (a last table poll, its calibration events) first."""

    async def body() -> tuple[Any, Any]:
        async with opened_engine(store, tmp_path, SERIALS) as engine:
            async with engine.subscribe() as events:
                first, _ = await engine.start_run(request(SERIALS), ACTOR)
                await next_event(events, state_is("completed"))
                second, _ = await engine.start_run(request(SERIALS), ACTOR)
            await engine.abort(second.id, ACTOR)
            return first, await until_ended(engine, second.id)

    first, second = asyncio.run(body())
    assert second.id == first.id + 1 and second.status == "aborted"


def test_a_run_completes_and_every_event_is_journaled(store: Store, tmp_path: Path) -> None:
    async def body() -> tuple[dict[str, Any], bool, dict[str, Any], list[Event]]:
        async with opened_engine(store, tmp_path, SERIALS) as engine:
            seen: list[Event] = []
            async with engine.subscribe() as events:
                started, created = await engine.start_run(request(SERIALS), ACTOR)
                while [e.kind for e in seen].count("calibration") < len(SERIALS):
                    seen.append(await next_event(events, lambda _: True))
            return started, created, await until_ended(engine, started.id), seen

    started, created, view, seen = asyncio.run(body())
    run_id = view.id
    assert created
    assert (started.id, started.status, started.created_by) == (run_id, "queued", ACTOR)
    assert (view.status, view.lot, view.part) == ("completed", "L-ENGINE", PART)
    assert [profile.name for profile in view.profiles] == PLAN
    progress = view.progress
    assert (progress.step, progress.steps, progress.fraction) == (STEPS, STEPS, 1.0)
    windows = store.windows(run_id)
    for slot in view.slots:
        assert (slot.status, slot.reason, slot.windows) == ("completed", None, STEPS)
        (record,) = store.history(slot.serial)
        verdict = slot.calibration
        assert verdict is not None
        assert (verdict.version, verdict.passed) == (record.version, record.passed)
        assert [dataclasses.asdict(f) for f in verdict.failures] == record.failures
        assert isinstance(verdict.passed, bool)
        assert verdict.passed == (verdict.failures == ())
        sequences = [w.sequence for w in windows if w.slot == slot.slot]
        assert sequences == list(range(STEPS))

    journaled = [event for event in seen if event.id is not None]
    assert all(event.run_id == run_id for event in journaled)
    assert [(e.id, e.at, e.kind, e.data) for e in journaled] == [
        (row["id"], row["at"], row["kind"], row["data"]) for row in store.events(run_id)
    ]
    ids = [event.id or 0 for event in journaled]
    assert ids == sorted(set(ids))
    kinds = [event.kind for event in journaled]
    states = [event.data["status"] for event in journaled if event.kind == "state"]
    assert states == ["queued", "running", "completed"]
    running = kinds.index("state", 1)
    completed = len(kinds) - 1 - kinds[::-1].index("state")
    assert "window" not in kinds[:running] + kinds[completed:]
    assert kinds[running:completed].count("window") == len(windows) == STEPS * len(SERIALS)
    assert kinds[completed + 1 :] == ["calibration"] * len(SERIALS)
    window_events = [event.data for event in journaled if event.kind == "window"]
    assert [(d["window_id"], d["slot"], d["sequence"]) for d in window_events] == [
        (w.id, w.slot, w.sequence) for w in sorted(windows, key=lambda w: w.id or 0)
    ]


def test_a_wrong_serial_fails_its_slot_and_the_other_completes(
    store: Store, tmp_path: Path
) -> None:
    asked = {1: SERIALS[1], 2: "WRONG-42"}

    async def body() -> dict[str, Any]:
        async with opened_engine(store, tmp_path, SERIALS) as engine:
            return await run_to_end(engine, asked)

    view = asyncio.run(body())
    assert view.status == "completed"
    first, second = view.slots
    assert (first.status, first.windows) == ("completed", STEPS)
    assert first.calibration is not None
    assert (second.status, second.windows, second.calibration) == ("failed", 0, None)
    assert SERIALS[2] in second.reason and "WRONG-42" in second.reason
    assert store.history("WRONG-42") == []


def test_a_unit_outside_its_part_limits_fails_its_verdict(store: Store, tmp_path: Path) -> None:
    parts = tmp_path / "parts"
    parts.mkdir()
    wide = ("gyro.b", "accel.K.diag", "accel.K.off", "gyro.K.diag", "gyro.K.off")
    limits = {group: [-1e6, 1e6] for group in wide} | {"accel.b": [1000.0, 2000.0]}
    text = yaml.safe_dump({"part": PART, "limits_version": 3, "params": limits})
    (parts / f"{PART}.yaml").write_text(text, encoding="utf-8")

    async def body() -> dict[str, Any]:
        async with opened_engine(store, tmp_path, UNIT, parts_dir=parts) as engine:
            return await run_to_end(engine, UNIT)

    view = asyncio.run(body())
    assert view.status == "completed"
    (slot,) = view.slots
    assert slot.status == "completed"
    verdict = slot.calibration
    assert verdict is not None and verdict.passed is False
    assert [f.check for f in verdict.failures] == ["accel.b.x", "accel.b.y", "accel.b.z"]
    assert all("outside [1000, 2000] mg" in f.message for f in verdict.failures)
    (record,) = store.history(UNIT[1])
    assert (record.part, record.limits_version, record.passed) == (PART, 3, False)
    assert store.active_version(UNIT[1]) is None


# -- refusals --------------------------------------------------------------------


def test_a_second_start_on_a_busy_table_is_refused_with_the_running_id(
    store: Store, tmp_path: Path
) -> None:
    async def body() -> tuple[int, TableBusy, TableBusy, dict[str, Any]]:
        async with opened_engine(store, tmp_path, UNIT) as engine:
            first, _ = await engine.start_run(request(UNIT), ACTOR)
            with pytest.raises(TableBusy) as busy:
                await engine.start_run(request(UNIT, lot="L-OTHER"), ACTOR)
            with pytest.raises(TableBusy) as jog:
                await engine.jog("outer", 10.0, ACTOR)
            assert [run.id for run in store.runs()] == [first.id]
            await engine.abort(first.id, ACTOR)
            ended = await until_ended(engine, first.id)
            again, created = await engine.start_run(request(UNIT), ACTOR)
            assert created and again.id != first.id
            await engine.abort(again.id, ACTOR)
            await until_ended(engine, again.id)
            return first.id, busy.value, jog.value, ended

    run_id, busy, jog, ended = asyncio.run(body())
    assert busy.run_id == run_id and f"run {run_id}" in str(busy)
    assert jog.run_id == run_id
    assert ended.status == "aborted"


def test_a_retried_start_returns_the_same_run(store: Store, tmp_path: Path) -> None:
    async def body() -> None:
        async with opened_engine(store, tmp_path, UNIT) as engine:
            first, created = await engine.start_run(request(UNIT), ACTOR, "key-1")
            assert created
            retried, created = await engine.start_run(request(UNIT), ACTOR, "key-1")
            assert (retried.id, created) == (first.id, False)
            with pytest.raises(IdempotencyConflict) as conflict:
                await engine.start_run(request(UNIT, lot="L-OTHER"), ACTOR, "key-1")
            assert conflict.value.run_id == first.id
            await engine.abort(first.id, ACTOR)
            await until_ended(engine, first.id)
            after_end, created = await engine.start_run(request(UNIT), ACTOR, "key-1")
            assert (after_end.id, created) == (first.id, False)
            assert [run.id for run in store.runs()] == [first.id]

    asyncio.run(body())


SLOTS = request(SERIALS).slots
REFUSED: dict[str, tuple[RunRequest, str, object]] = {
    "unknown profile": (
        RunRequest(SLOTS, ("no-such-profile",), "L", PART),
        "profiles[0]",
        "no-such-profile",
    ),
    "profile path": (
        RunRequest(SLOTS, (PLAN[0], f"profiles/{PLAN[1]}"), "L", PART),
        "profiles[1]",
        f"profiles/{PLAN[1]}",
    ),
    "unknown part": (request(SERIALS, part="NO-SUCH-PART"), "part", "NO-SUCH-PART"),
    "unknown slot": (request({9: "SERIAL-9"}), "slots[0].slot", 9),
    "slot twice": (
        RunRequest(
            (
                SlotRequest(1, "SERIAL-A"),
                SlotRequest(1, "SERIAL-B"),
            ),
            tuple(PLAN),
            "L",
            PART,
        ),
        "slots[1].slot",
        1,
    ),
    "serial twice": (
        RunRequest(
            (
                SlotRequest(1, "SERIAL-A"),
                SlotRequest(2, "SERIAL-A"),
            ),
            tuple(PLAN),
            "L",
            PART,
        ),
        "slots[1].serial",
        "SERIAL-A",
    ),
    "no slots": (RunRequest((), tuple(PLAN), "L", PART), "slots", []),
}


@pytest.mark.parametrize("case", list(REFUSED))
def test_a_start_that_cannot_run_is_refused_naming_the_field(
    store: Store, tmp_path: Path, case: str
) -> None:
    start, field, value = REFUSED[case]

    async def body() -> StartRefused:
        async with opened_engine(store, tmp_path, SERIALS) as engine:
            with pytest.raises(StartRefused) as refused:
                await engine.start_run(start, ACTOR)
            return refused.value

    refused = asyncio.run(body())
    assert (refused.field, refused.value) == (field, value)
    assert str(refused).startswith(f"{field} = {value!r}: ")
    assert store.runs() == []
    assert store.units() == []


def test_a_profile_name_never_reads_a_file_outside_the_profiles(
    store: Store, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.chdir(tmp_path)
    stray = "name: stray\nsteps:\n  - static: {angles_deg: [0, 0, SECRET-VALUE]}\n"
    (tmp_path / "stray.yaml").write_text(stray, encoding="utf-8")
    station = sim_station(2)
    engine = RunEngine(station, store, build_drivers(station, SERIALS))  # the shipped profiles

    async def body() -> StartRefused:
        with pytest.raises(StartRefused) as refused:
            await engine.start_run(RunRequest(SLOTS, ("stray.yaml",), "L", PART), ACTOR)
        return refused.value

    refused = asyncio.run(body())
    assert refused.field == "profiles[0]"
    assert "SECRET-VALUE" not in str(refused)


# -- pause, resume, abort ----------------------------------------------------------


def test_pause_resume_and_abort_follow_the_run_state(store: Store, tmp_path: Path) -> None:
    async def body() -> int:
        async with opened_engine(store, tmp_path, UNIT) as engine:
            async with engine.subscribe() as events:
                view, _ = await engine.start_run(request(UNIT), ACTOR)
                run_id = int(view.id)
                await next_event(events, window_of(0))
                with pytest.raises(
                    InvalidState, match=f"cannot resume run {run_id}: it is running"
                ):
                    await engine.resume(run_id, ACTOR)
                assert (await engine.pause(run_id, ACTOR)).status == "pausing"
                assert (await engine.resume(run_id, ACTOR)).status == "running"  # cancelled
                for sequence in (1, 2):  # a cancelled pause is not taken at the next checkpoints
                    reached = await next_event(events, window_or_pause(sequence))
                    assert reached.kind == "window"
                assert (await engine.pause(run_id, ACTOR)).status == "pausing"
                await next_event(events, state_is("paused"))
                with pytest.raises(InvalidState, match=f"cannot pause run {run_id}: it is paused"):
                    await engine.pause(run_id, ACTOR)
                assert len(store.windows(run_id)) < STEPS
                await engine.resume(run_id, ACTOR)
            assert (await until_ended(engine, run_id)).status == "completed"
            for action in (engine.pause, engine.resume, engine.abort):
                with pytest.raises(InvalidState, match=f"run {run_id}: it is completed"):
                    await action(run_id, ACTOR)
                with pytest.raises(UnknownRun, match=r"^unknown run 999$"):
                    await action(999, ACTOR)
            return run_id

    run_id = asyncio.run(body())
    states = [e["data"]["status"] for e in store.events(run_id) if e["kind"] == "state"]
    assert states == [
        *("queued", "running", "pausing", "running"),
        *("pausing", "paused", "running", "completed"),
    ]
    assert [w.sequence for w in store.windows(run_id)] == list(range(STEPS))


def test_stop_table_during_a_run_aborts_it_and_stops_the_table(
    store: Store, tmp_path: Path
) -> None:
    async def body() -> tuple[dict[str, Any], dict[str, Any], dict[str, Any]]:
        async with opened_engine(store, tmp_path, UNIT) as engine:
            async with engine.subscribe() as events:
                view, _ = await engine.start_run(request(UNIT), ACTOR)
                # stop in the gyro profile, where the table spins between and in its steps
                await next_event(events, lambda e: e.kind == "window" and e.data["kind"] == "rate")
                stopped = await engine.stop_table(ACTOR)
            ended = engine.describe_run(view.id)
            bench = engine.drivers.bench
            assert bench is not None and bench.commands[-1].name == "safe_stop"
            await until(
                lambda: engine.table_state()["rate_deg_s"] == [0.0, 0.0, 0.0],
                "the table to come to rest",
            )
            return stopped, ended, engine.table_state()

    stopped, ended, at_rest = asyncio.run(body())
    assert (ended.status, ended.reason) == ("aborted", "aborted by request")
    assert ended.slots[0].status == "failed"
    assert stopped["interlock_closed"] is False
    assert at_rest["interlock_closed"] is False
    assert store.history(UNIT[1]) == []


# -- interruption and resume --------------------------------------------------------


@pytest.fixture(scope="module")
def reference(tmp_path_factory: pytest.TempPathFactory) -> CalibrationRecord:
    """The unit's calibration from an uninterrupted run on a bench of its own."""
    folder = tmp_path_factory.mktemp("reference")

    async def body(store: Store) -> dict[str, Any]:
        async with opened_engine(store, folder, UNIT) as engine:
            return await run_to_end(engine, UNIT)

    with Store.open(folder / "turncal.sqlite") as store:
        assert asyncio.run(body(store)).status == "completed"
        (record,) = store.history(UNIT[1])
    return record


def assert_agrees(calibration: CalibrationRecord, reference: CalibrationRecord) -> None:
    """Every parameter within 4 combined sigmas of the reference's (the worst is printed)."""
    assert set(calibration.params) == set(reference.params)
    differences = {
        name: abs(value.estimate - reference.params[name].estimate)
        / math.hypot(value.sigma, reference.params[name].sigma)
        for name, value in calibration.params.items()
    }
    worst = max(differences, key=differences.__getitem__)
    print(f"worst |difference|/combined sigma {differences[worst]:.2f} ({worst})")
    assert differences[worst] <= 4.0, (worst, differences[worst])


async def resume_to_end(store: Store, folder: Path, run_id: int) -> tuple[list[int], str]:
    """On a new engine and a fresh bench: open (the interrupted runs it found), resume the run."""
    engine = new_engine(store, folder, UNIT)
    found = await engine.open()
    try:
        status_at_open = store.run(run_id).status
        await engine.resume(run_id, ACTOR)
        await until_ended(engine, run_id)
    finally:
        await engine.close()
    return found, status_at_open


def assert_resumed_after_committed(store: Store, run_id: int, before: list[Any]) -> None:
    after = store.windows(run_id)
    assert after[: len(before)] == before  # ids and values unchanged
    assert [w.sequence for w in after] == list(range(STEPS))
    (calibration,) = store.history(UNIT[1])
    assert calibration.window_ids == [w.id for w in after]
    assert store.run(run_id).status == "completed"


def test_a_run_stopped_with_the_service_resumes_after_its_committed_windows(
    store: Store, tmp_path: Path, reference: CalibrationRecord
) -> None:
    committed = 3  # windows committed when the service stops

    async def interrupted() -> int:
        async with opened_engine(store, tmp_path, UNIT) as engine, engine.subscribe() as events:
            view, _ = await engine.start_run(request(UNIT), ACTOR)
            await next_event(events, window_of(committed - 1))
        return int(view.id)

    run_id = asyncio.run(interrupted())
    assert store.run(run_id).status == "interrupted"
    before = store.windows(run_id)
    assert committed <= len(before) < STEPS
    _, status_at_open = asyncio.run(resume_to_end(store, tmp_path, run_id))
    assert status_at_open == "interrupted"
    assert_resumed_after_committed(store, run_id, before)
    states = [e["data"]["status"] for e in store.events(run_id) if e["kind"] == "state"]
    assert states == ["queued", "running", "interrupted", "queued", "running", "completed"]
    assert_agrees(store.history(UNIT[1])[0], reference)


def test_a_run_failed_on_an_interlock_resumes_once_it_is_cleared(
    store: Store, tmp_path: Path, reference: CalibrationRecord
) -> None:
    """The interlock string opens mid-run (a door): the run fails and the table stops. With
    its cause removed the failed run is resumed (the API's resume), after its committed
    windows. Resumed before its cause is gone, it fails again and commits nothing."""
    committed = 3

    async def body() -> tuple[int, list[Any]]:
        async with opened_engine(store, tmp_path, UNIT) as engine, engine.subscribe() as events:
            bench = engine.drivers.bench
            assert bench is not None
            view, _ = await engine.start_run(request(UNIT), ACTOR)
            await next_event(events, window_of(committed - 1))
            bench.open_interlock_fault()
            ended = await until_ended(engine, view.id)
            assert ended.status == "failed", ended
            assert ended.slots[0].status == "failed"
            before = store.windows(view.id)
            await engine.resume(view.id, ACTOR)  # its cause is still there: it fails again
            assert (await until_ended(engine, view.id)).status == "failed"
            assert store.windows(view.id) == before
            bench.clear_interlock_fault()
            await engine.resume(view.id, ACTOR)
            assert (await until_ended(engine, view.id)).status == "completed"
            return view.id, before

    run_id, before = asyncio.run(body())
    assert committed <= len(before) < STEPS
    assert_resumed_after_committed(store, run_id, before)
    assert_agrees(store.history(UNIT[1])[0], reference)


def crash_after_window(store_path: str, folder: str, sequence: int) -> None:
    """In a child process: start a run and die once window ``sequence`` is committed, as a
    killed process does (nothing closed, no clean-up code run)."""

    async def start() -> None:
        with Store.open(store_path) as store:
            engine = new_engine(store, Path(folder), UNIT)
            await engine.open()
            async with engine.subscribe() as events:
                view, _ = await engine.start_run(request(UNIT), ACTOR)
                await next_event(events, window_of(sequence))
                print(view.id, flush=True)
                os._exit(CRASHED)

    asyncio.run(start())


def crashed_run(store_path: Path, folder: Path, sequence: int) -> int:
    """The id of the run a child process started and crashed in after window ``sequence``."""
    code = (
        f"import sys; from {__name__} import crash_after_window; "
        "crash_after_window(sys.argv[1], sys.argv[2], int(sys.argv[3]))"
    )
    env = {
        **os.environ,
        "PYTHONPATH": os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")]),
    }
    child = subprocess.run(
        [sys.executable, "-c", code, str(store_path), str(folder), str(sequence)],
        cwd=ROOT,
        env=env,
        capture_output=True,
        text=True,
        timeout=HANG_S,
    )
    assert child.returncode == CRASHED, child.stderr
    return int(child.stdout.split()[-1])


def test_a_run_left_running_by_a_crash_is_found_interrupted_and_resumed(
    tmp_path: Path, reference: CalibrationRecord
) -> None:
    path = tmp_path / "turncal.sqlite"
    run_id = crashed_run(path, tmp_path, sequence=1)
    with Store.open(path) as store:
        assert store.run(run_id).status == "running"
        before = store.windows(run_id)
        assert 2 <= len(before) < STEPS
        found, status_at_open = asyncio.run(resume_to_end(store, tmp_path, run_id))
        assert (found, status_at_open) == ([run_id], "interrupted")
        reasons = [e["data"]["reason"] for e in store.events(run_id) if e["kind"] == "state"]
        assert "the service restarted while the run was running" in reasons
        assert_resumed_after_committed(store, run_id, before)
        assert_agrees(store.history(UNIT[1])[0], reference)


# -- the table between runs --------------------------------------------------------


def limited_station() -> StationConfig:
    """The simulated station with the middle axis limited to [-100, 100] deg."""
    data = sim_station(1).model_dump(mode="json")
    data["turntable"]["limits"]["middle"].update(position_min_deg=-100.0, position_max_deg=100.0)
    return parse_station(data, "station with a limited middle axis")


def test_jog_moves_one_axis_by_delta_within_its_limits(store: Store, tmp_path: Path) -> None:
    async def body() -> tuple[
        list[float], list[float], StartRefused, list[float], StartRefused, dict[str, Any]
    ]:
        async with opened_engine(store, tmp_path, UNIT, station=limited_station()) as engine:
            start = engine.table_state()["position_deg"]
            moved = (await engine.jog("middle", 30.0, ACTOR))["position_deg"]
            with pytest.raises(StartRefused) as beyond:
                await engine.jog("middle", 80.0, ACTOR)
            after_refusal = engine.table_state()["position_deg"]
            with pytest.raises(StartRefused) as axis:
                await engine.jog("sideways", 1.0, ACTOR)
            stopped = await engine.stop_table(ACTOR)
            return start, moved, beyond.value, after_refusal, axis.value, stopped

    start, moved, beyond, after_refusal, axis, stopped = asyncio.run(body())
    target = [start[0], start[1] + 30.0, start[2]]
    assert all(abs(got - want) <= 0.01 for got, want in zip(moved, target, strict=True))
    assert (beyond.field, beyond.value) == ("delta_deg", 80.0)
    assert "outside [-100, 100] deg" in str(beyond)
    assert all(abs(got - want) <= 0.01 for got, want in zip(after_refusal, target, strict=True))
    assert axis.field == "axis"
    assert stopped["interlock_closed"] is False  # a stop between runs: a safe stop
    assert store.runs() == []
