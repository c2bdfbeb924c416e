"""The paper's least-squares calibration of one sensor triad: pure numpy.

Model per triad: ``y = K x + b`` with ``K = I + M`` (row = output axis,
column = input axis). For n windows the rows ``[1, x_i^T]`` form the design
matrix A and ``Y = A X`` is solved for the 4x3 ``X = [b^T; K^T]`` by
weighted least squares (QR via ``numpy.linalg.lstsq``, never ``(A^T A)^-1``).

Optionally (``time_s`` given) the bias may drift linearly: the rows become
``[1, t_i - t_mean, x_i^T]`` and b is the bias at the mean window time. A
slow drift during a plan whose steps move one way (angles 0..355, rates
0..200) otherwise leaks into K where no residual shows it.
Units are whatever the caller passes (SI in turncal).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.linalg import solve_triangular

from turncal.service.calibration.gls import fit_axes
from turncal.service.calibration.noise_model import BiasInstability

FloatArray = NDArray[np.float64]

SOLVER_VERSION = "1.1.0"
AXIS_NAMES = ("x", "y", "z")


class SolverError(ValueError):
    """The windows cannot determine the parameters (too few, rank < 4, bad values)."""


@dataclass(frozen=True)
class TriadSolution:
    """Estimated bias, K and (optionally) bias drift of one triad with 1-sigmas.

    ``variance_factor`` is chi^2 / dof of the weighted residuals per output
    axis; sigmas are scaled by ``sqrt(max(1, variance_factor))`` so that they
    stay honest when the scatter exceeds the measured window noise.
    ``bias_drift`` is per second, None when the drift was not modelled.
    ``extra`` is, per output axis, the Gauss-Markov terms of the wander the
    residuals asked for beyond the stated noise (``gls.py``; empty: none).
    ``samples_rejected`` are the rows whose samples the samples mode set aside
    (``samples_solver.py``): a gyro window's mean is kept, an accelerometer rate
    window is left out. ``lever_arm_error`` is the error of the
    slot's configured lever arm (m, body frame) that the samples mode estimated from
    the accelerometer's rate windows, None when it was not.
    """

    bias: FloatArray
    K: FloatArray
    bias_sigma: FloatArray
    K_sigma: FloatArray
    residuals: FloatArray
    residual_rms: float
    variance_factor: FloatArray
    bias_drift: FloatArray | None = None
    bias_drift_sigma: FloatArray | None = None
    extra: tuple[tuple[BiasInstability, ...], ...] = ()
    samples_rejected: tuple[int, ...] = ()
    lever_arm_error: FloatArray | None = None
    lever_arm_error_sigma: FloatArray | None = None

    def apply(self, measured: FloatArray) -> FloatArray:
        """Calibrated input ``x_hat = K^-1 (y - b)`` for outputs of shape (..., 3)."""
        return apply_calibration(self.K, self.bias, measured)


def apply_calibration(K: FloatArray, bias: FloatArray, measured: FloatArray) -> FloatArray:
    """``x_hat = K^-1 (y - b)`` for outputs ``y`` of shape (..., 3)."""
    corrected = np.asarray(measured, dtype=float) - bias
    solved = np.linalg.solve(K, corrected.reshape(-1, 3).T).T
    result: FloatArray = np.asarray(solved, dtype=float).reshape(corrected.shape)
    return result


def design_matrix(reference: FloatArray, time_s: FloatArray | None = None) -> FloatArray:
    """Rows ``[1, x_i^T]``, or ``[1, t_i - t_mean, x_i^T]`` with times, shape (n, 4 or 5)."""
    reference = np.asarray(reference, dtype=float)
    columns = [np.ones(len(reference))]
    if time_s is not None:
        time = np.asarray(time_s, dtype=float)
        columns.append(time - time.mean())
    return np.column_stack([*columns, reference])


def design_condition(reference: FloatArray) -> float:
    """Condition number of the paper's design matrix ``[1, x]`` in the caller's units."""
    return float(np.linalg.cond(design_matrix(reference)))


def parameter_covariance(design: FloatArray, weights: FloatArray) -> FloatArray:
    """``(A^T W A)^-1`` for one output axis, from the QR factor of ``sqrt(W) A``."""
    scaled = design * np.sqrt(weights)[:, None]
    R = np.linalg.qr(scaled, mode="r")
    R_inverse = solve_triangular(R, np.eye(design.shape[1]))
    covariance: FloatArray = R_inverse @ R_inverse.T
    return covariance


def _validated(
    reference: FloatArray, measured: FloatArray, standard_error: FloatArray | None
) -> tuple[FloatArray, FloatArray, FloatArray]:
    reference = np.asarray(reference, dtype=float)
    measured = np.asarray(measured, dtype=float)
    n = len(reference)
    if reference.shape != (n, 3) or measured.shape != (n, 3):
        raise SolverError(f"reference and measured must be (n, 3), got {reference.shape}")
    if n < 5:
        raise SolverError(f"need at least 5 windows for 4 parameters per axis, got {n}")
    if not (np.all(np.isfinite(reference)) and np.all(np.isfinite(measured))):
        raise SolverError("windows contain non-finite values")
    if standard_error is None:
        return reference, measured, np.ones((n, 3))
    errors = np.asarray(standard_error, dtype=float)
    if errors.shape != (n, 3) or np.any(errors <= 0) or not np.all(np.isfinite(errors)):
        raise SolverError("standard errors must be positive and finite, shape (n, 3)")
    return reference, measured, errors


def _rank(design: FloatArray) -> int:
    """Rank with every column scaled to unit maximum (units must not decide it)."""
    return int(np.linalg.matrix_rank(design / np.abs(design).max(axis=0).clip(min=1e-300)))


def solve_triad(
    reference: FloatArray,
    measured: FloatArray,
    standard_error: FloatArray | None = None,
    time_s: FloatArray | None = None,
    stated: FloatArray | None = None,
    span_s: tuple[FloatArray, FloatArray] | None = None,
) -> TriadSolution:
    """Solve ``measured = K reference + b (+ drift (t - t_mean))`` for one triad.

    ``reference`` and ``measured`` are (n, 3) window means; ``standard_error``
    is the (n, 3) 1-sigma of each measured mean (None: equal weights, sigma
    from the residuals alone); ``time_s`` the (n,) window times to model a
    linear bias drift (None: constant bias, the paper's model). With standard
    errors, ``stated`` is the (n, n) covariance of the means from the stated
    bias instability (each axis alike) and ``span_s`` the windows' start and
    end times, for the extra term the residuals ask for (``gls.py``).
    """
    reference, measured, errors = _validated(reference, measured, standard_error)
    n = len(reference)
    paper_rank = _rank(design_matrix(reference))
    if paper_rank < 4:
        raise SolverError(
            f"design matrix has rank {paper_rank} < 4: the plan cannot separate K and b"
        )
    A = design_matrix(reference, time_s)
    width = A.shape[1]
    if _rank(A) < width:
        raise SolverError("bias drift cannot be separated from K: window times are degenerate")
    if n <= width:
        raise SolverError(f"need more than {width} windows, got {n}")
    X = np.empty((width, 3))
    sigma = np.empty((width, 3))
    variance_factor = np.empty(3)
    extra: list[tuple[BiasInstability, ...]] = []
    fits = None if standard_error is None else fit_axes(A, measured, errors**2, stated, span_s)
    for axis in range(3):
        if fits is None:  # equal weights, the scatter alone sets the sigmas
            X[:, axis] = np.linalg.lstsq(A, measured[:, axis], rcond=None)[0]
            residual = measured[:, axis] - A @ X[:, axis]
            variance_factor[axis] = float(residual @ residual) / (n - width)
            covariance = parameter_covariance(A, np.ones(n)) * variance_factor[axis]
        else:
            fit = fits[axis]
            X[:, axis], covariance = fit.estimate, fit.covariance
            variance_factor[axis] = fit.variance_factor
            extra.append(fit.extra)
        sigma[:, axis] = np.sqrt(np.diag(covariance))
    residuals = measured - A @ X
    drift = time_s is not None
    return TriadSolution(
        bias=X[0].copy(),
        K=X[width - 3 :].T.copy(),
        bias_sigma=sigma[0].copy(),
        K_sigma=sigma[width - 3 :].T.copy(),
        residuals=residuals,
        residual_rms=float(np.sqrt(np.mean(residuals**2))),
        variance_factor=variance_factor,
        bias_drift=X[1].copy() if drift else None,
        bias_drift_sigma=sigma[1].copy() if drift else None,
        extra=tuple(extra),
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


def flatten_drift(triad: str, solution: TriadSolution) -> dict[str, tuple[float, float]]:
    """``{"{triad}.drift.{axis}": (estimate, sigma)}`` per second; empty when not modelled."""
    if solution.bias_drift is None or solution.bias_drift_sigma is None:
        return {}
    return {
        f"{triad}.drift.{axis}": (float(e), float(s))
        for axis, e, s in zip(
            AXIS_NAMES, solution.bias_drift, solution.bias_drift_sigma, strict=True
        )
    }
