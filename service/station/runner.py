"""One calibration run from start to result: units, run record, sequencer, raw file, solve.

The caller supplies connected-or-connectable drivers; this module knows
nothing of where they come from (simulator, serial port, TCP).
"""

from __future__ import annotations

import asyncio
import contextlib
import hashlib
import io
import time
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from turncal.drivers.imu import Imu, ImuError
from turncal.drivers.turntable import Turntable
from turncal.service.calibration import kinematics
from turncal.service.calibration.calibrate import calibration_record
from turncal.service.calibration.records import CalibrationRecord
from turncal.service.calibration.windows import SlotKinematics
from turncal.service.plans.design import check_plan
from turncal.service.plans.profiles import Profile, predict_step_durations
from turncal.service.plans.station_file import StationConfig
from turncal.service.station.sequencer import (
    Progress,
    RunAborted,
    RunControl,
    RunHooks,
    Sequencer,
    SlotSetup,
    Timeouts,
)
from turncal.service.store import Store


class RunError(RuntimeError):
    """A run could not start or did not complete; the message says why."""


@dataclass(frozen=True)
class SlotRequest:
    """A unit to calibrate: which fixture slot, its serial, lot and part number."""

    slot: int
    serial: str
    lot: str = ""
    part: str = ""


@dataclass
class RunResult:
    """What a finished run produced: one calibration per slot."""

    run_id: int
    calibrations: dict[int, CalibrationRecord] = field(default_factory=dict)
    lots: dict[int, str] = field(default_factory=dict)
    wall_s: float = 0.0
    dwell_s: float = 0.0
    samples: int = 0

    def as_json(self, truths: Mapping[int, Mapping[str, float]] | None = None) -> dict[str, Any]:
        """The ``--json`` result format of DESIGN.md section 8."""
        units = []
        for slot, record in sorted(self.calibrations.items()):
            params: dict[str, dict[str, float]] = {}
            for name, value in record.params.items():
                entry = {"estimate": value.estimate, "sigma": value.sigma}
                if truths is not None and slot in truths:
                    entry["true"] = truths[slot][name]
                params[name] = entry
            units.append(
                {
                    "slot": slot,
                    "serial": record.serial,
                    "lot": self.lots.get(slot, ""),
                    "version": record.version,
                    "params": params,
                    "residual_rms": record.residual_rms,
                    "condition": record.condition,
                }
            )
        return {"run_id": self.run_id, "units": units, "wall_s": self.wall_s}


def slot_kinematics(station: StationConfig, slot_id: int) -> SlotKinematics:
    """References of one slot from the station's site, geometry, mounting and lever arm."""
    site = station.site
    table = station.turntable
    slot = station.slot_by_id(slot_id)
    signs = (table.signs[0], table.signs[1], table.signs[2])
    zeros = (table.zero_offset_deg[0], table.zero_offset_deg[1], table.zero_offset_deg[2])
    return SlotKinematics(
        geometry=kinematics.Geometry(table.geometry, signs, zeros),
        g_local=site.g_local or kinematics.normal_gravity(site.latitude_deg, site.height_m),
        earth_rate_n=kinematics.earth_rate_local(site.latitude_deg),
        mounting=kinematics.mounting_matrix(slot.mounting_deg),
        lever_arm_m=np.asarray(slot.lever_arm_m, dtype=float),
    )


def combined_hash(profiles: Sequence[Profile]) -> str:
    """One hash over the run's profiles, in order."""
    return hashlib.sha256("".join(p.hash for p in profiles).encode()).hexdigest()


def _write_raw(path: Path, sequencer: Sequencer) -> str:
    arrays = {}
    for slot, stream in sequencer.streams.items():
        for name, values in stream.concatenated().items():
            arrays[f"slot{slot}/{name}"] = values
    buffer = io.BytesIO()
    np.savez_compressed(buffer, **arrays)  # type: ignore[arg-type]
    data = buffer.getvalue()
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(data)
    return hashlib.sha256(data).hexdigest()


class RunJournal:
    """Where a run's state changes go: the store here; the station service also publishes them."""

    def __init__(self, store: Store, run_id: int) -> None:
        self.store = store
        self.run_id = run_id

    def state(self, status: str, reason: str | None = None) -> None:
        """The run moved to ``status``."""
        self.store.set_run_status(self.run_id, status, reason)

    def slot(self, slot: int, status: str, reason: str | None = None) -> None:
        """One slot moved to ``status`` (pending, running, completed, failed)."""
        self.store.set_slot_status(self.run_id, slot, status, reason)


Judge = Callable[[CalibrationRecord, str], CalibrationRecord]
"""Applies a part's pass/fail limits to a new calibration: (record, part) -> judged record."""


def plan_step_timeouts(
    station: StationConfig, requests: Sequence[SlotRequest], profiles: Sequence[Profile]
) -> list[list[float]]:
    """Check the slots and the plan before anything moves; each step's predicted motion time (s)."""
    for request in requests:
        station.slot_by_id(request.slot)
    check = check_plan(profiles, station)
    missing = [f"{triad}: no windows in the plan" for triad, d in check.triads.items() if d is None]
    if check.errors or missing:
        raise RunError("plan refused: " + "; ".join(check.errors + missing))
    return [predict_step_durations(p, station.turntable.limits) for p in profiles]


