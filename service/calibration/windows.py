"""Reduce one recorded window to means and kinematic references: pure numpy.

The time base is the IMU's sample clock. Vectors are in IMU axes, SI units;
angles in degrees as read from the encoders.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from turncal.service.calibration import kinematics
from turncal.service.calibration.kinematics import Geometry
from turncal.service.calibration.moments import RateMoments, rate_moments
from turncal.service.calibration.records import Vector3, WindowKind, WindowRecord
from turncal.service.calibration.timing import (
    COARSE_SAMPLES,
    PRIOR_SCALE_SIGMA,
    ClockMap,
    TimeBase,
    TimeBaseError,
    TimingError,
    coarse_offset,
    estimate_time_base,
    fit_clock,
    parameter_derivatives,
)

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class SlotKinematics:
    """What turns encoder angles into a slot's references."""

    geometry: Geometry
    g_local: float
    earth_rate_n: FloatArray
    mounting: FloatArray
    lever_arm_m: FloatArray


@dataclass(frozen=True)
class WindowSamples:
    """The samples of one window: (n,) times and temperatures, (n, 3) vectors."""

    sample_time_s: FloatArray
    specific_force: FloatArray
    angular_rate: FloatArray
    temperature_c: FloatArray


@dataclass(frozen=True)
class TableTrack:
    """Encoder readings taken during a window: round trips (n,); host times of each
    axis's reading, angles and rates (n, 3)."""

    host_time_s: FloatArray
    position_deg: FloatArray
    rate_deg_s: FloatArray
    round_trip_s: FloatArray

    def prompt(self) -> TableTrack:
        """Only the readings whose round trip was short: their time stamps are trustworthy."""
        limit = 3.0 * float(np.median(self.round_trip_s)) + 1e-4
        keep = self.round_trip_s <= limit
        return TableTrack(
            self.host_time_s[keep],
            self.position_deg[keep],
            self.rate_deg_s[keep],
            self.round_trip_s[keep],
        )


MISFIT_FACTOR = 10.0
"""Largest accepted ratio of a rate window's residual to its white noise."""


class WindowQualityError(ValueError):
    """The window is not usable as recorded (too few samples or table readings, or measured
    rates that follow no trajectory): it is taken again."""


@dataclass(frozen=True)
class WindowHeader:
    """Where a window belongs: run, slot, its place in the run, and frame errors inside it."""

    run_id: int
    slot: int
    sequence: int
    profile: str
    step_index: int
    rejected_frames: int = 0
    lost_samples: int = 0


def _vector(values: FloatArray) -> Vector3:
    x, y, z = (float(v) for v in values)
    return (x, y, z)


