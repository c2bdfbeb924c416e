"""A lot of simulated calibrations written straight to the store: for reports without the bench.

Each unit gets a random true parameter set (``ImuTruth.random``), and its
stored estimate is the truth plus normal noise of the typical 1-sigma the
simulated bench achieves (profiles/parts/SIM-IMU.yaml lists those figures).
The verdict is the production one: the part's limits evaluate each record.
Chosen units can be pushed out of limits, and some left uncalibrated with a
failed run slot, so that a report has failures, reasons and outliers to show.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass, field
from functools import cache

import numpy as np

from turncal.drivers.sim.imu_model import ImuTruth, parameter_truth
from turncal.service.calibration.records import CalibrationRecord, ParameterEstimate
from turncal.service.calibration.solver import SOLVER_VERSION
from turncal.service.calibration.units import report_scale
from turncal.service.plans.parts import PARAMETER_NAMES, TRIADS, PartLimits
from turncal.service.plans.profiles import Profile, combined_hash
from turncal.service.plans.search_path import SearchPath
from turncal.service.store import Store
from turncal.service.store.runs import ProfileRef, SlotRequest

PART = "SIM-IMU"
PROFILES = ("accel-24", "gyro-quick")
# Typical 1-sigma of an estimate on the simulated bench, in report units.
TYPICAL_SIGMA = {"accel.b": 0.005, "accel.K": 0.008, "gyro.b": 3.0, "gyro.K": 0.3}
# Typical residual RMS (report units: mg, deg/h) and condition numbers of accel-24 + gyro-quick.
TYPICAL_RESIDUAL_RMS = {"accel": 0.016, "gyro": 12.0}
TYPICAL_CONDITION = {"accel": 1.7, "gyro": 24.0}
NO_ANSWER = "IMU in slot {slot} did not answer within 5 s"


@dataclass(frozen=True)
class SimulatedUnit:
    """One unit of a simulated lot: its truth (SI) and the record stored for it, if any."""

    serial: str
    truth: dict[str, float]
    record: CalibrationRecord | None
    overrides: dict[str, float] = field(default_factory=dict)


def _typical_sigma(name: str) -> float:
    """The typical 1-sigma of ``name`` in report units (ppm on the K diagonal, mrad off it)."""
    triad, kind, axes = name.split(".")
    sigma = TYPICAL_SIGMA[f"{triad}.{kind}"]
    return sigma * 1e3 if kind == "K" and axes[0] == axes[1] else sigma


def _to_si(name: str, report: float) -> float:
    diagonal = name.endswith(("K.xx", "K.yy", "K.zz"))
    return report / report_scale(name)[0] + (1.0 if diagonal else 0.0)


def simulated_record(
    serial: str,
    run_id: int,
    truth: Mapping[str, float],
    rng: np.random.Generator,
    overrides: Mapping[str, float],
) -> CalibrationRecord:
    """A calibration record near ``truth``; ``overrides`` (report units) replace estimates or
    the residual RMS (``residual_rms.gyro``)."""
    params = {}
    for name in PARAMETER_NAMES:
        sigma = _typical_sigma(name) / report_scale(name)[0]
        estimate = truth[name] + rng.normal(0.0, sigma)
        if name in overrides:
            estimate = _to_si(name, overrides[name])
        params[name] = ParameterEstimate(float(estimate), float(sigma * rng.uniform(0.8, 1.25)))
    residual_rms = {}
    for triad in TRIADS:
        report = overrides.get(
            f"residual_rms.{triad}", TYPICAL_RESIDUAL_RMS[triad] * rng.uniform(0.7, 1.4)
        )
        residual_rms[triad] = float(report / report_scale(f"{triad}.b.x")[0])
    return CalibrationRecord(
        serial=serial,
        version=0,
        run_id=run_id,
        solver_version=SOLVER_VERSION,
        profile_hash="",
        params=params,
        residual_rms=residual_rms,
        condition=dict(TYPICAL_CONDITION),
    )


@cache
def simulated_profiles() -> list[Profile]:
    """The profiles a simulated lot's runs name (read once)."""
    shipped = SearchPath.of(environ={})
    return [shipped.profile(name) for name in PROFILES]


