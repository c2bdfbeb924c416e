"""One calibration run from queue to result: slots identified, sequenced, solved, judged.

The command line (``execute_run``) and the station service's engine
(``carry_out_run`` on a queued or resumed run) both run through here. The
caller supplies the drivers; this module knows nothing of where they come
from (simulator, serial port, TCP).
"""

from __future__ import annotations

import asyncio
import contextlib
import dataclasses
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

from turncal.drivers.chamber import Chamber
from turncal.drivers.imu import Imu, ImuError
from turncal.drivers.turntable import Turntable
from turncal.service.calibration.calibrate import calibration_record
from turncal.service.calibration.records import CalibrationRecord, SolverMode, WindowRecord
from turncal.service.calibration.verification import Verification
from turncal.service.plans.acceptance import CheckedPlan
from turncal.service.plans.parts import PartLimits
from turncal.service.plans.station_file import (
    SolverConfig,
    StationConfig,
    parse_station,
    slot_kinematics,
)
from turncal.service.station.chamber_watch import ChamberWatch
from turncal.service.station.connections import StationDrivers
from turncal.service.station.raw_file import RawWriter
from turncal.service.station.recorder import RunRecorder
from turncal.service.station.run_compensation import neutralise_unit, restore_units
from turncal.service.station.run_control import (
    RunAborted,
    RunControl,
    RunHooks,
    SlotSetup,
    Timeouts,
)
from turncal.service.station.sequencer import Sequencer
from turncal.service.station.unit_compensation import Found
from turncal.service.station.verify import verify_slots
from turncal.service.store import Store
from turncal.service.store.runs import ProfileRef, RunRecord, RunRequest, RunSlot, SlotRequest


class RunError(RuntimeError):
    """A run could not start or did not complete; the message says why."""


RUN_FAILED = "run failed: "
"""How the reason of a slot failed with its run begins (resuming the run revives it)."""

PartLookup = Callable[[str], PartLimits]
"""The limits file of a part number: its pass/fail limits and the noise its datasheet states."""


@dataclass(frozen=True)
class RunContext:
    """Where runs happen: the station file, its drivers, the store, the raw-file folder,
    and where part numbers' limits files are found (None: no verdicts, no stated noise)."""

    station: StationConfig
    drivers: StationDrivers
    store: Store
    raw_dir: Path | None = None
    parts: PartLookup | None = None


@dataclass
class RunResult:
    """What a finished run produced: a calibration per calibrated slot, a reason per failed one."""

    run_id: int
    calibrations: dict[int, CalibrationRecord] = field(default_factory=dict)
    verifications: dict[int, Verification] = field(default_factory=dict)
    failed_slots: dict[int, str] = field(default_factory=dict)
    lots: dict[int, str] = field(default_factory=dict)
    wall_s: float = 0.0
    dwell_s: float = 0.0
    samples: int = 0


def queue_run(
    context: RunContext,
    requests: Sequence[SlotRequest],
    plan: CheckedPlan,
    request: RunRequest | None = None,
    created_by: str | None = None,
    idempotency: tuple[str, str] | None = None,
) -> int:
    """Register the units and queue the run; its id. Every slot must be one of the station's."""
    station, store = context.station, context.store
    if request is not None:
        station = station.with_solver_mode(request.mode)
    for slot_request in requests:
        station.slot_by_id(slot_request.slot)
    for slot_request in requests:
        store.add_unit(slot_request.serial, slot_request.part, slot_request.lot)
    return store.create_run(
        station=station.name,
        profiles=[ProfileRef(p.name, p.hash) for p in plan.profiles],
        profile_hash=plan.profile_hash,
        config=station.model_dump(mode="json"),
        slots=requests,
        request=request,
        created_by=created_by,
        idempotency=idempotency,
    )


async def execute_run(
    context: RunContext,
    requests: Sequence[SlotRequest],
    plan: CheckedPlan,
    hooks: RunHooks | None = None,
    control: RunControl | None = None,
    request: RunRequest | None = None,
) -> RunResult:
    """Queue a run, connect, carry it out, close the links: the command line's whole run.

    Setting ``control.abort`` stops the run at the next poll; the table is
    brought to a safe stop and the run is marked aborted, its windows kept.
    """
    refuse_if_busy(context)
    run_id = queue_run(context, requests, plan, request=request)
    return await run_on_links(context, run_id, plan, hooks, control)


