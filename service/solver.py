"""The paper's least-squares calibration of one sensor triad: pure numpy.

Model per triad: ``y = K x + b`` with ``K = I + M`` (row = output axis,
column = input axis). For n windows the rows ``[1, x_i^T]`` form the design
matrix A and ``Y = A X`` is solved for the 4x3 ``X = [b^T; K^T]`` by
weighted least squares (QR via ``numpy.linalg.lstsq``, never ``(A^T A)^-1``).
Units are whatever the caller passes (SI in turncal).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.linalg import solve_triangular

FloatArray = NDArray[np.float64]

SOLVER_VERSION = "1.0.0"
AXIS_NAMES = ("x", "y", "z")


class SolverError(ValueError):
    """The windows cannot determine the parameters (too few, rank < 4, bad values)."""


@dataclass(frozen=True)
class TriadSolution:
    """Estimated bias and K of one triad with 1-sigmas (caller's units).

    ``variance_factor`` is chi^2 / dof of the weighted residuals per output
    axis; sigmas are scaled by ``sqrt(max(1, variance_factor))`` so that they
    stay honest when the scatter exceeds the measured window noise.
    """

    bias: FloatArray
    K: FloatArray
    bias_sigma: FloatArray
    K_sigma: FloatArray
    residuals: FloatArray
    residual_rms: float
    condition: float
    variance_factor: FloatArray

    def apply(self, measured: FloatArray) -> FloatArray:
        """Calibrated input ``x_hat = K^-1 (y - b)`` for outputs of shape (..., 3)."""
        return apply_calibration(self.K, self.bias, measured)


def apply_calibration(K: FloatArray, bias: FloatArray, measured: FloatArray) -> FloatArray:
    """``x_hat = K^-1 (y - b)`` for outputs ``y`` of shape (..., 3)."""
    corrected = np.asarray(measured, dtype=float) - bias
    solved = np.linalg.solve(K, corrected.reshape(-1, 3).T).T
    result: FloatArray = np.asarray(solved, dtype=float).reshape(corrected.shape)
    return result


def design_matrix(reference: FloatArray) -> FloatArray:
    """Rows ``[1, x_i^T]`` of the calibration equation, shape (n, 4)."""
    reference = np.asarray(reference, dtype=float)
    return np.column_stack([np.ones(len(reference)), reference])


def design_condition(reference: FloatArray) -> float:
    """Condition number of the design matrix ``[1, x]`` in the caller's units."""
    return float(np.linalg.cond(design_matrix(reference)))


def parameter_covariance_unit(reference: FloatArray, weights: FloatArray) -> FloatArray:
    """``(A^T W A)^-1`` for one output axis, computed from the QR factor of ``sqrt(W) A``."""
    scaled = design_matrix(reference) * np.sqrt(weights)[:, None]
    R = np.linalg.qr(scaled, mode="r")
    R_inverse = solve_triangular(R, np.eye(4))
    covariance: FloatArray = R_inverse @ R_inverse.T
    return covariance


def solve_triad(
    reference: FloatArray, measured: FloatArray, standard_error: FloatArray | None = None
) -> TriadSolution:
    """Solve ``measured = K reference + b`` for one triad.

    ``reference`` and ``measured`` are (n, 3) window means; ``standard_error``
    is the (n, 3) 1-sigma of each measured mean (None: equal weights, sigma
    from the residuals alone).
    """
    reference = np.asarray(reference, dtype=float)
    measured = np.asarray(measured, dtype=float)
    n = len(reference)
    if reference.shape != (n, 3) or measured.shape != (n, 3):
        raise SolverError(f"reference and measured must be (n, 3), got {reference.shape}")
    if n < 5:
        raise SolverError(f"need at least 5 windows for 4 parameters per axis, got {n}")
    if not (np.all(np.isfinite(reference)) and np.all(np.isfinite(measured))):
        raise SolverError("windows contain non-finite values")
    A = design_matrix(reference)
    rank = int(np.linalg.matrix_rank(A / np.abs(A).max(axis=0).clip(min=1e-300)))
    if rank < 4:
        raise SolverError(f"design matrix has rank {rank} < 4: the plan cannot separate K and b")
    if standard_error is None:
        errors = np.ones((n, 3))
    else:
        errors = np.asarray(standard_error, dtype=float)
        if errors.shape != (n, 3) or np.any(errors <= 0) or not np.all(np.isfinite(errors)):
            raise SolverError("standard errors must be positive and finite, shape (n, 3)")
    X = np.empty((4, 3))
    sigma = np.empty((4, 3))
    variance_factor = np.empty(3)
    for axis in range(3):
        weights = 1.0 / errors[:, axis] ** 2
        root = np.sqrt(weights)
        X[:, axis] = np.linalg.lstsq(A * root[:, None], measured[:, axis] * root, rcond=None)[0]
        weighted_residual = (measured[:, axis] - A @ X[:, axis]) * root
        chi2_per_dof = float(weighted_residual @ weighted_residual) / (n - 4)
        variance_factor[axis] = chi2_per_dof
        scale = chi2_per_dof if standard_error is None else max(1.0, chi2_per_dof)
        covariance = parameter_covariance_unit(reference, weights) * scale
        sigma[:, axis] = np.sqrt(np.diag(covariance))
    residuals = measured - A @ X
    return TriadSolution(
        bias=X[0].copy(),
        K=X[1:].T.copy(),
        bias_sigma=sigma[0].copy(),
        K_sigma=sigma[1:].T.copy(),
        residuals=residuals,
        residual_rms=float(np.sqrt(np.mean(residuals**2))),
        condition=design_condition(reference),
        variance_factor=variance_factor,
    )


def parameter_names(triad: str) -> list[str]:
    """The 12 names of one triad: ``{triad}.b.{x|y|z}``, then ``{triad}.K.{row}{col}``."""
    names = [f"{triad}.b.{axis}" for axis in AXIS_NAMES]
    names += [f"{triad}.K.{row}{col}" for row in AXIS_NAMES for col in AXIS_NAMES]
    return names


def flatten(triad: str, solution: TriadSolution) -> dict[str, tuple[float, float]]:
    """``{name: (estimate, sigma)}`` for the 12 parameters of one triad."""
    estimates = np.concatenate([solution.bias, solution.K.ravel()])
    sigmas = np.concatenate([solution.bias_sigma, solution.K_sigma.ravel()])
    names = parameter_names(triad)
    return {name: (float(e), float(s)) for name, e, s in zip(names, estimates, sigmas, strict=True)}
