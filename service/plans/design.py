"""Check a plan before anything moves: predicted design matrices, rank, condition, sigmas.

``check_plan`` reports (``turncal profile check``); ``accept_plan`` is the one
check every run passes, and its ``CheckedPlan`` travels with the run.

Rows come from the kinematics of the planned steps (never from nominal
numbers); predicted window noise is ``density / sqrt(dwell)`` from the IMU's
noise spec. Report units: accel bias mg, gyro bias deg/h, K ppm (diagonal), mrad (off-diagonal).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from turncal.service.calibration import kinematics
from turncal.service.calibration.kinematics import Geometry
from turncal.service.calibration.solver import (
    design_condition,
    design_matrix,
    parameter_covariance,
    parameter_names,
)
from turncal.service.calibration.units import report_scale
from turncal.service.plans.profiles import (
    Profile,
    RateStep,
    StaticStep,
    check_limits,
    combined_hash,
    predict_step_durations,
)
from turncal.service.plans.station_file import StationConfig, g_local

FloatArray = NDArray[np.float64]
G_STANDARD = 9.80665
DEG = np.pi / 180.0


class NoiseSpecError(ValueError):
    """An ``--imu-noise`` specification that cannot be read."""


@dataclass(frozen=True)
class NoiseSpec:
    """White-noise densities: accel in ug/sqrt(Hz), gyro in deg/s/sqrt(Hz)."""

    accel_ug: float = 100.0
    gyro_dps: float = 0.005

    @classmethod
    def parse(cls, text: str) -> NoiseSpec:
        """``accel_ug=100,gyro_dps=0.005`` (either key may be left out)."""
        values: dict[str, float] = {}
        for item in filter(None, (part.strip() for part in text.split(","))):
            key, _, value = item.partition("=")
            if key not in ("accel_ug", "gyro_dps"):
                raise NoiseSpecError(f"unknown noise key {key!r}: use accel_ug= and gyro_dps=")
            try:
                values[key] = float(value)
            except ValueError:
                raise NoiseSpecError(f"{key}: {value!r} is not a number") from None
            if not np.isfinite(values[key]) or values[key] <= 0:
                raise NoiseSpecError(f"{key}: must be a positive number, got {value!r}")
        return cls(**values)


@dataclass(frozen=True)
class TriadDesign:
    """Predicted design of one triad: rows, rank, condition, 1-sigma per parameter."""

    rows: int
    rank: int
    condition: float
    sigma: dict[str, float]


@dataclass(frozen=True)
class PlanCheck:
    """Everything ``turncal profile check`` shows; ``errors`` non-empty means refused."""

    triads: dict[str, TriadDesign | None]
    total_time_s: float
    dwell_s: float
    errors: list[str]


def _mean_body_rate(geometry: Geometry, step: RateStep, accel_deg_s2: float) -> FloatArray:
    """Mean table rate over the planned window (rad/s, body), from the start angles."""
    rates = np.asarray(step.rates_deg_s)
    ramp_travel = np.sign(rates) * rates**2 / (2 * accel_deg_s2)
    window_start = np.asarray(step.start_deg) + ramp_travel + rates * step.spin_up_s
    time = np.linspace(0.0, step.dwell_s, 2001)
    angles = window_start + np.outer(time, rates)
    gimbal_rates = np.broadcast_to(geometry.gimbal_rates_rad(rates), angles.shape)
    rate = kinematics.body_rate(geometry, geometry.gimbal_angles_rad(angles), gimbal_rates)
    return np.asarray(rate.mean(axis=0), dtype=np.float64)


Row = tuple[FloatArray, float, float]
"""(reference in SI units, dwell s, predicted window mid time s)."""


def _references(profiles: Sequence[Profile], station: StationConfig) -> tuple[list[Row], list[Row]]:
    """Rows for the accel and the gyro triads, in SI units."""
    table = station.turntable
    geometry = Geometry(table.geometry, (table.signs[0], table.signs[1], table.signs[2]))
    g = g_local(station.site)
    earth = kinematics.earth_rate_local(station.site.latitude_deg)
    accel_limit = min(axis.accel_max_deg_s2 for axis in table.limits.axes())
    accel_rows: list[Row] = []
    gyro_rows: list[Row] = []
    elapsed = 0.0
    for profile in profiles:
        durations = predict_step_durations(profile, table.limits)
        for step, duration in zip(profile.steps, durations, strict=True):
            elapsed += duration
            middle = elapsed - step.dwell_s / 2
            if isinstance(step, StaticStep):
                attitude = kinematics.C_nb(geometry, geometry.gimbal_angles_rad(step.angles_deg))
                force = kinematics.specific_force_body(attitude, g)
                accel_rows.append((force, step.dwell_s, middle))
                gyro_rows.append((attitude.T @ earth, step.dwell_s, middle))
            else:
                table_rate = _mean_body_rate(geometry, step, accel_limit)
                start = kinematics.C_nb(geometry, geometry.gimbal_angles_rad(step.start_deg))
                gyro_rows.append((start.T @ earth + table_rate, step.dwell_s, middle))
    return accel_rows, gyro_rows


def _triad(triad: str, rows: list[Row], density: float, bias_drift: bool) -> TriadDesign:
    reference = np.array([row[0] for row in rows])
    dwell = np.array([row[1] for row in rows])
    time = np.array([row[2] for row in rows]) if bias_drift else None
    unit = G_STANDARD if triad == "accel" else DEG
    rank = int(np.linalg.matrix_rank(design_matrix(reference / unit)))
    sigma: dict[str, float] = {}
    design = design_matrix(reference, time)
    if rank == 4 and len(rows) > design.shape[1]:
        standard = np.sqrt(np.diag(parameter_covariance(design, dwell / density**2)))
        bias_sigma, K_sigmas = standard[0], standard[-3:]
        names = parameter_names(triad)
        for axis in range(3):
            sigma[names[axis]] = float(bias_sigma * report_scale(names[axis])[0])
            for column in range(3):
                name = names[3 + 3 * axis + column]
                sigma[name] = float(K_sigmas[column] * report_scale(name)[0])
    return TriadDesign(len(rows), rank, design_condition(reference / unit), sigma)


def check_plan(
    profiles: Sequence[Profile], station: StationConfig, noise: NoiseSpec | None = None
) -> PlanCheck:
    """Predict the calibration a plan gives; errors list rank and limit problems."""
    noise = noise or NoiseSpec()
    errors: list[str] = []
    for profile in profiles:
        errors += [f"{profile.name}: {e}" for e in check_limits(profile, station.turntable.limits)]
    accel_rows, gyro_rows = _references(profiles, station)
    densities = {"accel": noise.accel_ug * 1e-6 * G_STANDARD, "gyro": noise.gyro_dps * DEG}
    triads: dict[str, TriadDesign | None] = {}
    for triad, rows in (("accel", accel_rows), ("gyro", gyro_rows)):
        if not rows:
            triads[triad] = None
            continue
        design = _triad(triad, rows, densities[triad], station.solver.bias_drift)
        triads[triad] = design
        if design.rank < 4:
            errors.append(f"{triad}: design matrix has rank {design.rank} < 4 ({design.rows} rows)")
    durations = [sum(predict_step_durations(p, station.turntable.limits)) for p in profiles]
    dwell = sum(step.dwell_s for p in profiles for step in p.steps)
    return PlanCheck(triads, float(sum(durations)), float(dwell), errors)


class PlanRefused(ValueError):
    """A plan that must not run; the message lists every reason."""


@dataclass(frozen=True)
class CheckedPlan:
    """Profiles that passed the plan check on a station, with each step's predicted time.

    ``step_durations_s[p][s]`` is the predicted motion-and-dwell time (s) of
    step ``s`` of profile ``p``; it bounds that step's motion and weighs progress.
    """

    profiles: tuple[Profile, ...]
    step_durations_s: tuple[tuple[float, ...], ...]
    check: PlanCheck

    @property
    def steps(self) -> int:
        """Steps over all profiles."""
        return sum(len(profile.steps) for profile in self.profiles)

    @property
    def predicted_s(self) -> list[float]:
        """Every step's predicted time (s), in run order."""
        return [duration for durations in self.step_durations_s for duration in durations]

    @property
    def profile_hash(self) -> str:
        return combined_hash(self.profiles)


def accept_plan(profiles: Sequence[Profile], station: StationConfig) -> CheckedPlan:
    """The plan, checked once for a run: limits, rank, and windows for both triads."""
    check = check_plan(profiles, station)
    missing = [f"{triad}: no windows in the plan" for triad, d in check.triads.items() if d is None]
    if check.errors or missing:
        raise PlanRefused("plan refused: " + "; ".join(check.errors + missing))
    limits = station.turntable.limits
    durations = tuple(tuple(predict_step_durations(p, limits)) for p in profiles)
    return CheckedPlan(tuple(profiles), durations, check)
