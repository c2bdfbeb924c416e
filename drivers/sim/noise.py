"""Coloured sensor noise of a simulated MEMS triad, as a datasheet states it in Allan terms.

Per axis, on top of the white noise (angle / velocity random walk) and the
bias random walk of the truth model:

- **bias instability** as a sum of first-order Gauss-Markov processes, each
  with a standard deviation ``sigma`` (m/s^2 or rad/s) and a correlation time
  ``tau_s``: ``x_k = a x_{k-1} + sigma sqrt(1 - a^2) w_k`` with
  ``a = exp(-dt / tau)``, the exact discretisation, started from its
  stationary distribution. Its Allan variance at averaging time t is
  ``2 sigma^2 (tau/t)^2 (t/tau - 3/2 + 2 e^(-t/tau) - e^(-2 t/tau) / 2)``:
  it rises like a random walk for t below tau and falls like white noise above;
- **output quantisation**: each output rounded to a multiple of its least
  significant bit.

``NOISE_PRESETS`` name the noise of the station file's ``[sim] noise``.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy.signal import lfilter

FloatArray = NDArray[np.float64]

MICRO_G = 1.0e-6 * 9.80665  # m/s^2
DEG_PER_HOUR = math.radians(1.0) / 3600.0  # rad/s


@dataclass(frozen=True)
class GaussMarkov:
    """One first-order Gauss-Markov term: standard deviation (SI) and correlation time (s)."""

    sigma: float
    tau_s: float

    def __post_init__(self) -> None:
        if not (self.sigma >= 0.0 and self.tau_s > 0.0):
            raise ValueError(f"Gauss-Markov term needs sigma >= 0 and tau_s > 0, got {self}")

    def allan_variance(self, tau_s: FloatArray) -> FloatArray:
        """Its Allan variance at averaging times ``tau_s`` (s)."""
        ratio = np.asarray(tau_s, dtype=float) / self.tau_s
        shape = ratio - 1.5 + 2.0 * np.exp(-ratio) - 0.5 * np.exp(-2.0 * ratio)
        result: FloatArray = 2.0 * self.sigma**2 * shape / ratio**2
        return result


NOISE_PRESETS: Mapping[str, Mapping[str, Any]] = {
    "white": {},
    "mems": {
        # Industrial MEMS: in-run bias stability of tens of micro-g and a few deg/h, two
        # correlation times; 20-bit outputs (the shipped CAN IMU's resolution).
        "accel_bias_instability": (
            GaussMarkov(50.0 * MICRO_G, 100.0),
            GaussMarkov(30.0 * MICRO_G, 300.0),
        ),
        "gyro_bias_instability": (
            GaussMarkov(5.0 * DEG_PER_HOUR, 100.0),
            GaussMarkov(3.0 * DEG_PER_HOUR, 300.0),
        ),
        "accel_quantum": 1.0e-4,
        "gyro_quantum": 2.0e-5,
    },
}
"""ImuTruth field values of each named noise (``[sim] noise`` in the station file)."""


class GaussMarkovState:
    """The running state of a triad's Gauss-Markov terms across successive blocks."""

    def __init__(self, terms: tuple[GaussMarkov, ...], rng: np.random.Generator) -> None:
        self.terms = terms
        self._rng = rng
        self._state = [term.sigma * rng.standard_normal(3) for term in terms]

    def sample(self, steps_s: FloatArray) -> FloatArray:
        """The summed terms at samples ``steps_s`` (s) after each other, shape (n, 3)."""
        total = np.zeros((len(steps_s), 3))
        for index, term in enumerate(self.terms):
            decay = np.exp(-np.asarray(steps_s, dtype=float) / term.tau_s)
            drive = (
                term.sigma
                * np.sqrt(1.0 - decay**2)[:, None]
                * self._rng.standard_normal((len(steps_s), 3))
            )
            values = _first_order(decay, drive, self._state[index])
            self._state[index] = values[-1].copy()
            total += values
        return total


def _first_order(decay: FloatArray, drive: FloatArray, start: FloatArray) -> FloatArray:
    """``x_k = decay_k x_{k-1} + drive_k`` from ``x_{-1} = start``, shape (n, 3)."""
    first: FloatArray = decay[0] * start + drive[0]
    if len(decay) == 1:
        return first[None, :]
    if np.allclose(decay[1:], decay[1], rtol=1e-12, atol=0.0):
        rest, _ = lfilter([1.0], [1.0, -decay[1]], drive[1:], axis=0, zi=(decay[1] * first)[None])
        stacked: FloatArray = np.vstack([first, np.asarray(rest, dtype=float)])
        return stacked
    values = np.empty_like(drive)
    values[0] = first
    for k in range(1, len(decay)):
        values[k] = decay[k] * values[k - 1] + drive[k]
    return values


def quantised(values: FloatArray, quantum: float) -> FloatArray:
    """``values`` rounded to multiples of ``quantum`` (unchanged when it is 0)."""
    if quantum <= 0.0:
        return values
    result: FloatArray = np.round(values / quantum) * quantum
    return result
