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

from drivers.imu import Imu
from drivers.turntable import Turntable
from service import kinematics
from service.calibrate import calibration_record
from service.design import check_plan
from service.profiles import Profile, predict_step_durations
from service.records import CalibrationRecord
from service.sequencer import Progress, RunAborted, Sequencer, SlotSetup, Timeouts
from service.station import StationConfig
from service.store import Store
from service.windows import SlotKinematics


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
) -> RunResult:
    """Calibrate the requested slots: run every profile, commit windows, solve each unit.

    Setting ``abort`` stops the run at the next poll; the table is brought to
    a safe stop and the run is marked aborted, its committed windows kept.
    """
    started = time.monotonic()
    busy = store.running_run(station.name)
    if busy is not None:
        raise RunError(f"table busy: run {busy['id']} is {busy['status']} on {station.name}")
    for request in requests:
        station.slot_by_id(request.slot)
        if request.slot not in imus:
            raise RunError(f"slot {request.slot} has no IMU connection")
    check = check_plan(profiles, station)
    missing = [f"{triad}: no windows in the plan" for triad, d in check.triads.items() if d is None]
    if check.errors or missing:
        raise RunError("plan refused: " + "; ".join(check.errors + missing))
    step_timeouts = [predict_step_durations(p, station.turntable.limits) for p in profiles]
    for request in requests:
        store.add_unit(request.serial, request.part, request.lot)
    profile_hash = combined_hash(profiles)
    run_id = store.create_run(
        station=station.name,
        profiles=[{"name": p.name, "hash": p.hash} for p in profiles],
        profile_hash=profile_hash,
        config=station.model_dump(mode="json"),
        slots=[(r.slot, r.serial, r.lot, r.part) for r in requests],
    )
    result = RunResult(run_id=run_id, lots={r.slot: r.lot for r in requests})
    sequencer: Sequencer | None = None
    try:
        await table.connect()
        setups = []
        for request in requests:
            imu = imus[request.slot]
            await imu.connect()
            info = await imu.identify()
            if info.serial != request.serial:
                raise RunError(
                    f"slot {request.slot}: IMU reports serial {info.serial}, "
                    f"expected {request.serial}"
                )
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
            on_progress=on_progress,
            abort=abort,
        )
        store.set_run_status(run_id, "running")
        await sequencer.run(profiles, step_timeouts)
    except RunAborted as error:
        store.set_run_status(run_id, "aborted", str(error))
        raise RunError(f"run {run_id} aborted: {error}") from None
    except (asyncio.CancelledError, KeyboardInterrupt):
        store.set_run_status(run_id, "aborted", "interrupted by the operator")
        raise
    except Exception as error:
        reason = f"{type(error).__name__}: {error}"
        if sequencer is not None and sequencer.safe_stop_failure:
            reason += f"; {sequencer.safe_stop_failure}"
        store.set_run_status(run_id, "failed", reason)
        raise RunError(f"run {run_id} failed: {reason}") from error
    finally:
        await _close_links(table, imus.values(), station.turntable.timeout_s)
    if station.store.keep_raw and raw_dir is not None:
        raw_path = raw_dir / f"run-{run_id}.npz"
        store.set_run_raw(run_id, str(raw_path), _write_raw(raw_path, sequencer))
    try:
        result.calibrations = solve_run(store, run_id)
    except Exception as error:
        store.set_run_status(run_id, "failed", f"solve failed: {error}")
        raise RunError(f"run {run_id}: solve failed: {error}") from error
    store.set_run_status(run_id, "completed")
    result.wall_s = time.monotonic() - started
    result.dwell_s = sequencer.stats.dwell_s
    result.samples = sequencer.stats.samples
    return result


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
        record = calibration_record(
            slot["serial"], run_id, run["profile_hash"], windows, bias_drift
        )
        calibrations[slot["slot"]] = store.add_calibration(record)
    return calibrations
