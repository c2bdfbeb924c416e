"""The samples mode's accelerometer: rate windows with an unknown lever-arm error.

Synthetic runs on the table's kinematics: static windows, and rate windows whose
specific force carries ``w x (w x r) + dw/dt x r`` for a lever arm the solver is
told is zero. Each rate window's time offset is fitted to within a small sigma, as a
reduction does; ``rate_moments`` and ``solve_samples`` see only what a stored
window holds. K, b and the lever-arm error must come out within their sigmas.
"""

from __future__ import annotations

import numpy as np

from turncal.service.calibration import kinematics
from turncal.service.calibration.moments import RateMoments, rate_moments
from turncal.service.calibration.samples_solver import solve_samples
from turncal.service.calibration.solver import TriadSolution, flatten

RATE_HZ = 50.0
WINDOW_S = 20.0
WHITE = 5e-3
"""Per-sample white noise of the accelerometer (m/s^2)."""
G = 9.806
OFFSET_PRIOR_S = 2e-3
FITTED_OFFSET_S = 2e-5
GEOMETRY = kinematics.Geometry()
RATES_DEG_S = ((90.0, 30.0, 20.0), (-60.0, 45.0, -15.0), (120.0, -20.0, 40.0), (30.0, 10.0, 80.0))


def force_at(
    angles_deg: np.ndarray, rates_deg_s: np.ndarray, lever_m: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Specific force (n, 3) with ``lever_m`` and its derivative per metre (n, 3, 3)."""
    gimbal = np.deg2rad(angles_deg)
    gimbal_rate = np.broadcast_to(np.deg2rad(rates_deg_s), gimbal.shape)
    attitude = kinematics.C_nb(GEOMETRY, gimbal)
    rate = kinematics.body_rate(GEOMETRY, gimbal, gimbal_rate)
    accel = kinematics.body_angular_acceleration(
        GEOMETRY, gimbal, gimbal_rate, np.zeros_like(gimbal)
    )
    force = kinematics.specific_force_body(attitude, G, rate, accel, lever_m)
    return force, kinematics.lever_arm_sensitivity(rate, accel)


def simulate(
    seed: int, spoiled: int | None = None
) -> tuple[np.ndarray, np.ndarray, np.ndarray, list[RateMoments | None], np.ndarray]:
    """Solver inputs of one run and the truth (b, K, lever arm); with ``spoiled``, that rate
    window's samples follow another K (as from a table that did not turn as read)."""
    rng = np.random.default_rng(seed)
    K = np.eye(3) + 1e-3 * rng.standard_normal((3, 3))
    b = 0.01 * rng.standard_normal(3)
    lever = rng.uniform(-0.05, 0.05, 3)
    count = int(WINDOW_S * RATE_HZ)
    local_t = np.arange(count) / RATE_HZ
    references, means, errors, moments = [], [], [], []
    for _ in range(12):
        reference = force_at(rng.uniform(-180, 180, (1, 3)), np.zeros(3), np.zeros(3))[0][0]
        references.append(reference)
        means.append(K @ reference + b + WHITE / np.sqrt(count) * rng.standard_normal(3))
        errors.append(np.full(3, WHITE / np.sqrt(count)))
        moments.append(None)
    for index, rates in enumerate(np.array(RATES_DEG_S)):
        start = rng.uniform(-180, 180, 3)
        offset = OFFSET_PRIOR_S * rng.standard_normal()
        fitted = offset + FITTED_OFFSET_S * rng.standard_normal()
        true_force = force_at(start + np.outer(local_t + offset, rates), rates, lever)[0]
        force, per_metre = force_at(start + np.outer(local_t + fitted, rates), rates, np.zeros(3))
        measured = true_force @ K.T + b + WHITE * rng.standard_normal(true_force.shape)
        if index == spoiled:
            measured += true_force @ (0.01 * np.eye(3))
        derivative = np.gradient(force, local_t, axis=0)
        columns = np.zeros((count, 3, 5))
        columns[:, :, 0] = derivative
        columns[:, :, 1] = derivative * (local_t - local_t.mean())[:, None]
        references.append(force.mean(axis=0))
        means.append(measured.mean(axis=0))
        errors.append(measured.std(axis=0) / np.sqrt(count))  # as stored: the signal's spread
        moments.append(
            rate_moments(
                force,
                measured,
                columns,
                local_t,
                np.array([fitted, 0.0, 0.0, 0.0, 0.0]),
                np.array([OFFSET_PRIOR_S, 1e-4, 0.0, 0.0, 0.0]),
                np.array([FITTED_OFFSET_S, 1e-7, 0.0, 0.0, 0.0]),
                float(np.deg2rad(np.max(np.abs(rates[1:])))),
                lever=per_metre,
            )
        )
    truth = np.concatenate([b, K.ravel(), lever])
    return np.array(references), np.array(means), np.array(errors), moments, truth


def normalised(solution: TriadSolution, truth: np.ndarray) -> np.ndarray:
    assert solution.lever_arm_error is not None and solution.lever_arm_error_sigma is not None
    values = np.array(list(flatten("accel", solution).values()))
    estimate = np.concatenate([values[:, 0], solution.lever_arm_error])
    sigma = np.concatenate([values[:, 1], solution.lever_arm_error_sigma])
    result: np.ndarray = (estimate - truth) / sigma
    return result


def test_K_b_and_the_lever_arm_error_are_honest() -> None:
    """30 runs: the 12 parameters and the 3 lever-arm components spread as their sigmas
    say, and the lever arm is known to well under a millimetre."""
    errors, sigmas = [], []
    for seed in range(30):
        *inputs, truth = simulate(seed)
        solution = solve_samples(*inputs)
        errors.append(normalised(solution, truth))
        assert solution.lever_arm_error_sigma is not None
        sigmas.append(solution.lever_arm_error_sigma)
    values = np.concatenate(errors)
    summary = f"std {values.std():.2f}, worst {np.abs(values).max():.2f}"
    print(summary, f"lever arm sigma {np.median(sigmas) * 1e3:.3f} mm")
    assert 0.7 < values.std() < 1.3 and np.abs(values).max() < 5.0, summary
    assert np.max(sigmas) < 1e-3


def test_a_rate_window_that_does_not_fit_is_left_out_whole() -> None:
    """A rate window whose accelerometer samples follow another K is set aside, mean and
    all (its mean's reference needs the lever arm), and the rest stays
    honest."""
    *inputs, truth = simulate(3, spoiled=2)
    solution = solve_samples(*inputs)
    assert solution.samples_rejected == (12 + 2,)
    assert len(solution.residuals) == 12 + 3
    assert np.abs(normalised(solution, truth)).max() < 4.0
