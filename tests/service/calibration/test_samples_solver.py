"""The samples mode on synthetic gyro data: honest sigmas, far smaller than the means' alone.

Each rate window turns about a tilted axis, so the rate in IMU axes has a
constant part and a part that rotates at the table's rate (as a fast outer
gimbal with the middle one tilted does). The samples are generated here from
that analytic reference with a time offset, white noise and (in one test) a
Gauss-Markov bias on a fine grid; ``rate_moments`` and ``solve_samples`` see
only the samples, the nominal reference and its derivative.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import pytest
from scipy.signal import lfilter

from turncal.service.calibration.moments import RateMoments, rate_moments
from turncal.service.calibration.noise_model import BiasInstability, instability_covariance
from turncal.service.calibration.samples_solver import solve_samples
from turncal.service.calibration.solver import SolverError, flatten, solve_triad

RATE_HZ = 100.0
WINDOW_S = 20.0
WHITE = 2e-3
"""Per-sample white noise of the gyro (rad/s)."""
OFFSET_PRIOR_S = 2e-3
FITTED_OFFSET_S = 2e-5
"""1-sigma of a window's own time-offset fit (its samples determine it)."""


def rotation(rng: np.random.Generator) -> np.ndarray:
    q, r = np.linalg.qr(rng.standard_normal((3, 3)))
    result: np.ndarray = q * np.sign(np.diag(r))
    return result


def window_reference(
    rng: np.random.Generator, speed: float
) -> Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]]:
    """Rate (n, 3) and its time derivative at times t for a spin of ``speed`` rad/s about
    a tilted axis."""
    axes = rotation(rng)
    tilt = rng.uniform(0.9, 1.4)
    phase = rng.uniform(0, 2 * np.pi)
    return lambda t: _spin(axes, tilt, speed * t + phase, speed)


def _spin(
    axes: np.ndarray, tilt: float, angle: np.ndarray, speed: float
) -> tuple[np.ndarray, np.ndarray]:
    local = np.column_stack(
        [
            np.full_like(angle, np.cos(tilt)),
            np.sin(tilt) * np.cos(angle),
            np.sin(tilt) * np.sin(angle),
        ]
    )
    local_rate = np.column_stack(
        [np.zeros_like(angle), -np.sin(tilt) * np.sin(angle), np.sin(tilt) * np.cos(angle)]
    )
    return speed * local @ axes.T, speed**2 * local_rate @ axes.T


def gauss_markov(rng: np.random.Generator, term: BiasInstability, count: int, step: float):
    decay = np.exp(-step / term.tau_s)
    drive = term.sigma * np.sqrt(1 - decay**2) * rng.standard_normal((count, 3))
    start = term.sigma * rng.standard_normal(3)
    return lfilter([1.0], [1.0, -decay], drive, axis=0, zi=(decay * start)[None, :])[0]


def simulate(
    seed: int, wander: BiasInstability | None = None
) -> tuple[np.ndarray, np.ndarray, np.ndarray, list[RateMoments | None], np.ndarray, np.ndarray]:
    """A run of static and rate windows; the truth (K, b) and the solver's inputs."""
    rng = np.random.default_rng(seed)
    K = np.eye(3) + 1e-3 * rng.standard_normal((3, 3))
    b = 1e-3 * rng.standard_normal(3)
    speeds = [0.0] * 6 + [0.5, 1.0, 2.0, 3.5, -1.5, -3.0]
    count = int(WINDOW_S * RATE_HZ)
    local_t = np.arange(count) / RATE_HZ
    total = len(speeds) * (count + int(5 * RATE_HZ))
    bias = np.zeros((total, 3)) if wander is None else gauss_markov(rng, wander, total, 1 / RATE_HZ)
    references, means, errors, moments, starts = [], [], [], [], []
    for index, speed in enumerate(speeds):
        start = index * (count + int(5 * RATE_HZ))
        t = start / RATE_HZ + local_t
        offset = OFFSET_PRIOR_S * rng.standard_normal()
        # the window's own time-base fit: the offset to FITTED_OFFSET_S (the reference is
        # evaluated there, as a window reduction does)
        fitted = offset + FITTED_OFFSET_S * rng.standard_normal()
        if speed == 0.0:
            rate = np.tile(7.3e-5 * rotation(rng)[:, 0], (count, 1))
            derivative, true_rate = np.zeros_like(rate), rate
        else:
            spin = window_reference(rng, speed)
            true_rate = spin(local_t + offset)[0]
            rate, derivative = spin(local_t + fitted)
        measured = true_rate @ K.T + b + bias[start : start + count]
        measured += WHITE * rng.standard_normal(measured.shape)
        references.append(rate.mean(axis=0))
        means.append(measured.mean(axis=0))
        # as a window reduction states it: the mean's noise and its reference's timing sigma
        errors.append(np.hypot(WHITE / np.sqrt(count), derivative.mean(axis=0) * FITTED_OFFSET_S))
        starts.append(t[0])
        if speed == 0.0:
            moments.append(None)
            continue
        columns = np.zeros((count, 3, 5))
        columns[:, :, 0] = derivative
        columns[:, :, 1] = derivative * (local_t - local_t.mean())[:, None]
        prior = np.array([OFFSET_PRIOR_S, 1e-4, 0.0, 0.0, 0.0])
        fit_sigma = np.array([FITTED_OFFSET_S, 1e-7, 0.0, 0.0, 0.0])
        state = np.array([fitted, 0.0, 0.0, 0.0, 0.0])
        moments.append(
            rate_moments(rate, measured, columns, t, state, prior, fit_sigma, abs(speed))
        )
    truth = np.concatenate([b, K.ravel()])
    span = np.array(starts), np.array(starts) + WINDOW_S
    return np.array(references), np.array(means), np.array(errors), moments, truth, span


