"""Putting the turntable and an IMU on one clock: pure numpy.

The IMU's own sample clock is the time base of a window. Turntable readings
carry host monotonic times; a :class:`ClockMap` fitted to the host arrival
times of IMU frames maps them onto the sample clock. What the clocks cannot
see (filter delay, link latency, scheduling) is estimated from the data: the
measured rates are fitted against the kinematic prediction with a common time
shift (:func:`estimate_time_offset`).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]


class TimingError(ValueError):
    """Too little data to relate the clocks."""


@dataclass(frozen=True)
class ClockMap:
    """``host_time = intercept_s + slope * sample_time`` (lower envelope of arrivals).

    ``spread_s`` is a robust spread of the arrival latencies on the sample
    clock: how far the mapping may be off before the data refine it.
    """

    slope: float
    intercept_s: float
    spread_s: float

    def to_sample_time(self, host_time_s: FloatArray) -> FloatArray:
        """Host monotonic times -> IMU sample-clock times."""
        result: FloatArray = (np.asarray(host_time_s, dtype=float) - self.intercept_s) / self.slope
        return result


def fit_clock(sample_time_s: FloatArray, host_time_s: FloatArray) -> ClockMap:
    """Fit the sample clock to host arrival times.

    Every arrival is no earlier than the sample it carries, so the slope comes
    from a least-squares line and the intercept from the lowest residual.
    """
    sample = np.asarray(sample_time_s, dtype=float)
    host = np.asarray(host_time_s, dtype=float)
    if len(sample) < 2 or np.ptp(sample) <= 0:
        raise TimingError("need arrivals spanning some sample time to fit the clock")
    slope, intercept = np.polyfit(sample - sample[0], host, 1)
    if slope <= 0:
        raise TimingError(f"host time does not advance with sample time (slope {slope})")
    residual = host - (intercept + slope * (sample - sample[0]))
    latency = residual - residual.min()
    spread_host = 1.4826 * float(np.median(np.abs(latency - np.median(latency))))
    sample_period = float(np.median(np.diff(np.sort(sample))))
    return ClockMap(
        slope=float(slope),
        intercept_s=float(intercept + residual.min() - slope * sample[0]),
        spread_s=max(spread_host / float(slope), sample_period),
    )


@dataclass(frozen=True)
class OffsetEstimate:
    """Time shift (s, sample clock) to add to the table trajectory's time base."""

    offset_s: float
    sigma_s: float
    data_sigma_s: float


Prediction = Callable[[float], tuple[FloatArray, FloatArray]]
"""dt -> (predicted rate (n, 3), its time derivative (n, 3)) with the trajectory shifted by dt."""


def _projector_residual(basis: FloatArray, columns: FloatArray) -> FloatArray:
    """Residual of each column of ``columns`` after least squares on ``basis``."""
    coefficients = np.linalg.lstsq(basis, columns, rcond=None)[0]
    result: FloatArray = columns - basis @ coefficients
    return result


def estimate_time_offset(
    measured_rate: FloatArray,
    predict: Prediction,
    prior_sigma_s: float,
    iterations: int = 8,
) -> OffsetEstimate:
    """Common time shift between a rate trajectory and the measured rates.

    Model per window: ``y(t) = K w(t + dt) + b`` with K and b free (they are
    the window's own, so scale and misalignment do not bias dt). Gauss-Newton
    on dt, then combined with the clock prior ``0 +- prior_sigma_s``.
    """
    measured = np.asarray(measured_rate, dtype=float)
    n = len(measured)
    offset = 0.0
    data_sigma = np.inf
    for _ in range(iterations):
        rate, rate_derivative = predict(offset)
        basis = np.column_stack([np.ones(n), rate])
        derivative_residual = _projector_residual(basis, rate_derivative)
        measured_residual = _projector_residual(basis, measured)
        information = float(np.sum(derivative_residual**2))
        if information <= 0:
            return OffsetEstimate(0.0, prior_sigma_s, np.inf)
        step = float(np.sum(derivative_residual * measured_residual)) / information
        noise = float(
            np.sqrt(np.sum((measured_residual - step * derivative_residual) ** 2) / (3 * n - 13))
        )
        data_sigma = noise / np.sqrt(information)
        step = float(np.clip(step, -0.1, 0.1))
        offset += step
        if abs(step) < 1e-3 * data_sigma:
            break
    if not np.isfinite(data_sigma) or data_sigma <= 0:
        return OffsetEstimate(0.0, prior_sigma_s, float(data_sigma))
    prior_weight = 1.0 / prior_sigma_s**2 if prior_sigma_s > 0 else np.inf
    data_weight = 1.0 / data_sigma**2
    if np.isinf(prior_weight):
        return OffsetEstimate(0.0, 0.0, float(data_sigma))
    combined = offset * data_weight / (data_weight + prior_weight)
    return OffsetEstimate(
        float(combined), float(1.0 / np.sqrt(data_weight + prior_weight)), float(data_sigma)
    )


def unwrap_with_rate(
    sample_time_s: FloatArray, position_deg: FloatArray, rate_deg_s: FloatArray
) -> FloatArray:
    """Unwrap encoder angles (deg, one axis) using the readback rate between readings.

    Continuous axes report angles modulo 360; between readings the axis moved
    about ``rate * dt``, so each reading is shifted by the whole turns that
    make it agree with that prediction.
    """
    time = np.asarray(sample_time_s, dtype=float)
    position = np.asarray(position_deg, dtype=float)
    rate = np.asarray(rate_deg_s, dtype=float)
    unwrapped = position.copy()
    for k in range(1, len(position)):
        expected = unwrapped[k - 1] + 0.5 * (rate[k] + rate[k - 1]) * (time[k] - time[k - 1])
        unwrapped[k] = position[k] + 360.0 * np.round((expected - position[k]) / 360.0)
    return unwrapped
