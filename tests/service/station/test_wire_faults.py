"""Faults on real byte streams: links that drop or stall, corrupted IMU frames, a jump of
an IMU's packet counter, another unit in a slot after its link came back."""

import asyncio
from collections.abc import Callable

import numpy as np
import pytest

from tests.support.calibration import assert_within_4_sigma
from turncal.drivers.sim import SimBench
from turncal.drivers.sim.faults import Faults
from turncal.drivers.sim.servers import ImuFormat, ServerUrls, SimServers
from turncal.service.calibration.records import WindowRecord
from turncal.service.plans.acceptance import accept_plan
from turncal.service.plans.search_path import SearchPath, load_profile
from turncal.service.plans.station_file import StationConfig
from turncal.service.sim.simulator import wire_station
from turncal.service.station.connections import build_drivers
from turncal.service.station.resume import resume_run
from turncal.service.station.run_control import Progress, RunHooks
from turncal.service.station.runner import RunContext, RunError, RunResult, execute_run
from turncal.service.station.simulated_bench import bench_truths, build_bench
from turncal.service.store import Store
from turncal.service.store.runs import SlotRequest

pytestmark = pytest.mark.system  # whole calibrations, processes or the browser
SERIALS = {1: "0388A1F2", 2: "0100012345"}
FORMATS: dict[int, ImuFormat] = {1: "xsens", 2: "vectornav"}
SPEED = 50.0  # simulator and drivers share one process and its core here


def station(
    speed: float, urls: ServerUrls | None = None, link_grace_s: float = 0.5
) -> StationConfig:
    """The wire station with short table timeouts and a short grace for a lost table link,
    so that faults show quickly."""
    config = wire_station(speed, FORMATS, urls)
    table = config.turntable.model_copy(
        update={"timeout_s": 0.5, "safe_stop_retry_s": 5.0, "link_grace_s": link_grace_s}
    )
    return config.model_copy(update={"turntable": table})


def run_over_wire(
    store: Store,
    faults: Faults,
    react: Callable[[SimServers, Faults, Progress], None] | None = None,
    link_grace_s: float = 0.5,
) -> tuple[SimBench, RunResult | RunError]:
    """accel-24 + gyro-quick on two slots through the protocol servers, in one process;
    ``react`` sees every progress event."""
    bench = build_bench(station(SPEED), SERIALS)

    async def go() -> RunResult | RunError:
        servers = SimServers(bench, faults, formats=FORMATS)
        urls = await servers.start()
        config = station(SPEED, urls, link_grace_s)
        drivers = build_drivers(config, SERIALS)
        try:
            return await execute_run(
                RunContext(config, drivers, store),
                [SlotRequest(slot, serial, "L", "P") for slot, serial in SERIALS.items()],
                accept_plan([load_profile("accel-24"), load_profile("gyro-quick")], config),
                RunHooks(progress=None if react is None else lambda p: react(servers, faults, p)),
            )
        except RunError as error:
            return error
        finally:
            await servers.stop()

    return bench, asyncio.run(go())


@pytest.mark.parametrize(
    ("fault", "lasting_s", "journaled"),
    [
        ("drop_table_link", 2.0, "table-link"),
        ("stall_table", 1.0, "table-link"),
        ("stall_table", 5.0, "table-link"),
        ("drop_imu_link", 2.0, "imu-link"),
        ("stall_imu", 3.0, "imu-link"),
    ],
)
def test_a_link_that_comes_back_within_its_grace_costs_a_window(
    store: Store, fault: str, lasting_s: float, journaled: str
) -> None:
    """In the middle of a window, the table's connection closes or every line is ignored,
    or both IMUs' connections close or their streams go silent beyond the read timeout:
    the run reconnects (an IMU's serial checked again), takes that window again and
    completes within 4 sigma; each recovery is journaled."""
    started: list[int] = []

    def react(servers: SimServers, faults: Faults, progress: Progress) -> None:
        if progress.step == 5 and progress.phase == "recording" and not started:
            started.append(progress.step)
            setattr(faults, fault, True)
            asyncio.get_running_loop().call_later(lasting_s, setattr, faults, fault, False)

    bench, result = run_over_wire(store, Faults(), react, link_grace_s=10.0)
    assert isinstance(result, RunResult), result
    (run,) = store.runs()
    assert run.status == "completed" and started == [5]
    recoveries = [e["data"] for e in store.events(run.id) if e["kind"] == journaled]
    assert recoveries and all(r["down_s"] > 0.0 for r in recoveries), recoveries
    if journaled == "imu-link":
        assert {r["slot"] for r in recoveries} == set(SERIALS), recoveries
    for slot in SERIALS:
        assert [w.step_index for w in store.windows(run.id, slot=slot)] == list(range(1, 31))
    assert_within_4_sigma(result, bench_truths(bench, store, result.run_id))