def _references(
    context: SlotKinematics,
    position_deg: FloatArray,
    rate_deg_s: FloatArray,
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Per-sample specific force (m/s^2) and angular rate (rad/s) in IMU axes, and the
    force's derivative per metre of lever arm (n, 3, 3; body lever arm to IMU axes)."""
    geometry = context.geometry
    gimbal = geometry.gimbal_angles_rad(position_deg)
    gimbal_rate = geometry.gimbal_rates_rad(rate_deg_s)
    attitude = kinematics.C_nb(geometry, gimbal)
    table_rate = kinematics.body_rate(geometry, gimbal, gimbal_rate)
    table_accel = kinematics.body_angular_acceleration(
        geometry, gimbal, gimbal_rate, np.zeros_like(gimbal_rate)
    )
    rate = kinematics.angular_rate_reference(attitude, context.earth_rate_n, table_rate)
    force = kinematics.specific_force_body(
        attitude, context.g_local, table_rate, table_accel, context.lever_arm_m
    )
    to_imu = context.mounting
    per_metre = kinematics.lever_arm_sensitivity(table_rate, table_accel)
    return (
        kinematics.to_imu_axes(force, to_imu),
        kinematics.to_imu_axes(rate, to_imu),
        to_imu.T @ per_metre,
    )


def _rate_reference(
    context: SlotKinematics, position_deg: FloatArray, rate_deg_s: FloatArray
) -> FloatArray:
    """Per-sample angular rate reference in IMU axes (the rate part of ``_references``)."""
    geometry = context.geometry
    gimbal = geometry.gimbal_angles_rad(position_deg)
    attitude = kinematics.C_nb(geometry, gimbal)
    table_rate = kinematics.body_rate(geometry, gimbal, geometry.gimbal_rates_rad(rate_deg_s))
    rate = kinematics.angular_rate_reference(attitude, context.earth_rate_n, table_rate)
    return kinematics.to_imu_axes(rate, context.mounting)


@dataclass(frozen=True)
class Trajectory:
    """Constant-rate trajectory on the sample clock: at ``t_ref_s`` each axis is at
    ``angle_deg`` (its standard error from the readings: ``angle_sigma_deg``) and
    turns at ``rate_deg_s``."""

    t_ref_s: float
    angle_deg: FloatArray
    angle_sigma_deg: FloatArray
    rate_deg_s: FloatArray


def _fit_trajectory(track: TableTrack, clock: ClockMap) -> Trajectory:
    """The trajectory that the prompt readings of a rate window tell.

    The rate is the mean readback rate (precise, unlike reading times). The
    angle at ``t_ref`` is the mean of every prompt reading carried to ``t_ref``
    at that rate, each wrapped to within 180 deg of their circular mean (readings
    of a continuous axis come modulo 360). An arithmetic mean, not the circular
    one: a reading's time error moves every axis's carried angle by that axis's
    rate times it, and only a linear mean keeps the axes' errors in that ratio,
    which the common time offset then removes. (With seconds of scatter on a
    loaded host the circular mean's bias was hundredths of a degree, per axis,
    which is tens of sigma in a window at 200 deg/s.) This holds while an
    axis's carried readings spread well inside +-180 deg (its rate times the
    readings' time scatter); beyond that the wrap adds whole turns. The
    shipped plans put the fast axis on the outer gimbal, whose angle enters
    the reference only through the Earth rate. Its standard error
    combines the scatter of the carried readings with what no scatter shows
    when drives are read one after another: the instant a drive sampled may
    lie anywhere in its own exchange, so half an exchange (a quarter of the
    spread of the axes' reading times), at the axis's rate. Readings of all
    axes in one frame share their time: what they get wrong is common to the
    axes, all of it the data-driven time offset's, so their phases are held at
    zero (standard error 0).
    """
    prompt = track.prompt()
    time = clock.to_sample_time(prompt.host_time_s)
    t_ref = float(np.mean(time))
    rate = prompt.rate_deg_s.mean(axis=0)
    carried = prompt.position_deg - (time - t_ref) * rate
    centre = np.rad2deg(np.angle(np.exp(1j * np.deg2rad(carried)).mean(axis=0)))
    wrapped = (carried - centre + 180.0) % 360.0 - 180.0
    angle = centre + wrapped.mean(axis=0)
    scatter = wrapped - wrapped.mean(axis=0)
    count = len(time)
    half_exchange_s = 0.25 * float(np.median(np.ptp(prompt.host_time_s, axis=1))) / clock.slope
    if half_exchange_s == 0.0:
        return Trajectory(t_ref, angle, np.zeros(3), rate)
    standard_error = np.sqrt(np.sum(scatter**2, axis=0) / max(count - 1, 1) / count)
    return Trajectory(t_ref, angle, np.hypot(standard_error, half_exchange_s * np.abs(rate)), rate)


ANGLE_STEP_DEG = 1e-4
"""Step of the forward differences that give the reference's derivative per axis angle."""


def _white_noise_std(values: FloatArray) -> FloatArray:
    """Per-axis white-noise std from first differences (blind to slow signal)."""
    result: FloatArray = np.std(np.diff(values, axis=0), axis=0, ddof=1) / np.sqrt(2.0)
    return result


def _affine_residual_std(reference: FloatArray, measured: FloatArray) -> FloatArray:
    """Per-axis std of ``measured`` after the window's own affine fit to ``reference``."""
    basis = np.column_stack([np.ones(len(reference)), reference])
    coefficients = np.linalg.lstsq(basis, measured, rcond=None)[0]
    residual = measured - basis @ coefficients
    result: FloatArray = np.sqrt(np.sum(residual**2, axis=0) / max(len(reference) - 4, 1))
    return result


def reduce_window(
    header: WindowHeader,
    kind: WindowKind,
    samples: WindowSamples,
    track: TableTrack,
    clock: ClockMap,
    context: SlotKinematics,
) -> WindowRecord:
    """Average a window and compute the reference over exactly its samples."""
    n = len(samples.sample_time_s)
    if n < 10:
        raise WindowQualityError(f"window has only {n} samples")
    if len(track.host_time_s) < 2:
        raise WindowQualityError("window has fewer than 2 encoder readings")
    force_measured = samples.specific_force.mean(axis=0)
    rate_measured = samples.angular_rate.mean(axis=0)
    force_std = samples.specific_force.std(axis=0, ddof=1)
    if kind == "static":
        angles = np.unwrap(track.position_deg, period=360.0, axis=0).mean(axis=0)
        position = np.broadcast_to(angles, (1, 3))
        force, rate, _ = _references(context, position, np.zeros((1, 3)))
        time_base = TimeBase.none()
        rate_std = samples.angular_rate.std(axis=0, ddof=1)
        rate_sigma = np.zeros(3)
        start_position, mean_rate = angles, np.zeros(3)
        moments: RateMoments | None = None
        force_moments: RateMoments | None = None
    else:
        fit = _fit_trajectory(track, clock)
        tau = samples.sample_time_s - fit.t_ref_s
        rates = np.broadcast_to(fit.rate_deg_s, (n, 3))

        def trajectory(offset_s: float, scale: float, phase_deg: FloatArray) -> FloatArray:
            at_ref = fit.angle_deg + phase_deg
            return at_ref + np.outer(tau * (1.0 + scale) + offset_s, fit.rate_deg_s)

        def rate_at(position: FloatArray) -> FloatArray:
            return _rate_reference(context, position, rates)

        def predict(
            offset_s: float, scale: float, phase_deg: FloatArray
        ) -> tuple[FloatArray, FloatArray]:
            position = trajectory(offset_s, scale, phase_deg)
            rate = rate_at(position)
            steps = np.eye(3) * ANGLE_STEP_DEG
            partials = np.stack([(rate_at(position + d) - rate) / ANGLE_STEP_DEG for d in steps])
            return rate, partials

        every = slice(None, None, max(1, n // COARSE_SAMPLES))
        start = coarse_offset(
            samples.angular_rate[every],
            lambda offset: _rate_reference(
                context, trajectory(offset, 0.0, np.zeros(3))[every], rates[every]
            ),
            fit.rate_deg_s,
            clock.spread_s,
        )
        try:
            time_base = estimate_time_base(
                samples.angular_rate,
                tau,
                fit.rate_deg_s,
                predict,
                clock.spread_s,
                fit.angle_sigma_deg,
                start_offset_s=start,
            )
        except TimeBaseError as error:
            raise WindowQualityError(f"measured rates fit no time base: {error}") from None
        position = trajectory(time_base.offset_s, time_base.scale, time_base.phase_deg)
        force, rate, per_metre = _references(context, position, rates)
        rate_std = _affine_residual_std(rate, samples.angular_rate)
        noise = _white_noise_std(samples.angular_rate)
        # A filtered IMU output has less first-difference noise than white noise,
        # hence the wide factor: a wrong trajectory leaves residuals 20x and more.
        if np.any(rate_std > MISFIT_FACTOR * noise + 1e-12):
            raise WindowQualityError(
                f"measured rates do not follow the table's trajectory: residual "
                f"{np.array2string(rate_std, precision=5)} rad/s against white noise "
                f"{np.array2string(noise, precision=5)} rad/s"
            )
        rate_sigma = time_base.reference_sigma()
        start_position, mean_rate = position[0], fit.rate_deg_s
        _, partials = predict(time_base.offset_s, time_base.scale, time_base.phase_deg)
        steps = np.eye(3) * ANGLE_STEP_DEG
        time_base_args = (
            samples.sample_time_s,
            np.concatenate([[time_base.offset_s, time_base.scale], time_base.phase_deg]),
            np.concatenate([[clock.spread_s, PRIOR_SCALE_SIGMA], fit.angle_sigma_deg]),
            np.sqrt(np.diag(time_base.covariance)),
            float(np.deg2rad(np.max(np.abs(fit.rate_deg_s[1:])))),
        )
        moments = rate_moments(
            rate,
            samples.angular_rate,
            np.stack(parameter_derivatives(partials, fit.rate_deg_s, tau), axis=-1),
            *time_base_args,
        )
        force_partials = np.stack(
            [(_references(context, position + d, rates)[0] - force) / ANGLE_STEP_DEG for d in steps]
        )
        force_moments = rate_moments(
            force,
            samples.specific_force,
            np.stack(parameter_derivatives(force_partials, fit.rate_deg_s, tau), axis=-1),
            *time_base_args,
            lever=per_metre,
        )
    sqrt_n = np.sqrt(n)
    duration = float(samples.sample_time_s[-1] - samples.sample_time_s[0])
    return WindowRecord(
        run_id=header.run_id,
        slot=header.slot,
        sequence=header.sequence,
        profile=header.profile,
        step_index=header.step_index,
        kind=kind,
        sample_count=n,
        duration_s=duration * n / max(n - 1, 1),
        measured_specific_force=_vector(force_measured),
        measured_angular_rate=_vector(rate_measured),
        specific_force_std=_vector(force_std),
        angular_rate_std=_vector(rate_std),
        specific_force_standard_error=_vector(force_std / sqrt_n),
        angular_rate_standard_error=_vector(rate_std / sqrt_n),
        reference_specific_force=_vector(force.mean(axis=0)),
        reference_angular_rate=_vector(rate.mean(axis=0)),
        reference_rate_sigma=_vector(rate_sigma),
        start_position_deg=_vector(start_position),
        mean_rate_deg_s=_vector(mean_rate),
        temperature_c=float(samples.temperature_c.mean()),
        sample_time_s=float(np.mean(samples.sample_time_s)),
        time_offset_s=time_base.offset_s,
        time_offset_sigma_s=time_base.offset_sigma_s,
        rejected_frames=header.rejected_frames,
        lost_samples=header.lost_samples,
        rate_moments=moments,
        force_moments=force_moments,
    )


def reduce_on_arrivals(
    header: WindowHeader,
    kind: WindowKind,
    samples: WindowSamples,
    track: TableTrack,
    arrivals: tuple[FloatArray, FloatArray],
    context: SlotKinematics,
) -> WindowRecord:
    """Fit the window's clock map to its IMU arrivals, then reduce it (the sequencer
    runs this in a worker thread: the fit takes milliseconds).

    Arrivals that fit no clock make the window unusable, like a time base that
    does not converge: it is taken again.
    """
    try:
        clock = fit_clock(*arrivals)
    except TimingError as error:
        raise WindowQualityError(f"IMU arrivals fit no clock: {error}") from None
    return reduce_window(header, kind, samples, track, clock, context)