def register_run(
    store: Store,
    station: StationConfig,
    requests: Sequence[SlotRequest],
    profiles: Sequence[Profile],
    request: dict[str, Any] | None = None,
    created_by: str | None = None,
    idempotency: tuple[str, str] | None = None,
) -> int:
    """Register the units and queue the run; its id."""
    for slot_request in requests:
        store.add_unit(slot_request.serial, slot_request.part, slot_request.lot)
    return store.create_run(
        station=station.name,
        profiles=[{"name": p.name, "hash": p.hash} for p in profiles],
        profile_hash=combined_hash(profiles),
        config=station.model_dump(mode="json"),
        slots=[(r.slot, r.serial, r.lot, r.part) for r in requests],
        request=request,
        created_by=created_by,
        idempotency=idempotency,
    )


async def execute_run(
    station: StationConfig,
    store: Store,
    table: Turntable,
    imus: Mapping[int, Imu],
    requests: Sequence[SlotRequest],
    profiles: Sequence[Profile],
    raw_dir: Path | None = None,
    on_progress: Callable[[Progress], None] | None = None,
    abort: asyncio.Event | None = None,
    judge: Judge | None = None,
) -> RunResult:
    """Calibrate the requested slots: connect, run every profile, commit windows, solve, close.

    Setting ``abort`` stops the run at the next poll; the table is brought to
    a safe stop and the run is marked aborted, its committed windows kept.
    ``judge`` puts each slot's part verdict on its calibration (None: no verdict).
    """
    started = time.monotonic()
    busy = store.running_run(station.name)
    if busy is not None:
        raise RunError(f"table busy: run {busy['id']} is {busy['status']} on {station.name}")
    plan_step_timeouts(station, requests, profiles)
    run_id = register_run(store, station, requests, profiles)
    journal = RunJournal(store, run_id)
    try:
        try:
            await table.connect()
            for request in requests:
                if request.slot in imus:
                    await imus[request.slot].connect()
        except Exception as error:
            journal.state("failed", f"{type(error).__name__}: {error}")
            raise RunError(f"run {run_id} failed: {error}") from error
        result = await carry_out_run(
            station,
            store,
            table,
            imus,
            run_id,
            profiles,
            raw_dir=raw_dir,
            hooks=RunHooks(progress=on_progress),
            control=RunControl(abort=abort or asyncio.Event()),
            judge=judge,
        )
    finally:
        await _close_links(table, imus.values(), station.turntable.timeout_s)
    result.wall_s = time.monotonic() - started
    return result


async def carry_out_run(
    station: StationConfig,
    store: Store,
    table: Turntable,
    imus: Mapping[int, Imu],
    run_id: int,
    profiles: Sequence[Profile],
    raw_dir: Path | None = None,
    hooks: RunHooks | None = None,
    control: RunControl | None = None,
    journal: RunJournal | None = None,
    judge: Judge | None = None,
    skip_steps: int = 0,
) -> RunResult:
    """Run a queued (or resumed) run on connected drivers: identify, sequence, solve, judge.

    A slot whose IMU is missing, does not answer or reports another serial
    fails alone, with the reason; the run fails when no slot is left. The
    first ``skip_steps`` steps are taken as done (their windows committed).
    """
    started = time.monotonic()
    journal = journal or RunJournal(store, run_id)
    control = control or RunControl()
    run = store.run(run_id)
    requests = [
        SlotRequest(slot["slot"], slot["serial"], slot["lot"], slot["part"])
        for slot in run["slots"]
        if slot["status"] != "failed"
    ]
    result = RunResult(run_id=run_id, lots={r.slot: r.lot for r in requests})
    sequencer: Sequencer | None = None
    try:
        step_timeouts = plan_step_timeouts(station, requests, profiles)
        setups = await _ready_slots(station, imus, requests, journal)
        if not setups:
            raise RunError("no slot is ready: " + "; ".join(_slot_reasons(store, run_id)))
        sequencer = Sequencer(
            table,
            setups,
            store,
            run_id,
            poll_interval_s=station.turntable.poll_interval_s,
            timeouts=Timeouts(
                command_s=station.turntable.timeout_s,
                safe_stop_retry_s=station.turntable.safe_stop_retry_s,
            ),
            keep_raw=station.store.keep_raw,
            hooks=hooks,
            control=control,
        )
        journal.state("running")
        await sequencer.run(profiles, step_timeouts, skip_steps)
    except RunAborted as error:
        if control.interrupt.is_set():
            journal.state("interrupted", "the service stopped during the run")
            raise RunError(f"run {run_id} interrupted: the service stopped") from None
        _end_slots(journal, setups_of(sequencer), "run aborted")
        journal.state("aborted", str(error))
        raise RunError(f"run {run_id} aborted: {error}") from None
    except (asyncio.CancelledError, KeyboardInterrupt):
        journal.state("aborted", "interrupted by the operator")
        raise
    except Exception as error:
        reason = str(error) if isinstance(error, RunError) else f"{type(error).__name__}: {error}"
        if sequencer is not None and sequencer.safe_stop_failure:
            reason += f"; {sequencer.safe_stop_failure}"
        _end_slots(journal, setups_of(sequencer), f"run failed: {reason}")
        journal.state("failed", reason)
        raise RunError(f"run {run_id} failed: {reason}") from error
    if station.store.keep_raw and raw_dir is not None:
        name = (
            f"run-{run_id}.npz"
            if skip_steps == 0
            else f"run-{run_id}-from-step-{skip_steps + 1}.npz"
        )
        raw_path = raw_dir / name
        store.set_run_raw(run_id, str(raw_path), _write_raw(raw_path, sequencer))
    result.calibrations = _solve_slots(
        store, run_id, [s.slot for s in sequencer.slots], journal, judge
    )
    if not result.calibrations:
        reason = "no unit calibrated: " + "; ".join(_slot_reasons(store, run_id))
        journal.state("failed", reason)
        raise RunError(f"run {run_id} failed: {reason}")
    journal.state("completed")
    result.wall_s = time.monotonic() - started
    result.dwell_s = sequencer.stats.dwell_s
    result.samples = sequencer.stats.samples
    return result