def test_one_percent_corrupted_frames_are_counted_and_the_result_holds(store: Store) -> None:
    bench, result = run_over_wire(store, Faults(corrupt_fraction=0.01, seed=5))
    assert isinstance(result, RunResult)
    windows = store.windows(result.run_id)
    rejected = {slot: sum(w.rejected_frames for w in windows if w.slot == slot) for slot in SERIALS}
    samples = {slot: sum(w.sample_count for w in windows if w.slot == slot) for slot in SERIALS}
    for slot in SERIALS:  # about 1 % of the frames inside the windows, both formats
        assert 0.5 * 0.01 * samples[slot] < rejected[slot] < 2.0 * 0.01 * samples[slot]
    truths = bench_truths(bench, store, result.run_id)
    errors = [
        (value.estimate - truths[slot][name]) / value.sigma
        for slot, record in result.calibrations.items()
        for name, value in record.params.items()
    ]
    names = [
        f"{slot}:{name}" for slot, record in result.calibrations.items() for name in record.params
    ]
    worst = int(np.argmax(np.abs(errors)))
    print(f"worst |error|/sigma {abs(errors[worst]):.2f} ({names[worst]})")
    assert abs(errors[worst]) < 4.0, (names[worst], errors[worst])


def test_a_burst_of_50_corrupted_frames_is_counted_and_the_result_holds(store: Store) -> None:
    """50 frames in a row fail their checksum, on both IMUs, in the middle of a window."""
    bursts: list[int] = []

    def react(servers: SimServers, faults: Faults, progress: Progress) -> None:
        inside = progress.phase == "recording" and 0.2 < progress.window_fraction < 0.8
        if progress.step == 5 and inside and not bursts:
            bursts.append(progress.step)
            faults.corrupt_burst = 50

    bench, result = run_over_wire(store, Faults(), react)
    assert isinstance(result, RunResult), result
    assert bursts == [5]
    windows = store.windows(result.run_id)
    for slot in SERIALS:
        assert sum(w.rejected_frames for w in windows if w.slot == slot) == 50
    assert_within_4_sigma(result, bench_truths(bench, store, result.run_id))


def test_a_jump_of_the_imu_packet_counter_is_counted_and_the_result_holds(store: Store) -> None:
    """The Xsens unit's PacketCounter falls 1,000 behind in the middle of a window while
    its sample clock goes on (a counter glitch, or a reset of it): the samples are all
    there, on the sample clock, so the window keeps them; the jump shows as lost
    samples (the counter's own claim), and the run completes within 4 sigma."""
    jumped: list[int] = []

    def react(servers: SimServers, faults: Faults, progress: Progress) -> None:
        inside = progress.phase == "recording" and 0.2 < progress.window_fraction < 0.8
        if progress.step == 5 and inside and not jumped:
            jumped.append(progress.step)
            faults.jump_imu_counter = -1000

    bench, result = run_over_wire(store, Faults(), react)
    assert isinstance(result, RunResult), result
    assert jumped == [5]
    windows = store.windows(result.run_id, slot=1)
    assert [w.step_index for w in windows] == list(range(1, 31))
    assert sum(w.lost_samples for w in windows) >= 2**16 - 1000  # the counter wrapped
    assert_within_4_sigma(result, bench_truths(bench, store, result.run_id))


