"""Rate-window reduction: the time base and per-axis phases come from the gyro data.

A synthetic window on a known trajectory: the gyro measures K w + b + noise, and
the encoder readings carry per-axis time errors, as drives read one after
another do. The reduced reference must match the true window mean within its
own sigma, and the readings alone (no phase fit) must be far off, so the test
shows the fit doing the work.
"""

import numpy as np
import pytest

from turncal.service.calibration import kinematics
from turncal.service.calibration.timing import ClockMap
from turncal.service.calibration.windows import (
    SlotKinematics,
    TableTrack,
    WindowHeader,
    WindowQualityError,
    WindowSamples,
    reduce_window,
)

RATE_HZ = 100.0
DURATION_S = 60.0
AXIS_RATES_DEG_S = np.array([200.0, 14.142, 5.848])
START_DEG = np.array([10.0, 20.0, 30.0])
ROUND_TRIP_S = 0.01
READING_ERRORS_S = np.array([0.0, 0.004, -0.003])
"""What each axis's reading times get wrong, in common over the window (s): within half
the round trip, as for a reading stamped at the middle of its exchange."""
GYRO_NOISE = 2e-4
"""rad/s per sample."""


def context() -> SlotKinematics:
    return SlotKinematics(
        geometry=kinematics.Geometry(),
        g_local=9.806,
        earth_rate_n=kinematics.earth_rate_local(44.82),
        mounting=np.eye(3),
        lever_arm_m=np.zeros(3),
    )


def true_rate(slot: SlotKinematics, angles_deg: np.ndarray) -> np.ndarray:
    """Angular rate (rad/s, IMU axes) on the trajectory at ``angles_deg`` (n, 3)."""
    gimbal = np.deg2rad(angles_deg)
    gimbal_rate = np.broadcast_to(np.deg2rad(AXIS_RATES_DEG_S), gimbal.shape)
    attitude = kinematics.C_nb(slot.geometry, gimbal)
    table = kinematics.body_rate(slot.geometry, gimbal, gimbal_rate)
    rate = kinematics.angular_rate_reference(attitude, slot.earth_rate_n, table)
    return kinematics.to_imu_axes(rate, slot.mounting)


def window(
    seed: int,
    clock_error_s: float = 0.0,
    spread_s: float = 0.01,
    late_s: float = 0.0,
    reading_errors_s: np.ndarray = READING_ERRORS_S,
) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """(true window-mean rate, reduce_window's reference and sigma, and the readings' own).

    ``clock_error_s`` is how late the clock map puts every encoder reading on the
    sample clock, ``spread_s`` the arrival spread the map claims. With ``late_s``
    the table is read as a loaded host reads a one-frame controller: all axes at
    one instant, only 5 times in the window, each reading stamped late by an
    exponential time of that mean (s), the same for its three axes. Otherwise each
    axis's readings are off by ``reading_errors_s`` (3,) in common, plus 1 ms of scatter."""
    rng = np.random.default_rng(seed)
    slot = context()
    time = np.arange(round(DURATION_S * RATE_HZ)) / RATE_HZ
    angles = START_DEG + np.outer(time, AXIS_RATES_DEG_S)
    truth = true_rate(slot, angles)
    gain = np.eye(3) + rng.normal(0.0, 1e-3, (3, 3))
    measured = truth @ gain.T + rng.normal(0.0, 1e-3, 3) + rng.normal(0.0, GYRO_NOISE, truth.shape)
    samples = WindowSamples(
        sample_time_s=time,
        specific_force=np.tile([0.0, 0.0, 9.806], (len(time), 1)),
        angular_rate=measured,
        temperature_c=np.full(len(time), 25.0),
    )
    if late_s > 0.0:
        reading_time = np.arange(1.0, DURATION_S, DURATION_S / 5)
        errors = np.repeat(rng.exponential(late_s, (len(reading_time), 1)), 3, axis=1)
    else:
        reading_time = np.arange(0.05, DURATION_S, 0.05)
        errors = reading_errors_s + rng.normal(0.0, 0.001, (len(reading_time), 3))
    reported = reading_time[:, None] + errors + clock_error_s
    track = TableTrack(
        host_time_s=reported,
        position_deg=(START_DEG + np.outer(reading_time, AXIS_RATES_DEG_S)) % 360.0,
        rate_deg_s=np.broadcast_to(AXIS_RATES_DEG_S, reported.shape).copy(),
        round_trip_s=np.full(len(reading_time), ROUND_TRIP_S),
    )
    clock = ClockMap(slope=1.0, intercept_s=0.0, spread_s=spread_s)
    record = reduce_window(WindowHeader(1, 1, 1, "p", 1), "rate", samples, track, clock, slot)
    readings_only = true_rate(
        slot, START_DEG - reading_errors_s * AXIS_RATES_DEG_S + angles - START_DEG
    )
    return truth.mean(axis=0), {
        "reference": np.array(record.reference_angular_rate),
        "sigma": np.array(record.reference_rate_sigma),
        "readings_only": readings_only.mean(axis=0),
    }


