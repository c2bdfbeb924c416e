"""A parameter over temperature: the polynomial through its set-point calibrations."""

from __future__ import annotations

import numpy as np
import pytest
from numpy.polynomial import Polynomial
from numpy.polynomial.polynomial import polyval

from turncal.drivers.sim.thermal_truth import ThermalTruth
from turncal.service.calibration.thermal_model import ThermalModelError, fit_thermal

SET_POINTS = np.array([-40.0, -20.0, 0.0, 25.0, 50.0, 85.0])
BETWEEN = np.array([-30.0, 10.0, 37.0, 70.0])
MG, PPM = 1e-3 * 9.80665, 1e-6
SIGMAS = {"accel_bias": 0.01 * MG, "accel_K": 7.0 * PPM, "gyro_bias": np.radians(3.0 / 3600)}


def test_a_cubic_without_noise_is_found_exactly() -> None:
    coefficients = [1e-3, 2e-5, -3e-7, 4e-9]  # about 25 degC
    values = polyval(SET_POINTS - 25.0, coefficients)
    fit = fit_thermal(SET_POINTS, values, np.full(6, 1e-12))
    assert fit.order == 3 and fit.valid_c == (-40.0, 85.0)
    predicted, sigma = fit.value(BETWEEN)
    np.testing.assert_allclose(predicted, polyval(BETWEEN - 25.0, coefficients), rtol=1e-9)
    assert np.all(sigma < 1e-11)
    shifted = polyval(fit.reference_c - 25.0, coefficients)
    assert fit.coefficients[0] == pytest.approx(shifted, rel=1e-9)


def normalised_errors(
    name: str, seed: int, units: int, set_points: np.ndarray = SET_POINTS
) -> tuple[np.ndarray, np.ndarray, float]:
    """Per unit of a simulated lot, one parameter's model against its truth, normalised:
    (the value at BETWEEN and the set points (units, n), the coefficients c0..c3 (units,
    4)), from estimates at the set points with SIGMAS[name]; and the mean weight of the
    third order."""
    rng = np.random.default_rng(seed)
    sigma = SIGMAS[name]
    at = np.concatenate([BETWEEN, set_points])
    values, coefficients, cubic = [], [], []
    for _ in range(units):
        model = ThermalTruth.random(rng, reference_c=25.0)
        truth = Polynomial(np.concatenate([[0.0], getattr(model, name).reshape(3, -1)[:, 0]]))
        measured = truth(set_points - 25.0) + sigma * rng.standard_normal(len(set_points))
        fit = fit_thermal(set_points, measured, np.full(len(set_points), sigma))
        value, value_sigma = fit.value(at)
        values.append((value - truth(at - 25.0)) / value_sigma)
        about_reference = truth(Polynomial([fit.reference_c - 25.0, 1.0])).coef
        fitted = np.zeros(4)
        fitted[: fit.order + 1] = fit.coefficients
        spread = np.zeros(4)
        spread[: fit.order + 1] = np.sqrt(np.diag(fit.covariance))
        coefficients.append(np.where(spread > 0, (fitted - about_reference) / spread, 0.0))
        cubic.append(fit.weights[3] if len(fit.weights) > 3 else 0.0)
    return np.array(values), np.array(coefficients), float(np.mean(cubic))


@pytest.mark.parametrize("name", ["accel_bias", "accel_K", "gyro_bias"])
def test_the_model_its_coefficients_and_their_sigmas_are_honest(name: str) -> None:
    """300 simulated units (third-order truths, ``ThermalTruth.random``), six set points,
    each estimate with a typical calibration sigma: the normalised errors of the model
    between and at the set points, and of each coefficient against the truth's about
    the model's reference, have spread 0.7..1.3 and none beyond 5."""
    values, coefficients, cubic = normalised_errors(name, seed=3, units=300)
    print(
        f"{name}: values std {values.std():.2f}, worst {np.abs(values).max():.2f}; "
        f"coefficients std {np.round(coefficients.std(axis=0), 2)}, "
        f"worst {np.abs(coefficients).max():.2f}; mean cubic weight {cubic:.2f}"
    )
    for errors in (values, coefficients):
        assert 0.7 < errors.std() < 1.3, errors.std(axis=0)
        assert np.all(errors.std(axis=0) < 1.4), errors.std(axis=0)
        assert np.abs(errors).max() < 5.0


def test_a_line_weighs_most_and_a_constant_nothing() -> None:
    rng = np.random.default_rng(5)
    weights = []
    for _ in range(200):
        values = 3.0 + 0.1 * SET_POINTS + rng.standard_normal(len(SET_POINTS))
        weights.append(fit_thermal(SET_POINTS, values, np.ones(len(SET_POINTS))).weights)
    mean = np.mean(weights, axis=0)
    assert mean[0] < 1e-6 and mean[1] == mean.max() and abs(sum(mean) - 1.0) < 1e-12, mean


def test_residuals_beyond_the_sigmas_widen_the_model() -> None:
    rng = np.random.default_rng(6)
    scatter = 0.01 * rng.standard_normal(len(SET_POINTS))
    stated = fit_thermal(SET_POINTS, 1.0 + scatter, np.full(len(SET_POINTS), 0.01))
    understated = fit_thermal(SET_POINTS, 1.0 + 10 * scatter, np.full(len(SET_POINTS), 0.01))
    assert understated.value(0.0)[1][0] > 3.0 * stated.value(0.0)[1][0]


@pytest.mark.parametrize(
    ("temperatures", "estimates", "sigmas", "message"),
    [
        ([25.0], [1.0], [0.1], "two or more temperatures at least 1 degC apart, got 1"),
        ([25.0, 25.5], [1.0, 1.1], [0.1, 0.1], "got 2 between 25.00 and 25.50 degC"),
        ([0.0, 50.0], [1.0], [0.1, 0.1], "one entry each"),
        ([0.0, 50.0], [1.0, 2.0], [0.1, 0.0], "every sigma must be positive"),
        ([0.0, float("nan")], [1.0, 2.0], [0.1, 0.1], "must be finite"),
    ],
)
def test_too_little_or_bad_data_is_refused_with_the_reason(
    temperatures: list[float], estimates: list[float], sigmas: list[float], message: str
) -> None:
    with pytest.raises(ThermalModelError, match=message):
        fit_thermal(temperatures, estimates, sigmas)
