"""Check a plan before anything moves: predicted design matrices, rank, condition, sigmas.

``check_plan`` reports (``turncal profile check``); ``plans/acceptance.py``
turns it into the one check every run passes.

Rows come from the kinematics of the planned steps (never from nominal
numbers); predicted window noise is ``density / sqrt(dwell)`` from the IMU's
noise spec. Report units: accel bias mg, gyro bias deg/h, K ppm (diagonal), mrad (off-diagonal).

Both solver modes are predicted. Each planned rate window is sampled at
``PREDICTION_RATE_HZ`` along its commanded trajectory, with the white noise that
the density gives at that rate. The windows mode adds to each mean the sigma its
reference gets from the window's own time-base fit (offset and clock scale);
the samples mode solves K, b and each window's time offset and clock scale
jointly (``calibration/samples_solver.py``), the accelerometer's rate windows
beside its static ones with the slot's lever-arm error free. The table axes'
phases are taken as known (a single-frame read; drives read one after another
add a little), and
the time offset's prior is the host's few milliseconds of latency spread or the
slowest slot's sample period, whichever is larger, as the clock map makes it (a
simulated bench run faster than real time can have a wider spread in table
seconds). A rate step's window starts ``spin_up_s`` after its last axis is at
rate; the faster-ramping axes have turned at their rates meanwhile.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from turncal.service.calibration import kinematics
from turncal.service.calibration.kinematics import Geometry
from turncal.service.calibration.moments import RateMoments, planned_moments
from turncal.service.calibration.samples_solver import predicted_sigma
from turncal.service.calibration.solver import (
    design_condition,
    design_matrix,
    parameter_covariance,
    parameter_names,
)
from turncal.service.calibration.timing import PRIOR_SCALE_SIGMA, time_base_jacobian
from turncal.service.calibration.units import report_scale
from turncal.service.plans.profiles import (
    Profile,
    RateStep,
    StaticStep,
    check_limits,
    predict_step_durations,
)
from turncal.service.plans.station_file import StationConfig, g_local

FloatArray = NDArray[np.float64]
G_STANDARD = 9.80665
DEG = np.pi / 180.0
PREDICTION_RATE_HZ = 50.0
"""Sample rate of a planned rate window's predicted samples (the information does not
depend on it: the per-sample variance grows with it)."""
PREDICTED_OFFSET_PRIOR_S = 0.005
"""Prior 1-sigma of a planned window's time offset from the host's arrival latencies (a
few milliseconds); the clock map never claims less than one sample period."""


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
    """Predicted design of one triad: rows, rank, condition, and 1-sigma per parameter in
    the windows mode and in the samples mode (report units; empty when not predicted)."""

    rows: int
    rank: int
    condition: float
    sigma: dict[str, float]
    samples_sigma: dict[str, float]


@dataclass(frozen=True)
class PlanCheck:
    """Everything ``turncal profile check`` shows; ``errors`` non-empty means refused."""

    triads: dict[str, TriadDesign | None]
    total_time_s: float
    dwell_s: float
    errors: list[str]


def _window_angles(
    step: RateStep, accel_deg_s2: FloatArray, count: int
) -> tuple[FloatArray, FloatArray]:
    """Times (count,) from the window's start (s) and axis angles (count, 3) in degrees.

    Each axis ramps to its rate at its own acceleration limit ``accel_deg_s2`` (3,);
    the motion is complete when the last axis is at its rate, so the others have
    turned at their rates meanwhile; the window begins ``spin_up_s`` later."""
    rates = np.asarray(step.rates_deg_s)
    ramp_s = np.abs(rates) / accel_deg_s2
    ramp_travel = np.sign(rates) * rates**2 / (2 * accel_deg_s2)
    at_rates = ramp_travel + rates * (ramp_s.max() - ramp_s)
    window_start = np.asarray(step.start_deg) + at_rates + rates * step.spin_up_s
    time = np.linspace(0.0, step.dwell_s, count)
    return time, window_start + np.outer(time, rates)


def _mean_body_rate(geometry: Geometry, step: RateStep, accel_deg_s2: FloatArray) -> FloatArray:
    """Mean table rate over the planned window (rad/s, body), from the start angles."""
    _, angles = _window_angles(step, accel_deg_s2, 2001)
    gimbal_rates = np.broadcast_to(geometry.gimbal_rates_rad(step.rates_deg_s), angles.shape)
    rate = kinematics.body_rate(geometry, geometry.gimbal_angles_rad(angles), gimbal_rates)
    return np.asarray(rate.mean(axis=0), dtype=np.float64)


@dataclass(frozen=True)
class PlannedWindow:
    """A planned rate window sampled along its commanded trajectory: the axis angles
    (n, 3; deg), the reference of one triad (n, 3; IMU axes: rate rad/s, or specific
    force m/s^2), its time-base columns (n, 3, 5: offset, scale, three phases), sample
    times (s), the time base's prior 1-sigma (5,; 0 held), the white noise variance per
    sample (SI units squared), the fastest turn of the reference (rad/s) and, for the
    specific force, its derivative per metre of lever arm (n, 3, 3; else None)."""

    angles_deg: FloatArray
    reference: FloatArray
    columns: FloatArray
    time: FloatArray
    prior: FloatArray
    white_variance: float
    rotation: float
    lever: FloatArray | None = None

    @classmethod
    def of(
        cls, table: PlannedTable, step: RateStep, density: float, g_local: float | None = None
    ) -> PlannedWindow:
        """The gyro's window, or with ``g_local`` (m/s^2) the accelerometer's."""
        geometry = table.geometry
        count = max(2001, int(step.dwell_s * PREDICTION_RATE_HZ))
        time, angles = _window_angles(step, table.accel_limits, count)
        gimbal = geometry.gimbal_angles_rad(angles)
        gimbal_rates = np.broadcast_to(geometry.gimbal_rates_rad(step.rates_deg_s), angles.shape)
        table_rate = kinematics.body_rate(geometry, gimbal, gimbal_rates)
        attitude = kinematics.C_nb(geometry, gimbal)
        lever = None
        if g_local is None:
            reference = kinematics.angular_rate_reference(attitude, table.earth, table_rate)
        else:
            reference = kinematics.specific_force_body(attitude, g_local)
            table_accel = kinematics.body_angular_acceleration(
                geometry, gimbal, gimbal_rates, np.zeros_like(gimbal_rates)
            )
            lever = kinematics.lever_arm_sensitivity(table_rate, table_accel)
        derivative = np.gradient(reference, time, axis=0)
        columns = np.zeros((count, 3, 5))
        columns[:, :, 0] = derivative
        columns[:, :, 1] = derivative * (time - time.mean())[:, None]
        prior = np.array([table.offset_prior_s, PRIOR_SCALE_SIGMA, 0.0, 0.0, 0.0])
        sample_rate = (count - 1) / step.dwell_s
        rotation = float(np.deg2rad(np.max(np.abs(step.rates_deg_s[1:]))))
        variance = density**2 * sample_rate
        return cls(angles, reference, columns, time, prior, variance, rotation, lever)

    def moments(self, time_base_sigma: FloatArray | None = None) -> RateMoments:
        """The centred samples this window would give (for the samples mode), with the
        1-sigma (5,) of the window's own time-base fit (the gyro's: ``time_base_sigma``)."""
        return planned_moments(
            self.reference,
            self.columns,
            self.time,
            self.prior,
            self.white_variance,
            self.rotation,
            self.lever,
            time_base_sigma,
        )

    def time_base_covariance(self) -> FloatArray:
        """Covariance of the free time-base parameters from the window's own fit (as
        ``estimate_time_base`` fits it: the measured values against the reference, each
        axis's affine map projected out)."""
        free = self.prior > 0.0
        basis = np.column_stack([np.ones(len(self.time)), self.reference])
        derivatives = [self.columns[:, :, k] for k in range(self.columns.shape[2])]
        jacobian = time_base_jacobian(basis, derivatives, free)
        information = jacobian.T @ jacobian / self.white_variance
        information += np.diag(1.0 / self.prior[free] ** 2)
        return np.asarray(np.linalg.inv(information), dtype=np.float64)

    def time_base_sigma(self) -> FloatArray:
        """1-sigma (5,; 0 where held) of the window's own time-base fit."""
        sigma = np.zeros(len(self.prior))
        sigma[self.prior > 0.0] = np.sqrt(np.diag(self.time_base_covariance()))
        return sigma

    def reference_variance(self) -> FloatArray:
        """Variance (rad^2/s^2, IMU axes) of this window mean's reference from the window's
        own time-base fit (as ``estimate_time_base`` fits it: the measured rates against the
        reference, each axis's affine map projected out), which the windows mode adds to the
        mean's noise."""
        free = self.prior > 0.0
        covariance = self.time_base_covariance()
        sensitivity = self.columns[:, :, free].mean(axis=0)
        variance: FloatArray = np.einsum("ai,ij,aj->a", sensitivity, covariance, sensitivity)
        return variance


