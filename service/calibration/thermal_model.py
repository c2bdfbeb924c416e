"""A parameter over temperature: a polynomial fitted to its calibrations at set points.

Each calibration at temperature ``T_i`` (degC, the mean of its windows' unit
temperatures) gives an estimate ``y_i`` with its 1-sigma ``s_i``. The model is

    y(T) = sum_k c_k ((T - reference_c) / scale_c)^k       (k = 0 .. order)

fitted by weighted least squares; ``reference_c`` is the middle of the
temperatures and ``scale_c`` half their range, so the columns stay well
conditioned (the coefficients are given in the unscaled variable ``T -
reference_c`` as well). Every order from 0 to ``MAX_ORDER`` (and below the
number of temperatures) is fitted, each with its Akaike criterion

    AIC = chi^2 + 2 m        (m = order + 1 coefficients)

with the sigmas taken as known (honest per the solver's tests), so chi^2 is
the weighted residual sum (the small-sample correction AICc is for a variance
estimated from the residuals; with three set points it would forbid even a
line). Each order's covariance is its weighted LS one, scaled by ``max(1,
chi^2 / dof)``. The model is their average with Akaike weights ``w ∝ exp(-AIC
/ 2)`` (a missing coefficient counted as 0), and its covariance the mixture's,
``sum w (C_m + (c_m - c)(c_m - c)^T)``: choosing one order would bias the
coefficients it keeps whenever a higher term is there but near the noise, and
its sigmas would not show it (Buckland, Burnham and Augustine 1997). Orders of
weight below ``NEGLIGIBLE_WEIGHT`` are left out. Pure numpy.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]

MAX_ORDER = 3
NEGLIGIBLE_WEIGHT = 1e-4
"""Orders whose Akaike weight is below this are left out of the average."""


class ThermalModelError(ValueError):
    """The calibrations cannot give a thermal model; the message says why."""


@dataclass(frozen=True)
class ThermalFit:
    """One parameter's polynomial over temperature.

    ``coefficients`` (order + 1,) multiply ``(T - reference_c)^k`` (units of the
    parameter per degC^k; ``order`` the highest order in the average),
    ``covariance`` is theirs; ``valid_c`` the range of the temperatures fitted;
    ``chi2`` and ``dof`` those of the likeliest order; ``criterion`` the AIC and
    ``weights`` the Akaike weight of each order tried (index = order).
    """

    reference_c: float
    coefficients: FloatArray
    covariance: FloatArray
    valid_c: tuple[float, float]
    chi2: float
    dof: int
    criterion: tuple[float, ...]
    weights: tuple[float, ...]

    @property
    def order(self) -> int:
        return len(self.coefficients) - 1

    def value(self, temperature_c: FloatArray | float) -> tuple[FloatArray, FloatArray]:
        """(value, 1-sigma) of the parameter at temperatures (degC)."""
        powers = _powers(
            np.atleast_1d(np.asarray(temperature_c, dtype=float)) - self.reference_c, self.order
        )
        value: FloatArray = powers @ self.coefficients
        variance = np.einsum("ni,ij,nj->n", powers, self.covariance, powers)
        sigma: FloatArray = np.sqrt(variance)
        return value, sigma


def _powers(offset: FloatArray, order: int) -> FloatArray:
    result: FloatArray = offset[:, None] ** np.arange(order + 1)[None, :]
    return result


def _weighted_fit(
    offset: FloatArray, estimate: FloatArray, sigma: FloatArray, order: int
) -> tuple[FloatArray, FloatArray, float]:
    """(coefficients, covariance, chi^2) in the scaled variable."""
    design = _powers(offset, order) / sigma[:, None]
    observed = estimate / sigma
    q, r = np.linalg.qr(design)
    coefficients: FloatArray = np.linalg.solve(r, q.T @ observed)
    residual = observed - design @ coefficients
    r_inverse = np.linalg.inv(r)
    covariance: FloatArray = r_inverse @ r_inverse.T
    return coefficients, covariance, float(residual @ residual)


def fit_thermal(
    temperature_c: Sequence[float], estimate: Sequence[float], sigma: Sequence[float]
) -> ThermalFit:
    """The Akaike average of polynomials through the estimates at their temperatures (degC)."""
    temperature = np.asarray(temperature_c, dtype=float)
    values = np.asarray(estimate, dtype=float)
    sigmas = np.asarray(sigma, dtype=float)
    n = len(temperature)
    if not (len(values) == n and len(sigmas) == n):
        raise ThermalModelError("temperatures, estimates and sigmas must have one entry each")
    if not (np.all(np.isfinite(temperature)) and np.all(np.isfinite(values))):
        raise ThermalModelError("temperatures and estimates must be finite")
    if not np.all(sigmas > 0.0) or not np.all(np.isfinite(sigmas)):
        raise ThermalModelError("every sigma must be positive and finite")
    low, high = float(temperature.min()), float(temperature.max())
    if n < 2 or high - low < 1.0:
        raise ThermalModelError(
            f"need calibrations at two or more temperatures at least 1 degC apart, got "
            f"{n} between {low:.2f} and {high:.2f} degC"
        )
    reference, scale = (low + high) / 2.0, (high - low) / 2.0
    offset = (temperature - reference) / scale
    top = min(MAX_ORDER, n - 1)
    coefficients = np.zeros((top + 1, top + 1))
    covariances = np.zeros((top + 1, top + 1, top + 1))
    criterion, chi2s = [], []
    for order in range(top + 1):
        fitted, covariance, chi2 = _weighted_fit(offset, values, sigmas, order)
        if n - order - 1 > 0:
            covariance = covariance * max(1.0, chi2 / (n - order - 1))
        coefficients[order, : order + 1] = fitted
        covariances[order, : order + 1, : order + 1] = covariance
        criterion.append(chi2 + 2.0 * (order + 1))
        chi2s.append(chi2)
    weights = np.exp(-(np.array(criterion) - min(criterion)) / 2.0)
    weights /= weights.sum()
    kept = int(np.flatnonzero(weights >= NEGLIGIBLE_WEIGHT).max())
    weights = np.where(np.arange(top + 1) <= kept, weights, 0.0)
    weights /= weights.sum()
    mean = weights @ coefficients
    spread = coefficients - mean
    covariance = np.einsum("m,mij->ij", weights, covariances) + np.einsum(
        "m,mi,mj->ij", weights, spread, spread
    )
    likeliest = int(np.argmin(criterion))
    unscale = scale ** -np.arange(kept + 1)
    return ThermalFit(
        reference_c=reference,
        coefficients=mean[: kept + 1] * unscale,
        covariance=covariance[: kept + 1, : kept + 1] * np.outer(unscale, unscale),
        valid_c=(low, high),
        chi2=chi2s[likeliest],
        dof=n - likeliest - 1,
        criterion=tuple(float(c) for c in criterion),
        weights=tuple(float(w) for w in weights),
    )