def refuse_if_busy(context: RunContext) -> None:
    """RunError when another run holds the station's table."""
    busy = context.store.running_run(context.station.name)
    if busy is not None:
        raise RunError(f"table busy: run {busy.id} is {busy.status} on {context.station.name}")


async def run_on_links(
    context: RunContext,
    run_id: int,
    plan: CheckedPlan,
    hooks: RunHooks | None = None,
    control: RunControl | None = None,
    skip_steps: int = 0,
) -> RunResult:
    """Connect the table and the IMUs of the run's live slots, carry the queued run out
    (its first ``skip_steps`` steps taken as done), close the links."""
    started = time.monotonic()
    store, drivers = context.store, context.drivers
    recorder = RunRecorder(store, run_id)
    live = [s.slot for s in store.run(run_id).slots if s.status != "failed"]
    links: list[Imu | Turntable | Chamber] = [drivers.turntable]
    links += [drivers.imus[slot] for slot in live if slot in drivers.imus]
    if drivers.chamber is not None:
        links.append(drivers.chamber)
    try:
        try:
            for link in links:
                await link.connect()
        except Exception as error:
            recorder.state("failed", f"{type(error).__name__}: {error}")
            raise RunError(f"run {run_id} failed: {error}") from error
        result = await carry_out_run(
            context, run_id, plan, hooks, control, recorder, skip_steps=skip_steps
        )
    finally:
        await close_links(links, context.station.turntable.timeout_s)
    result.wall_s = time.monotonic() - started
    return result


async def carry_out_run(
    context: RunContext,
    run_id: int,
    plan: CheckedPlan,
    hooks: RunHooks | None = None,
    control: RunControl | None = None,
    recorder: RunRecorder | None = None,
    skip_steps: int = 0,
) -> RunResult:
    """Run a queued (or resumed) run on connected drivers: identify, sequence, solve, judge.

    A slot whose IMU is missing, does not answer or reports another serial
    fails alone, with the reason; the run fails when no slot is left. The
    first ``skip_steps`` steps are taken as done (their windows committed).
    """
    started = time.monotonic()
    station, store = context.station, context.store
    recorder = recorder or RunRecorder(store, run_id)
    control = control or RunControl()
    hooks = journaled_links(hooks or RunHooks(), recorder)
    hooks = dataclasses.replace(hooks, slot_failed=_failing_alone(recorder, hooks.slot_failed))
    run = store.run(run_id)
    requests = [
        SlotRequest(slot.slot, slot.serial, slot.lot, slot.part)
        for slot in run.slots
        if slot.status != "failed"
    ]
    result = RunResult(run_id=run_id, lots={r.slot: r.lot for r in requests})
    verify = run.request is not None and run.request.verify
    sequencer: Sequencer | None = None
    raw = None
    if station.store.keep_raw and context.raw_dir is not None:
        raw = RawWriter(context.raw_dir / f"run-{run_id}.raw")  # a resumed run appends
    neutral: dict[int, Found] = {}
    chamber, chamber_config = context.drivers.chamber, station.chamber
    watch = None
    if chamber is not None and chamber_config is not None:
        watch = ChamberWatch(chamber, chamber_config)
    try:
        setups = await _ready_slots(context, run, requests, recorder, hooks, neutral, verify)
        if not setups:
            raise RunError("no slot is ready: " + "; ".join(_slot_reasons(store.run(run_id))))
        sequencer = Sequencer(
            context.drivers.turntable,
            setups,
            store,
            run_id,
            poll_interval_s=station.turntable.poll_interval_s,
            timeouts=Timeouts(
                command_s=station.turntable.timeout_s,
                safe_stop_retry_s=station.turntable.safe_stop_retry_s,
                link_grace_s=station.turntable.link_grace_s,
            ),
            raw=raw,
            hooks=hooks,
            control=control,
            chamber=watch,
        )
        if control.abort.is_set():  # asked while the run was still queued
            raise RunAborted("aborted by request")
        recorder.state("running")
        await sequencer.run(plan, skip_steps)
    except RunAborted as error:
        if control.interrupt.is_set():
            recorder.state("interrupted", "the service stopped during the run")
            raise RunError(f"run {run_id} interrupted: the service stopped") from None
        _end_slots(recorder, sequencer, "run aborted")
        recorder.state("aborted", str(error))
        raise RunError(f"run {run_id} aborted: {error}") from None
    except (asyncio.CancelledError, KeyboardInterrupt):
        recorder.state("aborted", "interrupted by the operator")
        raise
    except Exception as error:
        reason = str(error) if isinstance(error, RunError) else f"{type(error).__name__}: {error}"
        if sequencer is not None and sequencer.safe_stop_failure:
            reason += f"; {sequencer.safe_stop_failure}"
        _end_slots(recorder, sequencer, RUN_FAILED + reason)
        recorder.state("failed", reason)
        raise RunError(f"run {run_id} failed: {reason}") from error
    finally:
        if raw is not None:  # whatever happened, what arrived is kept and recorded
            store.set_run_raw(run_id, str(raw.path), raw.close())
        timeout_s = station.turntable.timeout_s * 5
        await restore_units(store, context.drivers.imus, timeout_s, run, neutral, recorder)
        if watch is not None and watch.readings:
            recorder.event("chamber", watch.summary())
    slots = [s.slot for s in sequencer.slots]
    if verify:
        result.verifications = await verify_slots(store, run_id, slots, recorder)
    else:
        result.calibrations = await _solve_slots(context, run_id, slots, recorder)
    run = store.run(run_id)
    result.failed_slots = {s.slot: s.reason or "failed" for s in run.slots if s.status == "failed"}
    if not result.calibrations and not result.verifications:
        what = "verified" if verify else "calibrated"
        reason = f"no unit {what}: " + "; ".join(_slot_reasons(run))
        recorder.state("failed", reason)
        raise RunError(f"run {run_id} failed: {reason}")
    recorder.state("completed")
    result.wall_s = time.monotonic() - started
    result.dwell_s = sequencer.stats.dwell_s
    result.samples = sequencer.readers.samples
    return result