def test_per_axis_reading_errors_are_fitted_out() -> None:
    for seed in range(3):
        truth, result = window(seed)
        sigma = result["sigma"]
        assert np.all(sigma > 0.0)
        assert np.all(np.abs(result["reference"] - truth) < 4.0 * sigma), (
            seed,
            (result["reference"] - truth) / sigma,
        )
        # What the readings alone would have given is hundreds of sigmas off.
        assert np.max(np.abs(result["readings_only"] - truth) / sigma) > 50.0


def test_few_late_one_frame_readings_give_an_honest_reference() -> None:
    """Seconds of scatter in when the readings were taken move every axis's carried angle
    by its own rate times the same error: the window's angles must keep that ratio (a
    circular mean of the carried readings did not, and was tens of sigma off), so that
    the fitted common offset removes all of it."""
    for seed in range(3):
        truth, result = window(seed, spread_s=2.0, late_s=1.5)
        error = (result["reference"] - truth) / result["sigma"]
        assert np.all(np.abs(error) < 4.0), (seed, error)


def test_a_clock_map_off_by_seconds_is_found() -> None:
    """A loaded host can leave the clock map seconds off (here 5 s: many turns of the
    200 deg/s axis, and more than Gauss-Newton travels from zero in its clipped steps):
    the coarse offset search over the map's own spread finds the right basin, and the
    reference is honest again."""
    for seed in range(2):
        truth, result = window(seed, clock_error_s=5.0, spread_s=2.0)
        error = (result["reference"] - truth) / result["sigma"]
        assert np.all(np.abs(error) < 4.0), (seed, error)


@pytest.mark.parametrize("reading_errors_s", [(0.0, 0.3, 0.6), (0.6, 0.3, 0.0)])
def test_drives_read_one_after_another_over_a_slow_link_converge(
    reading_errors_s: tuple[float, float, float],
) -> None:
    """Three drives read in turn over a slow bus leave each axis's readings hundreds of
    ms apart, and the 200 deg/s axis's phase free over tens of degrees. The fit trades
    the common offset against the phases along a direction in which the trajectory does
    not change at all: steps clipped per parameter crawled along it and never converged
    (the run failed on a loaded host); steps shortened along their own direction do."""
    for seed in range(2):
        truth, result = window(
            seed, clock_error_s=0.4, spread_s=1.0, reading_errors_s=np.array(reading_errors_s)
        )
        error = (result["reference"] - truth) / result["sigma"]
        assert np.all(np.abs(error) < 4.0), (seed, error)


def test_a_window_whose_time_base_is_not_found_is_refused() -> None:
    """The same 5 s error under a clock map claiming 10 ms: no time base fits, and the
    window is refused (the sequencer takes it again) instead of kept with a wrong one."""
    with pytest.raises(WindowQualityError, match="no time base"):
        window(0, clock_error_s=5.0, spread_s=0.01)
