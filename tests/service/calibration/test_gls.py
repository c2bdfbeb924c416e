"""Window means under a wandering bias: the generalised least squares keeps its sigmas honest.

The noise of each window mean is simulated here on its own (a Gauss-Markov
process on a 0.5 s grid, averaged over the window), not through noise_model's
closed form, over the accelerometer rows of the shipped plans' kinematics, on
the three axes of each simulated unit (each its own wander, of the same terms).
"""

from __future__ import annotations

from functools import cache

import numpy as np
import pytest
from scipy.signal import lfilter

from turncal.service.calibration.gls import fit_axes
from turncal.service.calibration.noise_model import BiasInstability, instability_covariance
from turncal.service.calibration.solver import design_matrix
from turncal.service.plans.design import planned_rows
from turncal.service.plans.search_path import SearchPath
from turncal.service.plans.station_file import default_sim_station

G = 9.80665
UG = 1e-6 * G
WHITE_UG_RTHZ = 100.0
UNITS = 50
"""Units per case; each gives three axes."""


@cache
def plan(name: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Accelerometer rows of a shipped profile: reference (n, 3), window start and end (s)."""
    accel, _ = planned_rows([SearchPath.of(environ={}).profile(name)], default_sim_station())
    reference = np.array([row[0] for row in accel])
    dwell = np.array([row[1] for row in accel])
    middle = np.array([row[2] for row in accel])
    return reference, middle - dwell / 2, middle + dwell / 2


def wander(rng: np.random.Generator, terms: list[BiasInstability], start, end) -> np.ndarray:
    """The window means of a sum of Gauss-Markov terms, from a 0.5 s grid."""
    step = 0.5
    grid = np.arange(start.min() - 1.0, end.max() + 1.0, step)
    total = np.zeros(len(grid))
    for term in terms:  # x_k = decay x_(k-1) + drive_k, from a stationary start
        decay = np.exp(-step / term.tau_s)
        drive = term.sigma * np.sqrt(1 - decay**2) * rng.standard_normal(len(grid))
        start_value = term.sigma * rng.standard_normal()
        total += lfilter([1.0], [1.0, -decay], drive, zi=[decay * start_value])[0]
    cumulative = np.concatenate([[0.0], np.cumsum(total) * step])
    low, high = np.searchsorted(grid, start), np.searchsorted(grid, end)
    means: np.ndarray = (cumulative[high] - cumulative[low]) / ((high - low) * step)
    return means


def normalised_errors(
    name: str,
    truth: list[BiasInstability],
    stated: list[BiasInstability],
    seed: int,
    correlated: bool = True,
) -> np.ndarray:
    """(estimate - true) / sigma of bias and the axis's row of K, per axis of UNITS units.

    ``correlated`` False solves as weighted least squares of independent windows.
    """
    reference, start, end = plan(name)
    design = design_matrix(reference, (start + end) / 2)
    white = WHITE_UG_RTHZ * UG / np.sqrt(end - start)
    covariance = instability_covariance(stated, start, end) if stated else None
    rng = np.random.default_rng(seed)
    errors = []
    white_variance = np.repeat(white[:, None] ** 2, 3, axis=1)
    for _ in range(UNITS):
        true = rng.normal(0.0, 1e-2, (design.shape[1], 3))
        observed = design @ true + white[:, None] * rng.standard_normal((len(start), 3))
        observed += np.stack([wander(rng, truth, start, end) for _ in range(3)], axis=1)
        span = (start, end) if correlated else None
        fits = fit_axes(design, observed, white_variance, covariance, span)
        for axis, fit in enumerate(fits):
            errors.append((fit.estimate - true[:, axis]) / np.sqrt(np.diag(fit.covariance)))
    chosen = [0, -3, -2, -1]  # bias and the axis's row of K (the drift is not reported)
    result: np.ndarray = np.array(errors)[:, chosen]
    return result


MEMS = [BiasInstability(50 * UG, 100.0), BiasInstability(30 * UG, 300.0)]


@pytest.mark.parametrize("name", ["accel-24", "paper-accel-72"])
def test_with_the_stated_instability_every_sigma_is_honest(name: str) -> None:
    errors = normalised_errors(name, MEMS, MEMS, seed=1)
    assert 0.85 < errors.std() < 1.15, errors.std(axis=0)
    assert np.abs(errors).max() < 4.5


def test_white_noise_alone_is_not_made_conservative_by_the_extra_term() -> None:
    errors = normalised_errors("accel-24", [], [], seed=2)
    assert 0.85 < errors.std() < 1.15, errors.std(axis=0)


@pytest.mark.parametrize("name", ["accel-24", "paper-accel-72"])
def test_without_a_stated_instability_the_residuals_keep_every_sigma_honest(name: str) -> None:
    """REML's wander alone, averaged over its correlation times: bias and K honest."""
    errors = normalised_errors(name, MEMS, [], seed=3)
    assert 0.7 < errors.std() < 1.3, errors.std(axis=0)
    assert np.all(errors.std(axis=0) < 1.3), errors.std(axis=0)
    assert np.abs(errors).max() < 5.0


def test_a_wander_one_axis_can_hide_is_found_by_the_triad() -> None:
    """At a third of accel-24's span a wander often looks like a constant to one axis's
    residuals (each axis fitted alone, as before 2026-12-18, 210 axes: bias std 2.2,
    worst 15.5); the three axes' residuals together keep the bias honest."""
    slow = [BiasInstability(30 * UG, 300.0)]
    errors = normalised_errors("accel-24", slow, [], seed=6)
    assert 0.7 < errors.std() < 1.3, errors.std(axis=0)
    assert errors[:, 0].std() < 1.5, errors.std(axis=0)
    assert np.abs(errors).max() < 5.0


def test_a_wander_slower_than_the_run_needs_the_stated_term() -> None:
    """A correlation time longer than the plan's span looks like the bias to the residuals:
    REML alone under-covers the bias, the stated term does not."""
    slow = [BiasInstability(50 * UG, 2000.0)]
    alone = normalised_errors("accel-24", slow, [], seed=5)
    assert alone[:, 0].std() > 2.0, alone.std(axis=0)
    stated = normalised_errors("accel-24", slow, slow, seed=5)
    assert 0.7 < stated[:, 0].std() < 1.3, stated.std(axis=0)


def test_independent_windows_are_not_honest_under_a_wandering_bias() -> None:
    """What the test above guards against: the paper's weighted LS, the same data."""
    errors = normalised_errors("paper-accel-72", MEMS, [], seed=4, correlated=False)
    assert errors.std() > 2.0, errors.std(axis=0)