Row = tuple[FloatArray, float, float, RateStep | None]
"""(reference in SI units, dwell s, predicted window mid time s, the rate step or None)."""


@dataclass(frozen=True)
class PlannedTable:
    """What the planned kinematics need of a station: geometry, the Earth rate (rad/s,
    ENU), each axis's acceleration limit (3,; deg/s^2) and the prior 1-sigma of a
    window's time offset (s): the host's latency spread or the slowest slot's sample
    period, whichever is larger (as ``timing.ClockMap`` makes it)."""

    geometry: Geometry
    earth: FloatArray
    accel_limits: FloatArray
    offset_prior_s: float

    @classmethod
    def of(cls, station: StationConfig) -> PlannedTable:
        table = station.turntable
        return cls(
            Geometry(table.geometry, (table.signs[0], table.signs[1], table.signs[2])),
            kinematics.earth_rate_local(station.site.latitude_deg),
            np.array([axis.accel_max_deg_s2 for axis in table.limits.axes()]),
            max([PREDICTED_OFFSET_PRIOR_S] + [1.0 / slot.rate_hz for slot in station.slot]),
        )


def planned_rows(
    profiles: Sequence[Profile], station: StationConfig
) -> tuple[list[Row], list[Row]]:
    """The planned rows of the accel and the gyro triads: (reference in SI units, dwell s,
    predicted window mid time s), from the kinematics of the planned steps."""
    table = station.turntable
    planned = PlannedTable.of(station)
    geometry, earth, accel_limits = planned.geometry, planned.earth, planned.accel_limits
    g = g_local(station.site)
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
                accel_rows.append((force, step.dwell_s, middle, None))
                gyro_rows.append((attitude.T @ earth, step.dwell_s, middle, None))
            else:
                table_rate = _mean_body_rate(geometry, step, accel_limits)
                start = kinematics.C_nb(geometry, geometry.gimbal_angles_rad(step.start_deg))
                gyro_rows.append((start.T @ earth + table_rate, step.dwell_s, middle, step))
    return accel_rows, gyro_rows


