"""The overlapping Allan deviation against the textbook forms of white noise and a random walk."""

from __future__ import annotations

import numpy as np
import pytest

from turncal.service.calibration.allan import allan_deviation

RATE_HZ = 10.0
HOURS = 6.0


def bound(tau_s: float, record_s: float) -> float:
    """Four times the relative standard error of an Allan deviation from ``record_s / tau_s``
    averaging intervals (about 1 / sqrt(2 (intervals - 1)), a non-overlapping count)."""
    return 4.0 / np.sqrt(2.0 * (record_s / tau_s - 1.0))


def test_white_noise_falls_as_one_over_root_tau() -> None:
    density = 2.0e-3  # units per sqrt(Hz)
    rng = np.random.default_rng(3)
    n = int(HOURS * 3600 * RATE_HZ)
    samples = density * np.sqrt(RATE_HZ) * rng.standard_normal((n, 3))
    taus = np.array([0.2, 1.0, 10.0, 100.0, 1000.0])
    measured = allan_deviation(samples, RATE_HZ, taus)
    expected = density / np.sqrt(taus)
    relative = np.abs(measured / expected[:, None] - 1.0)
    for row, tau in enumerate(taus):
        assert np.all(relative[row] < bound(tau, n / RATE_HZ)), (tau, relative[row])


def test_a_random_walk_rises_as_root_tau_over_three() -> None:
    walk = 1.0e-4  # units per sqrt(s)
    rng = np.random.default_rng(4)
    n = int(HOURS * 3600 * RATE_HZ)
    samples = np.cumsum(walk / np.sqrt(RATE_HZ) * rng.standard_normal(n))
    taus = np.array([10.0, 100.0, 1000.0])
    measured = allan_deviation(samples, RATE_HZ, taus)
    expected = walk * np.sqrt(taus / 3.0)
    assert np.all(np.abs(measured / expected - 1.0) < [bound(t, n / RATE_HZ) for t in taus])


def test_a_tau_outside_the_record_is_refused() -> None:
    with pytest.raises(ValueError, match="tau 100 s needs 1 to"):
        allan_deviation(np.zeros(300), RATE_HZ, np.array([100.0]))
