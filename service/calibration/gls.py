"""Generalised least squares of one output axis, with the noise the data do not state.

The rows of one output axis have the covariance

    C = diag(white) + stated + v R(tau)

``white`` is each row's own variance (a window's standard error squared),
``stated`` the covariance of the bias instability the part's datasheet states
(``noise_model.py``), and ``v R(tau)`` one more Gauss-Markov term that the
rows themselves ask for: its variance ``v >= 0`` and correlation time (from
``EXTRA_TAUS_S``) maximise the restricted likelihood (REML, which does not
count the fitted parameters as information about the noise). A unit noisier
than its datasheet, or a part with none, so gets its wander from its own
residuals; what REML cannot see (a wander so slow that it looks like the bias
or its drift) only the stated term carries. The parameter covariance is
``(A^T C^-1 A)^-1``, scaled by ``max(1, chi^2 / dof)`` of the whitened residuals.
Pure numpy and scipy.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.linalg import cho_factor, solve_triangular
from scipy.optimize import minimize_scalar

from turncal.service.calibration.noise_model import BiasInstability, gauss_markov_covariance

FloatArray = NDArray[np.float64]

EXTRA_TAUS_S = (30.0, 100.0, 300.0, 1000.0, 3000.0)
"""Correlation times (s) tried for the term the residuals ask for."""
NO_EXTRA = BiasInstability(0.0, 1.0)
"""The extra term when the rows ask for none."""


@dataclass(frozen=True)
class AxisFit:
    """One output axis: parameters, their covariance, the whitened chi^2 / dof, and the
    extra Gauss-Markov term REML found (variance in the rows' units squared, tau in s;
    variance 0 when the rows need none)."""

    estimate: FloatArray
    covariance: FloatArray
    variance_factor: float
    extra: BiasInstability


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


def _extra_term(
    design: FloatArray,
    observed: FloatArray,
    base: FloatArray,
    start_s: FloatArray,
    end_s: FloatArray,
) -> BiasInstability:
    """The Gauss-Markov term (variance, tau) added to ``base`` that REML prefers (or none)."""
    best = (_restricted_deviance(whiten(design, observed, base)), NO_EXTRA)
    scale = float(np.median(np.diag(base)))
    for tau in EXTRA_TAUS_S:
        shape = gauss_markov_covariance(BiasInstability(1.0, tau), start_s, end_s)

        def deviance(log_variance: float, shape: FloatArray = shape) -> float:
            covariance = base + np.exp(log_variance) * shape
            return _restricted_deviance(whiten(design, observed, covariance))

        low, high = np.log(scale) - 12.0, np.log(scale) + 8.0
        found = minimize_scalar(
            deviance, bounds=(low, high), method="bounded", options={"xatol": 0.05}
        )
        if float(found.fun) < best[0]:
            best = (float(found.fun), BiasInstability(float(np.sqrt(np.exp(found.x))), tau))
    return best[1]


def fit_axis(
    design: FloatArray,
    observed: FloatArray,
    white_variance: FloatArray,
    stated: FloatArray | None = None,
    span_s: tuple[FloatArray, FloatArray] | None = None,
) -> AxisFit:
    """Fit ``observed = design @ x`` for one axis under ``diag(white_variance) + stated``.

    ``span_s`` (the rows' start and end times on one clock, s) lets REML add the
    Gauss-Markov term the residuals ask for; None keeps the stated covariance.
    """
    n, width = design.shape
    base = np.diag(white_variance) if stated is None else np.diag(white_variance) + stated
    covariance, extra = base, NO_EXTRA
    if span_s is not None:
        extra = _extra_term(design, observed, base, *span_s)
        if extra.sigma > 0.0:
            covariance = base + gauss_markov_covariance(extra, *span_s)
    whitened = whiten(design, observed, covariance)
    estimate = np.asarray(np.linalg.lstsq(whitened.design, whitened.observed, rcond=None)[0], float)
    residual = whitened.observed - whitened.design @ estimate
    chi2_per_dof = float(residual @ residual) / (n - width)
    r = np.linalg.qr(whitened.design, mode="r")
    r_inverse = solve_triangular(r, np.eye(width))
    parameter_covariance: FloatArray = r_inverse @ r_inverse.T * max(1.0, chi2_per_dof)
    return AxisFit(estimate, parameter_covariance, chi2_per_dof, extra)