def errors_and_sigmas(seed: int, wander: BiasInstability | None = None, stated: bool = False):
    reference, measured, error, moments, truth, span = simulate(seed, wander)
    covariance = None
    if stated and wander is not None:
        covariance = instability_covariance([wander], *span)
    solution = solve_samples(reference, measured, error, moments, None, covariance, span)
    values = np.array(list(flatten("gyro", solution).values()))
    return (values[:, 0] - truth) / values[:, 1], values[:, 1]


def test_samples_mode_sigmas_are_honest_under_white_noise_and_time_offsets() -> None:
    errors = np.concatenate([errors_and_sigmas(seed)[0] for seed in range(40)])
    assert 0.8 < errors.std() < 1.2, errors.std()
    assert np.abs(errors).max() < 5.0


def test_samples_carry_far_more_of_K_than_the_window_means() -> None:
    ratios = []
    for seed in range(5):
        reference, measured, error, moments, _, span = simulate(seed)
        means_only = solve_triad(reference, measured, error)
        samples = solve_samples(reference, measured, error, moments, None, None, span)
        assert samples.samples_rejected == ()
        ratios.append(means_only.K_sigma / samples.K_sigma)
    assert np.min(ratios) > 1.2 and np.median(ratios) > 2.5, np.round(ratios, 1)


def test_samples_that_do_not_follow_the_joint_solution_are_set_aside() -> None:
    """One window's reference turned by 10 deg about its spin (a time base in the wrong
    basin): its samples are set aside, its mean kept, and the result stays honest."""
    reference, measured, error, moments, truth, span = simulate(11)
    wrong = next(k for k, m in enumerate(moments) if m is not None)
    moment = moments[wrong]
    assert moment is not None
    turn = np.deg2rad(10.0)
    c, s_ = np.cos(turn), np.sin(turn)
    twisted = np.array([[1.0, 0.0, 0.0], [0.0, c, -s_], [0.0, s_, c]])
    # the same window's samples with the reference turned: rebuild the moments from them
    count = moment.count
    t = np.arange(count) / RATE_HZ
    rng = np.random.default_rng(5)
    spin = window_reference(rng, 2.0)
    true_rate = spin(t)[0]
    rate, derivative = spin(t)
    samples = true_rate + WHITE * rng.standard_normal(true_rate.shape)
    columns = np.zeros((count, 3, 5))
    columns[:, :, 0] = derivative
    bad = rate_moments(
        rate @ twisted.T,
        samples,
        columns,
        t,
        np.zeros(5),
        np.array([OFFSET_PRIOR_S, 1e-4, 0.0, 0.0, 0.0]),
        np.array([FITTED_OFFSET_S, 1e-7, 0.0, 0.0, 0.0]),
        2.0,
    )
    replaced = list(moments)
    replaced[wrong] = bad
    solution = solve_samples(reference, measured, error, replaced, None, None, span)
    assert solution.samples_rejected == (wrong,)
    values = np.array(list(flatten("gyro", solution).values()))
    assert np.max(np.abs((values[:, 0] - truth) / values[:, 1])) < 4.0


def test_a_wandering_bias_stays_honest_when_stated() -> None:
    wander = BiasInstability(5e-4, 100.0)
    errors = np.concatenate([errors_and_sigmas(seed, wander, True)[0] for seed in range(30)])
    assert 0.7 < errors.std() < 1.3, errors.std()
    assert np.abs(errors).max() < 5.0


def test_moments_round_trip_through_json() -> None:
    moments = simulate(3)[3][-1]
    assert moments is not None
    again = RateMoments.from_json(moments.to_json())
    assert np.isinf(again.prior_sigma[-1])
    for name in ("rr", "rn", "nn", "ny", "yy", "state", "white_variance", "long_run_factor"):
        np.testing.assert_array_equal(getattr(again, name), getattr(moments, name))
    assert again.lever_mean is None


def test_lever_arm_moments_round_trip_through_json() -> None:
    """An accelerometer window's moments carry the 12-value reference and its mean lever
    term."""
    random = np.random.default_rng(4)
    n = 500
    force = random.normal(0.0, 1.0, (n, 3))
    lever = random.normal(0.0, 1.0, (n, 3, 3))
    moments = rate_moments(
        force,
        force + random.normal(0.0, 1e-3, (n, 3)),
        random.normal(0.0, 1.0, (n, 3, 5)),
        np.arange(n) / 100.0,
        np.zeros(5),
        np.array([0.01, 1e-4, 0.0, 0.0, 0.0]),
        np.full(5, 1e-4),
        1.0,
        lever=lever,
    )
    again = RateMoments.from_json(moments.to_json())
    assert again.has_lever and again.rr.shape == (12, 12) and again.rn.shape == (3, 12, 8)
    assert again.lever_mean is not None
    np.testing.assert_array_equal(again.lever_mean, lever.mean(axis=0))
    np.testing.assert_array_equal(again.rr, moments.rr)


def test_a_plan_the_samples_cannot_separate_is_refused() -> None:
    reference, measured, error, moments, _, _ = simulate(5)
    static = [m is None for m in moments]
    with pytest.raises(SolverError, match="cannot separate"):
        solve_samples(reference[static][:2], measured[static][:2], error[static][:2], [None, None])