def shipped_limits() -> PartLimits:
    """The shipped limits of the simulated part (a station's own folders do not apply)."""
    return SearchPath.of(environ={}).part(PART)


def judge_and_store(
    store: Store, record: CalibrationRecord, limits: PartLimits, run_id: int, slot: int
) -> CalibrationRecord:
    """Judge ``record`` against ``limits`` as the run engine does, store it as the unit's next
    version and mark its run slot completed."""
    judged = limits.judge(record)
    stored = store.add_calibration(
        dataclasses.replace(judged, profile_hash=combined_hash(simulated_profiles()))
    )
    store.set_slot_status(run_id, slot, "completed")
    return stored


def recalibrate(
    store: Store,
    unit: SimulatedUnit,
    lot: str,
    seed: int,
    overrides: Mapping[str, float] | None = None,
    station: str = "SIM-C",
) -> CalibrationRecord:
    """A new version of ``unit`` from a new one-slot run of ``lot``, judged and stored."""
    profiles = simulated_profiles()
    run_id = store.create_run(
        station,
        [ProfileRef(p.name, p.hash) for p in profiles],
        combined_hash(profiles),
        {"simulated_lot": True},
        [SlotRequest(1, unit.serial, lot, PART)],
    )
    rng = np.random.default_rng(seed)
    record = simulated_record(unit.serial, run_id, unit.truth, rng, overrides or {})
    return judge_and_store(store, record, shipped_limits(), run_id, 1)


def add_simulated_lot(
    store: Store,
    lot: str,
    count: int,
    seed: int,
    out_of_limits: Mapping[int, Mapping[str, float]] | None = None,
    uncalibrated: int = 0,
    slots_per_run: int = 4,
    stations: tuple[str, ...] = ("SIM-A", "SIM-B"),
    approver: str | None = "qe-sim",
) -> list[SimulatedUnit]:
    """Register ``count`` units in ``lot`` and calibrate all but the last ``uncalibrated``.

    ``out_of_limits`` maps a unit index to report-unit overrides of its estimates.
    Units that pass are approved by ``approver`` (None: left pending). Serials
    are ``<lot>-<index>``. Returns the units in index order.
    """
    rng = np.random.default_rng(seed)
    limits = shipped_limits()
    profiles = simulated_profiles()
    profile_entries = [ProfileRef(p.name, p.hash) for p in profiles]
    overrides_by_index = dict(out_of_limits or {})
    serials = [f"{lot}-{index:04d}" for index in range(count)]
    for serial in serials:
        store.add_unit(serial, PART, lot)
    units = []
    for first in range(0, count, slots_per_run):
        batch = serials[first : first + slots_per_run]
        run_id = store.create_run(
            stations[(first // slots_per_run) % len(stations)],
            profile_entries,
            combined_hash(profiles),
            {"simulated_lot": True},
            [SlotRequest(slot, serial, lot, PART) for slot, serial in enumerate(batch, start=1)],
        )
        store.set_run_status(run_id, "running")
        for slot, serial in enumerate(batch, start=1):
            index = first + slot - 1
            truth = parameter_truth(ImuTruth.random(int(rng.integers(2**32)), serial))
            overrides = dict(overrides_by_index.get(index, {}))
            if index >= count - uncalibrated:
                store.set_slot_status(run_id, slot, "failed", NO_ANSWER.format(slot=slot))
                units.append(SimulatedUnit(serial, truth, None, overrides))
                continue
            record = simulated_record(serial, run_id, truth, rng, overrides)
            stored = judge_and_store(store, record, limits, run_id, slot)
            if stored.passed and approver is not None:
                store.review_calibration(serial, stored.version, "approve", approver)
            units.append(SimulatedUnit(serial, truth, stored, overrides))
        store.set_run_status(run_id, "completed")
    return units
