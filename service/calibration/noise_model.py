"""Correlated sensor noise in window means: the covariance a solver must weigh them with.

A MEMS datasheet states its noise in Allan terms: white noise (velocity or
angle random walk) and a bias instability. The white part averages out within
a window (its share is the window's own standard error); the bias instability
does not: it wanders over minutes, so consecutive windows share it and a plan
that steps its orientations smoothly turns it into scale-factor error.

The bias instability is modelled as a sum of first-order Gauss-Markov terms
with autocovariance ``sigma^2 exp(-|dt| / tau)``. The covariance of the means of
windows ``[a_i, b_i]`` and ``[a_j, b_j]`` (sample-clock seconds) is exact:

    cov = sigma^2 / (T_i T_j) (F(b_j - a_i) - F(b_j - b_i) - F(a_j - a_i) + F(a_j - b_i))

with ``F(x) = tau^2 (exp(-|x| / tau) - 1) + tau |x|`` (the kernel integrated
twice) and ``T = b - a``. Pure numpy; SI units (m/s^2, rad/s, s).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class BiasInstability:
    """One Gauss-Markov term of a bias instability: std (SI) and correlation time (s)."""

    sigma: float
    tau_s: float


@dataclass(frozen=True)
class TriadNoise:
    """The stated noise of one triad, the same on each axis (SI units).

    ``white_density`` per sqrt(Hz) (None: not stated), ``instability`` the
    Gauss-Markov terms of its bias instability.
    """

    white_density: float | None = None
    instability: tuple[BiasInstability, ...] = ()


def _twice_integrated(x: FloatArray, tau_s: float) -> FloatArray:
    distance = np.abs(x)
    result: FloatArray = tau_s**2 * (np.exp(-distance / tau_s) - 1.0) + tau_s * distance
    return result


def gauss_markov_covariance(
    term: BiasInstability, start_s: FloatArray, end_s: FloatArray
) -> FloatArray:
    """(n, n) covariance of the means over windows ``[start_s, end_s]`` of one term."""
    a = np.asarray(start_s, dtype=float)
    b = np.asarray(end_s, dtype=float)
    length = b - a
    if np.any(length <= 0.0):
        raise ValueError("every window must end after it starts")
    tau = term.tau_s
    double = (
        _twice_integrated(b[None, :] - a[:, None], tau)
        - _twice_integrated(b[None, :] - b[:, None], tau)
        - _twice_integrated(a[None, :] - a[:, None], tau)
        + _twice_integrated(a[None, :] - b[:, None], tau)
    )
    result: FloatArray = term.sigma**2 * double / np.outer(length, length)
    return result


def instability_covariance(
    terms: Sequence[BiasInstability], start_s: FloatArray, end_s: FloatArray
) -> FloatArray:
    """(n, n) covariance of window means from every term of a bias instability."""
    n = len(np.asarray(start_s))
    total = np.zeros((n, n))
    for term in terms:
        total += gauss_markov_covariance(term, start_s, end_s)
    return total