async def _identify(imu: Imu, serial: str, timeout_s: float) -> str | None:
    """None when the IMU answers with ``serial`` (reconnecting once); else why not."""
    for attempt in range(2):
        try:
            if attempt:
                with contextlib.suppress(Exception):
                    await imu.close()
                async with asyncio.timeout(timeout_s):
                    await imu.connect()
            async with asyncio.timeout(timeout_s):
                info = await imu.identify()
        except (ImuError, OSError, TimeoutError) as error:
            problem = f"IMU did not identify: {error or type(error).__name__}"
            continue
        if info.serial != serial:
            return f"IMU reports serial {info.serial}, expected {serial}"
        return None
    return problem


async def _ready_slots(
    context: RunContext,
    run: RunRecord,
    requests: Sequence[SlotRequest],
    recorder: RunRecorder,
    hooks: RunHooks,
    neutral: dict[int, Found],
    verify: bool,
) -> list[SlotSetup]:
    """The slots whose IMU answers with the requested serial; the others fail with the reason.

    Unless the run verifies, a unit's own compensation is set to identity first, what it
    held journaled (the first time) and kept in ``neutral`` to be put back.
    """
    setups = []
    station = context.station
    events = [] if verify else context.store.events(run.id)
    timeout_s = station.turntable.timeout_s * 5
    for request in requests:
        imu = context.drivers.imus.get(request.slot)
        problem = (
            "no IMU connection" if imu is None else await _identify(imu, request.serial, timeout_s)
        )
        if imu is not None and problem is None and not verify:
            problem = await neutralise_unit(
                context.store, timeout_s, run, request, imu, events, recorder, neutral
            )
        if hooks.link is not None:
            hooks.link(request.slot, problem)
        if imu is None or problem is not None:
            recorder.slot(request.slot, "failed", f"slot {request.slot}: {problem}")
            continue
        recorder.slot(request.slot, "running")
        config = station.slot_by_id(request.slot)
        grace_s = (
            station.turntable.link_grace_s if config.link_grace_s is None else config.link_grace_s
        )
        kinematics = slot_kinematics(station, request.slot)
        setups.append(
            SlotSetup(request.slot, request.serial, imu, config.rate_hz, kinematics, grace_s)
        )
    return setups


def journaled_links(hooks: RunHooks, recorder: RunRecorder) -> RunHooks:
    """``hooks`` that also journal each link fault ridden through and each soak as a run
    event (``table-link``, ``imu-link``, ``soak``)."""
    given_table, given_imu, given_soaked = hooks.table_link, hooks.imu_link, hooks.soaked

    def table_link(fault: str, down_s: float) -> None:
        recorder.event("table-link", {"fault": fault, "down_s": round(down_s, 3)})
        if given_table is not None:
            given_table(fault, down_s)

    def imu_link(slot: int, fault: str, down_s: float) -> None:
        recorder.event("imu-link", {"slot": slot, "fault": fault, "down_s": round(down_s, 3)})
        if given_imu is not None:
            given_imu(slot, fault, down_s)

    def soaked(summary: dict[str, object]) -> None:
        recorder.event("soak", summary)
        if given_soaked is not None:
            given_soaked(summary)

    return dataclasses.replace(hooks, table_link=table_link, imu_link=imu_link, soaked=soaked)


