"""Reducing one rate window: what a slot's worker thread spends per window (prints figures).

A 60 s rate window of gyro-quick's fastest step (200, 14.1, 5.8 deg/s) on the
true kinematics, white noise on both triads, the table read at 20 Hz, at IMU
output rates of 100, 400 and 2,000 Hz. ``reduce_window`` fits the time base and
keeps the gyro's and the accelerometer's moments; the figure is its median
wall time over the repeats on one core (BLAS threads 1), and what 16 slots'
windows of that step cost one after another.
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

import argparse
import statistics
import time

import numpy as np

from turncal.service.calibration import kinematics
from turncal.service.calibration.timing import ClockMap
from turncal.service.calibration.windows import (
    SlotKinematics,
    TableTrack,
    WindowHeader,
    WindowSamples,
    reduce_window,
)

RATES_DEG_S = np.array([200.0, 14.142, 5.848])
DURATION_S = 60.0
SLOT = SlotKinematics(
    geometry=kinematics.Geometry(),
    g_local=9.806,
    earth_rate_n=kinematics.earth_rate_local(44.82),
    mounting=np.eye(3),
    lever_arm_m=np.array([0.02, -0.01, 0.03]),
)


def window(rate_hz: float) -> tuple[WindowSamples, TableTrack]:
    random = np.random.default_rng(1)
    sample_time = np.arange(round(DURATION_S * rate_hz)) / rate_hz
    angles = np.outer(sample_time, RATES_DEG_S)
    gimbal = np.deg2rad(angles)
    gimbal_rate = np.broadcast_to(np.deg2rad(RATES_DEG_S), gimbal.shape)
    attitude = kinematics.C_nb(SLOT.geometry, gimbal)
    table_rate = kinematics.body_rate(SLOT.geometry, gimbal, gimbal_rate)
    table_accel = kinematics.body_angular_acceleration(
        SLOT.geometry, gimbal, gimbal_rate, np.zeros_like(gimbal)
    )
    rate = kinematics.angular_rate_reference(attitude, SLOT.earth_rate_n, table_rate)
    force = kinematics.specific_force_body(
        attitude, SLOT.g_local, table_rate, table_accel, SLOT.lever_arm_m
    )
    per_sample = np.sqrt(rate_hz)
    samples = WindowSamples(
        sample_time,
        force + random.normal(0.0, 1e-3 * per_sample, force.shape),
        rate + random.normal(0.0, 1e-4 * per_sample, rate.shape),
        np.full(len(sample_time), 25.0),
    )
    reading_time = np.arange(0.0, DURATION_S, 0.05)
    host = np.repeat(reading_time[:, None], 3, axis=1)
    track = TableTrack(
        host,
        np.outer(reading_time, RATES_DEG_S) % 360.0,
        np.broadcast_to(RATES_DEG_S, host.shape).copy(),
        np.full(len(reading_time), 0.005),
    )
    return samples, track


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=7)
    arguments = parser.parse_args()
    clock = ClockMap(slope=1.0, intercept_s=0.0, spread_s=0.01)
    header = WindowHeader(1, 1, 1, "bench", 1)
    print("output rate   samples   median per window   16 slots")
    for rate_hz in (100.0, 400.0, 2000.0):
        samples, track = window(rate_hz)
        times = []
        for _ in range(arguments.repeats):
            started = time.perf_counter()
            record = reduce_window(header, "rate", samples, track, clock, SLOT)
            times.append(time.perf_counter() - started)
        assert record.force_moments is not None and record.rate_moments is not None
        median = statistics.median(times)
        print(
            f"{rate_hz:8.0f} Hz {len(samples.sample_time_s):9d} {median * 1e3:13.0f} ms "
            f"{16 * median:12.1f} s"
        )


if __name__ == "__main__":
    main()