def _report(triad: str, bias_sigma: FloatArray, K_sigma: FloatArray) -> dict[str, float]:
    """Sigmas (SI) of b (3,) and K (3, 3) by parameter name, in report units."""
    names = parameter_names(triad)
    values = np.concatenate([bias_sigma, K_sigma.ravel()])
    return {
        name: float(value * report_scale(name)[0])
        for name, value in zip(names, values, strict=True)
    }


def _triad(
    triad: str,
    rows: list[Row],
    density: float,
    station: StationConfig,
    rate_steps: Sequence[Row] = (),
    gyro_density: float = 0.0,
) -> TriadDesign:
    """One triad's design; the accelerometer's samples mode adds ``rate_steps``'s samples
    (the gyro's rows of rate steps, for their times and steps; the gyro's noise density
    ``gyro_density``, rad/s/sqrt(Hz), for their time bases)."""
    reference = np.array([row[0] for row in rows])
    dwell = np.array([row[1] for row in rows])
    time = np.array([row[2] for row in rows]) if station.solver.bias_drift else None
    unit = G_STANDARD if triad == "accel" else DEG
    rank = int(np.linalg.matrix_rank(design_matrix(reference / unit)))
    sigma: dict[str, float] = {}
    samples_sigma: dict[str, float] = {}
    design = design_matrix(reference, time)
    if rank == 4 and len(rows) > design.shape[1] and triad == "gyro":
        windows_mode, samples_mode = _gyro_sigmas(rows, density, station, time)
        sigma, samples_sigma = _report(triad, *windows_mode), _report(triad, *samples_mode)
    elif rank == 4 and len(rows) > design.shape[1]:  # static windows: the windows mode
        standard = np.sqrt(parameter_covariance(design, dwell / density**2).diagonal())
        K_sigma = np.broadcast_to(standard[-3:], (3, 3))
        sigma = _report(triad, np.full(3, standard[0]), K_sigma)
        samples = _accel_samples_sigmas(rows, rate_steps, density, gyro_density, station)
        samples_sigma = _report(triad, *samples)
    condition = design_condition(reference / unit)
    return TriadDesign(len(rows), rank, condition, sigma, samples_sigma)