async def _ready_slots(
    station: StationConfig,
    imus: Mapping[int, Imu],
    requests: Sequence[SlotRequest],
    journal: RunJournal,
) -> list[SlotSetup]:
    """The slots whose IMU answers with the requested serial; the others fail with the reason."""
    setups = []
    timeout_s = station.turntable.timeout_s * 5
    for request in requests:
        imu = imus.get(request.slot)
        if imu is None:
            journal.slot(request.slot, "failed", f"slot {request.slot} has no IMU connection")
            continue
        try:
            async with asyncio.timeout(timeout_s):
                info = await imu.identify()
        except (ImuError, TimeoutError) as error:
            reason = f"slot {request.slot}: IMU did not identify: {error or 'no reply'}"
            journal.slot(request.slot, "failed", reason)
            continue
        if info.serial != request.serial:
            reason = (
                f"slot {request.slot}: IMU reports serial {info.serial}, expected {request.serial}"
            )
            journal.slot(request.slot, "failed", reason)
            continue
        journal.slot(request.slot, "running")
        slot = station.slot_by_id(request.slot)
        setups.append(
            SlotSetup(
                request.slot,
                request.serial,
                imu,
                slot.rate_hz,
                slot_kinematics(station, request.slot),
            )
        )
    return setups


def setups_of(sequencer: Sequencer | None) -> list[int]:
    """The slots a sequencer was running (none before it was built)."""
    return [] if sequencer is None else [setup.slot for setup in sequencer.slots]


def _end_slots(journal: RunJournal, slots: Sequence[int], reason: str) -> None:
    for slot in slots:
        journal.slot(slot, "failed", reason)


def _slot_reasons(store: Store, run_id: int) -> list[str]:
    return [slot["reason"] for slot in store.run(run_id)["slots"] if slot["reason"]]


def _solve_slots(
    store: Store,
    run_id: int,
    slots: Sequence[int],
    journal: RunJournal,
    judge: Judge | None,
) -> dict[int, CalibrationRecord]:
    """Solve each slot, judge it against its part's limits, store it; a failing slot fails alone."""
    run = store.run(run_id)
    bias_drift = bool(run["config"].get("solver", {}).get("bias_drift", True))
    calibrations = {}
    for slot in run["slots"]:
        if slot["slot"] not in slots:
            continue
        try:
            windows = store.windows(run_id, slot=slot["slot"])
            record = calibration_record(
                slot["serial"], run_id, run["profile_hash"], windows, bias_drift
            )
            if judge is not None:
                record = judge(record, slot["part"])
            calibrations[slot["slot"]] = store.add_calibration(record)
        except Exception as error:
            journal.slot(slot["slot"], "failed", f"solve failed: {type(error).__name__}: {error}")
            continue
        journal.slot(slot["slot"], "completed")
    return calibrations


async def _close_links(table: Turntable, imus: Iterable[Imu], timeout_s: float) -> None:
    """Close every link after a run, whatever happened; a device that hangs is left behind."""
    links: list[Imu | Turntable] = [*imus, table]
    for link in links:
        with contextlib.suppress(Exception):
            await asyncio.wait_for(link.close(), timeout_s)


def solve_run(store: Store, run_id: int) -> dict[int, CalibrationRecord]:
    """Solve every slot of a stored run; each call writes a new version per unit.

    The solver options are the ones the run was recorded with.
    """
    run = store.run(run_id)
    bias_drift = bool(run["config"].get("solver", {}).get("bias_drift", True))
    calibrations = {}
    for slot in run["slots"]:
        windows = store.windows(run_id, slot=slot["slot"])
        if not windows:
            continue
        record = calibration_record(
            slot["serial"], run_id, run["profile_hash"], windows, bias_drift
        )
        calibrations[slot["slot"]] = store.add_calibration(record)
    return calibrations
