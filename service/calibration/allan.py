"""Overlapping Allan deviation of a sampled rate or specific force: pure numpy.

For samples ``y_k`` at a constant rate (one column per axis), the integrated
signal ``x_k = sum y / rate`` gives, at averaging time ``tau = m / rate``,

    AVAR(tau) = sum_k (x_{k+2m} - 2 x_{k+m} + x_k)^2 / (2 tau^2 (N - 2m))

over every k (the overlapping estimator, IEEE Std 952). Units: those of the
samples (m/s^2, rad/s), tau in seconds. White noise of density N gives
``N / sqrt(tau)``, a bias random walk K ``K sqrt(tau / 3)``.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]


def allan_deviation(samples: FloatArray, rate_hz: float, tau_s: FloatArray) -> FloatArray:
    """Overlapping Allan deviation of ``samples`` ((n,) or (n, axes)) at ``tau_s`` (s).

    Each tau is rounded to a whole number of samples; tau needs at least 2 of
    them and at most a third of the record. Returns shape (len(tau_s),) or
    (len(tau_s), axes).
    """
    values = np.asarray(samples, dtype=float)
    flat = values.ndim == 1
    columns = values[:, None] if flat else values
    n = len(columns)
    integrated = np.vstack([np.zeros((1, columns.shape[1])), np.cumsum(columns, axis=0)]) / rate_hz
    result = []
    for tau in np.atleast_1d(np.asarray(tau_s, dtype=float)):
        m = round(float(tau) * rate_hz)
        if m < 1 or 3 * m > n:
            raise ValueError(f"tau {tau:g} s needs 1 to {n // 3} samples at {rate_hz:g} Hz")
        second = integrated[2 * m :] - 2.0 * integrated[m:-m] + integrated[: -2 * m]
        actual = m / rate_hz
        result.append(np.sqrt(np.sum(second**2, axis=0) / (2.0 * actual**2 * len(second))))
    deviation: FloatArray = np.array(result)
    return deviation[:, 0] if flat else deviation