def _failing_alone(
    recorder: RunRecorder, given: Callable[[int, str], None] | None
) -> Callable[[int, str], None]:
    """A ``slot_failed`` hook that records the slot as failed (and calls ``given``)."""

    def slot_failed(slot: int, reason: str) -> None:
        recorder.slot(slot, "failed", reason)
        if given is not None:
            given(slot, reason)

    return slot_failed


def _end_slots(recorder: RunRecorder, sequencer: Sequencer | None, reason: str) -> None:
    """Fail the slots a sequencer was running (none before it was built)."""
    for setup in [] if sequencer is None else sequencer.slots:
        recorder.slot(setup.slot, "failed", reason)


def _slot_reasons(run: RunRecord) -> list[str]:
    return [slot.reason for slot in run.slots if slot.reason]


def recorded_station(run: RunRecord) -> StationConfig:
    """The station file a run recorded (its solver options are the run's)."""
    return parse_station(run.config, f"station file of run {run.id}")


async def _solve_slots(
    context: RunContext, run_id: int, slots: Sequence[int], recorder: RunRecorder
) -> dict[int, CalibrationRecord]:
    """Solve each slot, judge it against its part's limits, store it; a failing slot fails alone.

    The least squares run in a worker thread: they take seconds, and the service's
    event loop must go on answering meanwhile. The store is read and written here.
    """
    store = context.store
    run = store.run(run_id)
    solver = recorded_station(run).solver
    calibrations = {}
    for slot in run.slots:
        if slot.slot not in slots:
            continue
        limits = _part_limits(slot, context.parts)
        windows = store.windows(run.id, slot=slot.slot)
        try:
            record = await asyncio.to_thread(_solve_slot, windows, run, slot, solver, limits)
            calibrations[slot.slot] = store.add_calibration(record)
        except Exception as error:
            recorder.slot(slot.slot, "failed", f"solve failed: {type(error).__name__}: {error}")
            continue
        recorder.slot(slot.slot, "completed")
    return calibrations


def _part_limits(slot: RunSlot, parts: PartLookup | None) -> PartLimits | None:
    """The slot's part limits (None without a part, or when limits are not looked up)."""
    return None if parts is None or not slot.part else parts(slot.part)


def _solve_slot(
    windows: Sequence[WindowRecord],
    run: RunRecord,
    slot: RunSlot,
    solver: SolverConfig,
    limits: PartLimits | None,
) -> CalibrationRecord:
    """One slot's calibration from its windows, with its part's stated noise and verdict
    (when it has part limits)."""
    noise = None if limits is None else limits.noise
    record = calibration_record(
        slot.serial, run.id, run.profile_hash, windows, solver.bias_drift, noise, solver.mode
    )
    return record if limits is None else limits.judge(record)


async def close_links(links: Iterable[Imu | Turntable | Chamber], timeout_s: float) -> None:
    """Close every link after a run, whatever happened; a device that hangs is left behind."""
    for link in links:
        with contextlib.suppress(Exception):
            await asyncio.wait_for(link.close(), timeout_s)


def solve_run(
    store: Store, run_id: int, parts: PartLookup | None = None, mode: SolverMode | None = None
) -> dict[int, CalibrationRecord]:
    """Solve every slot of a stored run; each call writes a new version per unit.

    The solver options are the ones the run was recorded with, but for ``mode``
    when given; ``parts`` gives each slot's part limits (its stated noise and its
    verdict), None neither.
    """
    run = store.run(run_id)
    solver = recorded_station(run).solver
    if mode is not None:
        solver = solver.model_copy(update={"mode": mode})
    calibrations = {}
    counts, _ = store.window_counts(run_id)
    for slot in run.slots:
        if counts.get(slot.slot, 0) == 0:
            continue
        windows = store.windows(run.id, slot=slot.slot)
        record = _solve_slot(windows, run, slot, solver, _part_limits(slot, parts))
        calibrations[slot.slot] = store.add_calibration(record)
    return calibrations
