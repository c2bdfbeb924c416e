"""The least-squares solver on synthetic windows with known truth."""

import numpy as np
import pytest

from turncal.service.calibration import solver


def balanced_references(g: float = 9.8) -> np.ndarray:
    """Gravity along +-x, +-y, +-z, four times each (the accel-24 plan)."""
    directions = np.vstack([np.eye(3), -np.eye(3)])
    return np.repeat(directions, 4, axis=0) * g


def random_truth(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    K = np.eye(3) + rng.normal(0, 3e-3, (3, 3))
    bias = rng.normal(0, 0.1, 3)
    return K, bias


def test_noiseless_recovery_is_exact() -> None:
    rng = np.random.default_rng(1)
    K, bias = random_truth(rng)
    reference = balanced_references()
    measured = reference @ K.T + bias
    solution = solver.solve_triad(reference, measured, np.full_like(measured, 1e-4))
    np.testing.assert_allclose(solution.K, K, atol=1e-12)
    np.testing.assert_allclose(solution.bias, bias, atol=1e-12)
    assert solution.residual_rms < 1e-12


def test_rank_deficient_plan_is_refused() -> None:
    reference = np.zeros((10, 3))
    reference[:, 0] = np.linspace(-1, 1, 10)
    reference[:, 2] = np.linspace(-1, 1, 10) ** 2  # y never excited: rank 3
    with pytest.raises(solver.SolverError, match="rank 3 < 4"):
        solver.solve_triad(reference, reference, None)


def test_too_few_windows_and_bad_errors() -> None:
    reference = balanced_references()[:4]
    with pytest.raises(solver.SolverError, match="at least 5 windows"):
        solver.solve_triad(reference, reference)
    reference = balanced_references()
    with pytest.raises(solver.SolverError, match="positive and finite"):
        solver.solve_triad(reference, reference, np.zeros_like(reference))


def test_sigmas_are_honest_monte_carlo() -> None:
    """Normalised errors over 400 noisy solves have unit spread (bounds from 4800 samples)."""
    rng = np.random.default_rng(7)
    reference = balanced_references()
    noise = 2e-4
    normalised = []
    for _ in range(400):
        K, bias = random_truth(rng)
        measured = reference @ K.T + bias + rng.normal(0, noise, reference.shape)
        solution = solver.solve_triad(reference, measured, np.full_like(measured, noise))
        normalised.append((solution.K - K).ravel() / solution.K_sigma.ravel())
        normalised.append((solution.bias - bias) / solution.bias_sigma)
    values = np.concatenate(normalised)
    # The sigma floor max(1, chi2/dof) makes sigmas slightly conservative, never optimistic.
    spread = values.std()
    assert 0.85 < spread < 1.0 + 4 / np.sqrt(2 * len(values))
    assert abs(values.mean()) < 4 / np.sqrt(len(values))


def test_predicted_sigma_matches_design() -> None:
    """Balanced 24 gives bias 0.204 and scale 0.354 per unit window noise, in g units.

    The figures of docs/design.md section 2.
    """
    reference = balanced_references(g=1.0)
    design = solver.design_matrix(reference)
    covariance = solver.parameter_covariance(design, np.ones(len(reference)))
    np.testing.assert_allclose(
        np.sqrt(np.diag(covariance)), [1 / np.sqrt(24), *[1 / np.sqrt(8)] * 3]
    )


def test_apply_inverts_the_model() -> None:
    rng = np.random.default_rng(3)
    K, bias = random_truth(rng)
    truth = rng.normal(0, 5, (50, 3))
    np.testing.assert_allclose(
        solver.apply_calibration(K, bias, truth @ K.T + bias), truth, atol=1e-12
    )


def test_parameter_names_follow_the_contract() -> None:
    names = solver.parameter_names("gyro")
    assert names[:3] == ["gyro.b.x", "gyro.b.y", "gyro.b.z"]
    assert names[3:6] == ["gyro.K.xx", "gyro.K.xy", "gyro.K.xz"]
    assert names[-1] == "gyro.K.zz" and len(names) == 12


def test_linear_bias_drift_is_modelled_when_times_are_given() -> None:
    """A drift during a one-way plan biases K unless the time column models it."""
    rng = np.random.default_rng(11)
    K, bias = random_truth(rng)
    angles = np.deg2rad(np.arange(72) * 5.0)
    reference = 9.8 * np.column_stack(
        [np.sin(angles), np.sin(angles) * np.cos(angles), np.cos(angles)]
    )
    time = np.arange(72) * 35.0
    drift = np.array([2e-6, -3e-6, 1e-6])  # per second
    noise = 2e-5
    centred = time - time.mean()
    measured = reference @ K.T + bias + np.outer(centred, drift)
    measured += rng.normal(0, noise, measured.shape)
    errors = np.full_like(measured, noise)
    plain = solver.solve_triad(reference, measured, errors)
    modelled = solver.solve_triad(reference, measured, errors, time)
    assert modelled.bias_drift is not None and modelled.bias_drift_sigma is not None
    assert np.all(np.abs(modelled.bias_drift - drift) < 4 * modelled.bias_drift_sigma)
    assert np.all(np.abs(modelled.K - K) < 4 * modelled.K_sigma)
    assert np.max(np.abs(plain.K - K) / plain.K_sigma) > 10


def test_degenerate_window_times_are_refused() -> None:
    reference = balanced_references()
    with pytest.raises(solver.SolverError, match="bias drift cannot be separated"):
        solver.solve_triad(reference, reference, None, np.zeros(len(reference)))
