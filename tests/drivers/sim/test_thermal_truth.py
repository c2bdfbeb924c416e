"""A simulated unit's parameters over temperature: polynomials, hysteresis, and the outputs."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest
from numpy.polynomial.polynomial import polyval

from tests.drivers.sim.test_imu_model import ideal_truth, polynomial
from turncal.drivers.sim.imu_model import (
    ImuSimulator,
    ImuTruth,
    SimGeometry,
    Site,
    parameter_truth,
    true_inputs,
)
from turncal.drivers.sim.thermal_truth import HysteresisPlay, ThermalTruth, thermal_coefficients
from turncal.drivers.sim.truth import UnitTruth

SITE = Site(latitude_deg=44.82, gravity_m_s2=9.80605)
GEOMETRY = SimGeometry()


def test_each_parameter_is_its_polynomial_about_the_reference() -> None:
    model = ThermalTruth.random(np.random.default_rng(3), reference_c=25.0)
    temperatures = np.array([-40.0, 0.0, 25.0, 60.0, 85.0])
    accel, gyro = model.bias_change(temperatures)
    accel_K, _ = model.K_change(temperatures)
    for axis in range(3):
        coefficients = np.concatenate([[0.0], model.accel_bias[:, axis]])
        np.testing.assert_allclose(accel[:, axis], polyval(temperatures - 25.0, coefficients))
        coefficients = np.concatenate([[0.0], model.gyro_bias[:, axis]])
        np.testing.assert_allclose(gyro[:, axis], polyval(temperatures - 25.0, coefficients))
    coefficients = np.concatenate([[0.0], model.accel_K[:, 1, 2]])
    np.testing.assert_allclose(accel_K[:, 1, 2], polyval(temperatures - 25.0, coefficients))
    assert np.all(accel[2] == 0.0) and np.all(accel_K[2] == 0.0)


def test_a_random_unit_moves_by_a_plausible_amount_over_the_industrial_range() -> None:
    mg = 1e-3 * 9.80665
    swings = []
    for seed in range(50):
        model = ThermalTruth.random(np.random.default_rng(seed))
        accel, gyro = model.bias_change(np.array([85.0]))
        _, gyro_K = model.K_change(np.array([85.0]))
        swings.append(
            [np.abs(accel).max() / mg, np.degrees(np.abs(gyro).max()), np.abs(gyro_K).max() * 1e6]
        )
    median = np.median(swings, axis=0)
    assert 1.0 < median[0] < 10.0  # mg
    assert 0.1 < median[1] < 1.0  # deg/s
    assert 300.0 < median[2] < 3000.0  # ppm


def test_the_play_lags_rising_and_falling_temperatures_by_its_half_width() -> None:
    play = HysteresisPlay(2.0)
    rising = np.linspace(20.0, 60.0, 401)
    up = play.effective(rising[:200])  # and across two blocks
    up = np.concatenate([up, play.effective(rising[200:])])
    down = play.effective(rising[::-1])
    np.testing.assert_allclose(up[50:], rising[50:] - 2.0)
    np.testing.assert_allclose(down[50:], rising[::-1][50:] + 2.0)
    # at the turn the effective temperature holds until the input has crossed the band
    assert np.all(down[:40] == up[-1])
    np.testing.assert_array_equal(HysteresisPlay(0.0).effective(rising), rising)


def test_bad_coefficients_are_refused_with_the_field_named() -> None:
    good = ThermalTruth.random(np.random.default_rng(0))
    with pytest.raises(ValueError, match="accel_bias: order 4"):
        dataclasses.replace(good, accel_bias=np.zeros((4, 3)))
    with pytest.raises(ValueError, match=r"gyro_K must have shape \(order, 3, 3\)"):
        dataclasses.replace(good, gyro_K=np.zeros((2, 3)))
    with pytest.raises(ValueError, match="hysteresis_c >= 0"):
        dataclasses.replace(good, hysteresis_c=-1.0)


@pytest.mark.parametrize("temperature_c", [-40.0, 25.0, 85.0])
def test_the_outputs_follow_the_parameters_at_the_units_own_temperature(
    temperature_c: float,
) -> None:
    """A noise-free unit, rotating, held at one temperature: its outputs are exactly the
    true inputs through parameter_truth at that temperature."""
    thermal = ThermalTruth.random(np.random.default_rng(7), reference_c=25.0)
    truth = dataclasses.replace(ImuTruth.random(7, "T1"), thermal=thermal)
    truth = dataclasses.replace(
        truth,
        accel_noise_density=0.0,
        gyro_noise_density=0.0,
        accel_bias_walk=0.0,
        gyro_bias_walk=0.0,
    )
    unit = ImuSimulator(
        truth, SITE, GEOMETRY, np.random.default_rng(1), lambda t: np.full(len(t), temperature_c)
    )
    gimbal = polynomial((10.0, 20.0, 30.0), rate_deg_s=(40.0, -25.0, 60.0))
    t = np.linspace(1.0, 3.0, 50)
    out = unit.outputs(t, gimbal, 25.0)
    x = true_inputs(SITE, GEOMETRY, gimbal, t - truth.group_delay_s, truth.mounting)
    params = parameter_truth(truth, temperature_c)
    for triad, measured, inputs in (
        ("accel", out.specific_force, x.specific_force),
        ("gyro", out.angular_rate, x.angular_rate),
    ):
        K = np.array([[params[f"{triad}.K.{r}{c}"] for c in "xyz"] for r in "xyz"])
        bias = np.array([params[f"{triad}.b.{axis}"] for axis in "xyz"])
        np.testing.assert_allclose(measured, inputs @ K.T + bias, rtol=0.0, atol=1e-12)


def test_without_a_thermal_model_the_truth_is_the_reference_values() -> None:
    truth = ideal_truth()
    params = parameter_truth(truth)
    assert params["accel.K.xx"] == 1.0 and params["gyro.b.z"] == 0.0
    warm = parameter_truth(truth, truth.thermal.reference_c + 10.0)
    assert warm["accel.b.x"] == pytest.approx(10.0 * truth.thermal.accel_bias[0, 0])
    assert warm["accel.K.xx"] == 1.0


def test_the_truth_record_carries_the_polynomials_through_json() -> None:
    thermal = ThermalTruth.random(np.random.default_rng(2), reference_c=25.0)
    truth = dataclasses.replace(ImuTruth.random(2, "T2"), thermal=thermal)
    record = UnitTruth(
        truth.serial,
        parameter_truth(truth),
        np.zeros(0),
        np.zeros((0, 3)),
        np.zeros((0, 3)),
        thermal.reference_c,
        thermal_coefficients(thermal),
    )
    back = UnitTruth.from_json(json.loads(json.dumps(record.to_json())))
    for temperature in (-40.0, 25.0, 71.5):
        expected = parameter_truth(truth, temperature)
        for name in ("accel.b.y", "gyro.K.xz", "gyro.K.zz"):
            assert back.at_temperature(name, temperature) == pytest.approx(expected[name], 1e-12)
