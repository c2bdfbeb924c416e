"""A parameter over temperature: a polynomial fitted to its calibrations at set points.

Each calibration at temperature ``T_i`` (degC, the mean of its windows' unit
temperatures) gives an estimate ``y_i`` with its 1-sigma ``s_i``. The model is

    y(T) = sum_k c_k ((T - reference_c) / scale_c)^k       (k = 0 .. order)

fitted by weighted least squares; ``reference_c`` is the middle of the
temperatures and ``scale_c`` half their range, so the columns stay well
conditioned (the coefficients are given in the unscaled variable ``T -
reference_c`` as well). The order (0 to ``MAX_ORDER``, and below the number
of temperatures) is the one of least Akaike criterion

    AIC = chi^2 + 2 m        (m = order + 1 coefficients)

with the sigmas taken as known (honest per the solver's tests), so chi^2 is
the weighted residual sum (the small-sample correction AICc is for a variance
estimated from the residuals; with three set points it would forbid even a
line). An order is kept when it lowers chi^2 by more than 2: a term the data
cannot see costs some variance, a term left out would bias the model. The
coefficients' covariance is the weighted LS one, scaled by ``max(1, chi^2 /
dof)`` when the chosen order leaves residuals larger than the sigmas explain.
Pure numpy.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]

MAX_ORDER = 3


class ThermalModelError(ValueError):
    """The calibrations cannot give a thermal model; the message says why."""


@dataclass(frozen=True)
class ThermalFit:
    """One parameter's polynomial over temperature.

    ``coefficients`` (order + 1,) multiply ``(T - reference_c)^k`` (units of the
    parameter per degC^k), ``covariance`` is theirs; ``valid_c`` the range of the
    temperatures fitted; ``chi2`` and ``dof`` the fit's; ``criterion`` the AIC
    of each order tried (index = order).
    """

    reference_c: float
    coefficients: FloatArray
    covariance: FloatArray
    valid_c: tuple[float, float]
    chi2: float
    dof: int
    criterion: tuple[float, ...]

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
    """The polynomial of least AIC through the estimates at their temperatures (degC)."""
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
    fits, criterion = [], []
    for order in range(min(MAX_ORDER, n - 1) + 1):
        coefficients, covariance, chi2 = _weighted_fit(offset, values, sigmas, order)
        criterion.append(chi2 + 2.0 * (order + 1))
        fits.append((coefficients, covariance, chi2))
    order = int(np.argmin(criterion))
    coefficients, covariance, chi2 = fits[order]
    dof = n - order - 1
    if dof > 0:
        covariance = covariance * max(1.0, chi2 / dof)
    unscale = scale ** -np.arange(order + 1)
    return ThermalFit(
        reference_c=reference,
        coefficients=coefficients * unscale,
        covariance=covariance * np.outer(unscale, unscale),
        valid_c=(low, high),
        chi2=chi2,
        dof=dof,
        criterion=tuple(float(c) for c in criterion),
    )