def _gyro_sigmas(
    rows: list[Row], density: float, station: StationConfig, time: FloatArray | None
) -> tuple[tuple[FloatArray, FloatArray], tuple[FloatArray, FloatArray]]:
    """Predicted gyro b and K sigmas (SI units) in the windows mode (each rate window's
    mean with its time base's reference sigma) and in the samples mode."""
    table = PlannedTable.of(station)
    windows = [
        None if step is None else PlannedWindow.of(table, step, density) for _, _, _, step in rows
    ]
    reference = np.array([row[0] for row in rows])
    error = np.repeat((density / np.sqrt([row[1] for row in rows]))[:, None], 3, axis=1)
    with_time_base = np.array(
        [
            e if window is None else np.sqrt(e**2 + window.reference_variance())
            for e, window in zip(error, windows, strict=True)
        ]
    )
    windows_mode = predicted_sigma(reference, with_time_base, [None] * len(rows), time)
    moments = [
        None if window is None else window.moments(window.time_base_sigma()) for window in windows
    ]
    return windows_mode, predicted_sigma(reference, error, moments, time)


def _accel_samples_sigmas(
    rows: list[Row],
    rate_steps: Sequence[Row],
    density: float,
    gyro_density: float,
    station: StationConfig,
) -> tuple[FloatArray, FloatArray]:
    """Predicted accelerometer b and K sigmas (SI units) in the samples mode: the static
    means, and each rate window's mean and samples with the lever-arm error free (its
    time base fitted to the gyro's samples, as a reduction fits it)."""
    table = PlannedTable.of(station)
    g = g_local(station.site)
    steps = [step for _, _, _, step in rate_steps if step is not None]
    windows = [PlannedWindow.of(table, step, density, g) for step in steps]
    time_bases = [PlannedWindow.of(table, step, gyro_density).time_base_sigma() for step in steps]
    reference = np.array([row[0] for row in rows] + [w.reference.mean(axis=0) for w in windows])
    both = [*rows, *rate_steps]
    dwell = np.array([row[1] for row in both])
    time = np.array([row[2] for row in both]) if station.solver.bias_drift else None
    error = np.repeat((density / np.sqrt(dwell))[:, None], 3, axis=1)
    moments = [None] * len(rows) + [
        window.moments(sigma) for window, sigma in zip(windows, time_bases, strict=True)
    ]
    return predicted_sigma(reference, error, moments, time)


def check_plan(
    profiles: Sequence[Profile], station: StationConfig, noise: NoiseSpec | None = None
) -> PlanCheck:
    """Predict the calibration a plan gives; errors list rank and limit problems."""
    noise = noise or NoiseSpec()
    errors: list[str] = []
    for profile in profiles:
        errors += [f"{profile.name}: {e}" for e in check_limits(profile, station.turntable.limits)]
    accel_rows, gyro_rows = planned_rows(profiles, station)
    densities = {"accel": noise.accel_ug * 1e-6 * G_STANDARD, "gyro": noise.gyro_dps * DEG}
    triads: dict[str, TriadDesign | None] = {}
    rate_steps = [row for row in gyro_rows if row[3] is not None]
    for triad, rows in (("accel", accel_rows), ("gyro", gyro_rows)):
        if not rows:
            triads[triad] = None
            continue
        steps = rate_steps if triad == "accel" else []
        design = _triad(triad, rows, densities[triad], station, steps, densities["gyro"])
        triads[triad] = design
        if design.rank < 4:
            errors.append(f"{triad}: design matrix has rank {design.rank} < 4 ({design.rows} rows)")
    durations = [sum(predict_step_durations(p, station.turntable.limits)) for p in profiles]
    dwell = sum(step.dwell_s for p in profiles for step in p.steps)
    return PlanCheck(triads, float(sum(durations)), float(dwell), errors)