def test_another_unit_after_a_reconnect_fails_its_slot_alone(store: Store) -> None:
    """Both IMU links drop for 2 s mid-window, and slot 2 comes back holding another
    VectorNav: slot 2 fails naming both serials, its committed windows stay, and the
    run goes on to calibrate slot 1 within 4 sigma."""
    other = "0100054321"
    swapped: list[int] = []

    def react(servers: SimServers, faults: Faults, progress: Progress) -> None:
        if progress.step == 5 and progress.phase == "recording" and not swapped:
            swapped.append(progress.step)
            servers.swap_unit(2, other)
            faults.drop_imu_link = True
            asyncio.get_running_loop().call_later(2.0, setattr, faults, "drop_imu_link", False)

    bench, result = run_over_wire(store, Faults(), react, link_grace_s=10.0)
    assert isinstance(result, RunResult), result
    (run,) = store.runs()
    assert run.status == "completed" and swapped == [5]
    assert set(result.calibrations) == {1}
    failed = run.slot(2)
    assert failed.status == "failed" and other in failed.reason and SERIALS[2] in failed.reason
    assert [w.step_index for w in store.windows(run.id, slot=2)] == [1, 2, 3, 4]
    assert [w.step_index for w in store.windows(run.id, slot=1)] == list(range(1, 31))
    assert_within_4_sigma(result, bench_truths(bench, store, result.run_id))


def test_dropped_table_link_stops_the_run_and_the_table_is_stopped_on_return(
    store: Store,
) -> None:
    dropped: list[float] = []

    def react(servers: SimServers, faults: Faults, progress: Progress) -> None:
        if progress.step == 5 and progress.phase == "recording" and not dropped:
            dropped.append(servers.bench.now())
            faults.drop_table_link = True
            loop = asyncio.get_running_loop()
            loop.call_later(2.0, setattr, faults, "drop_table_link", False)

    bench, result = run_over_wire(store, Faults(), react)
    assert isinstance(result, RunError)
    (run,) = store.runs()
    assert run.status == "failed"
    assert "link lost" in run.reason or "no reply" in run.reason, run.reason
    assert [w.step_index for w in store.windows(run.id, slot=1)] == [1, 2, 3, 4]
    # :M:O ALL then :I:O on the returned link: every axis to rest, interlock open.
    after = [(c.name, c.args) for c in bench.commands if c.sim_time_s > dropped[0]]
    assert after[-2:] == [("run_at", (0.0, 0.0, 0.0)), ("open_interlock", ())], after


def test_a_run_failed_on_a_30_s_stall_resumes_to_an_honest_calibration(store: Store) -> None:
    """The table ignores every line for 30 s, beyond the 10 s grace: the run fails safe
    naming the fault; once the table answers again the failed run is resumed after its
    committed windows (``turncal run --resume``'s path): they are unchanged, and every
    unit is within 4 sigma."""
    bench = build_bench(station(SPEED), SERIALS)
    faults = Faults()
    stalled: list[int] = []
    stall_s = 30.0

    def react(progress: Progress) -> None:
        if progress.step == 5 and progress.phase == "recording" and not stalled:
            stalled.append(progress.step)
            faults.stall_table = True
            asyncio.get_running_loop().call_later(stall_s, setattr, faults, "stall_table", False)

    async def go() -> tuple[list[WindowRecord], RunResult]:
        servers = SimServers(bench, faults, formats=FORMATS)
        urls = await servers.start()
        config = station(SPEED, urls, link_grace_s=10.0)
        profiles = [load_profile("accel-24"), load_profile("gyro-quick")]
        context = RunContext(config, build_drivers(config, SERIALS), store)
        try:
            with pytest.raises(RunError, match="failed"):
                await execute_run(
                    context,
                    [SlotRequest(slot, serial, "L", "P") for slot, serial in SERIALS.items()],
                    accept_plan(profiles, config),
                    RunHooks(progress=react),
                )
            assert faults.stall_table  # failed within its grace, not at the stall's end
            (run,) = store.runs()
            assert run.status == "failed"
            assert "did not come back within 10 s" in run.reason, run.reason
            assert all(slot.status == "failed" for slot in run.slots)
            before = store.windows(run.id)
            while faults.stall_table:  # the table answers again
                await asyncio.sleep(0.2)
            resumed = await resume_run(context, run.id, SearchPath.of(config))
            return before, resumed
        finally:
            await servers.stop()

    before, result = asyncio.run(go())
    after = store.windows(result.run_id)
    assert after[: len(before)] == before  # nothing lost, nothing rewritten
    assert len(after) == 2 * (24 + 6)
    states = [e["data"]["status"] for e in store.events(result.run_id) if e["kind"] == "state"]
    assert states == ["running", "failed", "queued", "running", "completed"]
    assert_within_4_sigma(result, bench_truths(bench, store, result.run_id))
