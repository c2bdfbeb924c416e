"""Generalised least squares of a triad's output axes, with the noise the data do not state.

The rows of each output axis have the covariance

    C = diag(white) + stated + extra

``white`` is each row's own variance (a window's standard error squared),
``stated`` the covariance of the bias instability the part's datasheet states
(``noise_model.py``), and ``extra`` the Gauss-Markov wander the rows
themselves ask for, one for the triad's three axes (as a datasheet states one
bias instability per triad). For each correlation time tau of a grid (30 s,
doubling, up to the rows' time span: a slower wander looks like the bias and
its drift to the residuals), the variance ``v(tau) >= 0`` that maximises the
restricted likelihood of the three axes together (REML, which does not count
the fitted parameters as information about the noise) is found; the
candidates, and "no wander", are then averaged
with weights proportional to their restricted likelihoods (a uniform prior over
log tau). The average of Gauss-Markov covariances is itself a sum of
Gauss-Markov terms, ``sum_k w_k v_k R(tau_k)``, so ``extra`` is a tuple of
terms. Averaging, rather than keeping the likeliest tau, keeps a wander whose
correlation time the rows cannot pin down in the bias's sigma; pooling the
axes keeps one axis whose wander happened to look like a constant (which its
residuals cannot show) from getting "no wander". A unit noisier than its
datasheet, or a part with none, so gets its wander from its own residuals; what
REML cannot see (a wander slower than the run) only the stated term carries.
The parameter covariance is ``(A^T C^-1 A)^-1``, scaled per axis by
``max(1, chi^2 / dof)`` of its whitened residuals. Pure numpy and scipy.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.linalg import cho_factor, solve_triangular
from scipy.optimize import minimize_scalar

from turncal.service.calibration.noise_model import (
    BiasInstability,
    gauss_markov_covariance,
    instability_covariance,
)

FloatArray = NDArray[np.float64]

SHORTEST_TAU_S = 30.0
"""The shortest correlation time (s) tried for the wander the residuals ask for; the
grid doubles from it up to the rows' time span."""
NEGLIGIBLE_WEIGHT = 1e-6
"""Candidates whose likelihood weight is below this are dropped from the average."""


@dataclass(frozen=True)
class AxisFit:
    """One output axis: parameters, their covariance, the whitened chi^2 / dof, and the
    Gauss-Markov terms of the wander REML found (std in the rows' units, tau in s;
    empty when the rows need none)."""

    estimate: FloatArray
    covariance: FloatArray
    variance_factor: float
    extra: tuple[BiasInstability, ...]


@dataclass(frozen=True)
class Whitened:
    design: FloatArray
    observed: FloatArray
    log_det: float


def whiten(design: FloatArray, observed: FloatArray, covariance: FloatArray) -> Whitened:
    """``L^-1 design`` and ``L^-1 observed`` for ``covariance = L L^T``, and ``log det``."""
    lower, _ = cho_factor(covariance, lower=True)
    lower = np.tril(lower)
    return Whitened(
        solve_triangular(lower, design, lower=True),
        solve_triangular(lower, observed, lower=True),
        2.0 * float(np.sum(np.log(np.diag(lower)))),
    )


def _restricted_deviance(whitened: Whitened) -> float:
    """-2 log restricted likelihood, up to a constant."""
    q, r = np.linalg.qr(whitened.design)
    residual = whitened.observed - q @ (q.T @ whitened.observed)
    log_det_information = 2.0 * float(np.sum(np.log(np.abs(np.diag(r)))))
    return whitened.log_det + log_det_information + float(residual @ residual)


def extra_taus(start_s: FloatArray, end_s: FloatArray) -> list[float]:
    """The correlation times (s) tried: from ``SHORTEST_TAU_S``, doubling, up to the span."""
    span = float(np.max(end_s) - np.min(start_s))
    taus = [SHORTEST_TAU_S]
    while 2.0 * taus[-1] <= span:
        taus.append(2.0 * taus[-1])
    return taus


def _extra_terms(
    design: FloatArray,
    observed: FloatArray,
    bases: list[FloatArray],
    start_s: FloatArray,
    end_s: FloatArray,
) -> tuple[BiasInstability, ...]:
    """The wander added to each axis's ``bases`` (one covariance per column of
    ``observed``): REML's variance per tau over the axes together, averaged by likelihood."""

    def joint_deviance(added: FloatArray | float) -> float:
        return sum(
            _restricted_deviance(whiten(design, observed[:, axis], base + added))
            for axis, base in enumerate(bases)
        )

    deviances = [joint_deviance(0.0)]
    candidates = [BiasInstability(0.0, SHORTEST_TAU_S)]
    scale = float(np.median([np.diag(base) for base in bases]))
    for tau in extra_taus(start_s, end_s):
        shape = gauss_markov_covariance(BiasInstability(1.0, tau), start_s, end_s)

        def deviance(log_variance: float, shape: FloatArray = shape) -> float:
            return joint_deviance(np.exp(log_variance) * shape)

        low, high = np.log(scale) - 12.0, np.log(scale) + 8.0
        found = minimize_scalar(
            deviance, bounds=(low, high), method="bounded", options={"xatol": 0.05}
        )
        deviances.append(float(found.fun))
        candidates.append(BiasInstability(float(np.sqrt(np.exp(found.x))), tau))
    weights = np.exp(-(np.array(deviances) - min(deviances)) / 2.0)
    weights /= weights.sum()
    return tuple(
        BiasInstability(float(np.sqrt(weight) * term.sigma), term.tau_s)
        for weight, term in zip(weights, candidates, strict=True)
        if weight > NEGLIGIBLE_WEIGHT and term.sigma > 0.0
    )


def fit_axes(
    design: FloatArray,
    observed: FloatArray,
    white_variance: FloatArray,
    stated: FloatArray | None = None,
    span_s: tuple[FloatArray, FloatArray] | None = None,
) -> list[AxisFit]:
    """Fit ``observed[:, axis] = design @ x`` for each axis (column) of a triad under
    ``diag(white_variance[:, axis]) + stated`` (``observed`` and ``white_variance`` (n, k)).

    ``span_s`` (the rows' start and end times on one clock, s) lets REML add the
    wander the residuals of the axes ask for; None keeps the stated covariance.
    """
    bases = [
        np.diag(column) if stated is None else np.diag(column) + stated
        for column in white_variance.T
    ]
    extra: tuple[BiasInstability, ...] = ()
    added: FloatArray | float = 0.0
    if span_s is not None:
        extra = _extra_terms(design, observed, bases, *span_s)
        added = instability_covariance(extra, *span_s)
    return [_fit(design, observed[:, axis], base + added, extra) for axis, base in enumerate(bases)]


def _fit(
    design: FloatArray,
    observed: FloatArray,
    covariance: FloatArray,
    extra: tuple[BiasInstability, ...],
) -> AxisFit:
    """Generalised least squares of one axis under ``covariance``."""
    n, width = design.shape
    whitened = whiten(design, observed, covariance)
    estimate = np.asarray(np.linalg.lstsq(whitened.design, whitened.observed, rcond=None)[0], float)
    residual = whitened.observed - whitened.design @ estimate
    chi2_per_dof = float(residual @ residual) / (n - width)
    r = np.linalg.qr(whitened.design, mode="r")
    r_inverse = solve_triangular(r, np.eye(width))
    parameter_covariance: FloatArray = r_inverse @ r_inverse.T * max(1.0, chi2_per_dof)
    return AxisFit(estimate, parameter_covariance, chi2_per_dof, extra)
