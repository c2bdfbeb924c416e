"""The simulator's physics and IMU truth model, against closed forms written here."""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from turncal.drivers.sim.imu_model import (
    EARTH_RATE_RAD_S,
    ImuSimulator,
    ImuTruth,
    SimGeometry,
    Site,
    _mean_rate,
    parameter_truth,
    true_inputs,
)

SITE = Site(latitude_deg=44.82, gravity_m_s2=9.80605)
GEOMETRY = SimGeometry()
LAT = math.radians(SITE.latitude_deg)
OMEGA = EARTH_RATE_RAD_S
G = SITE.gravity_m_s2


def Rx(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def Ry(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def Rz(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def polynomial(
    angle0_deg: tuple[float, float, float],
    rate_deg_s: tuple[float, float, float] = (0.0, 0.0, 0.0),
    accel_deg_s2: tuple[float, float, float] = (0.0, 0.0, 0.0),
) -> Callable[[np.ndarray], np.ndarray]:
    """Gimbal angles (deg) a0 + w t + a t^2 / 2 at times t."""

    def gimbal(t: np.ndarray) -> np.ndarray:
        tt = np.asarray(t)[:, None]
        angles: np.ndarray = (
            np.asarray(angle0_deg)
            + np.asarray(rate_deg_s) * tt
            + 0.5 * np.asarray(accel_deg_s2) * tt**2
        )
        return angles

    return gimbal


def ideal_truth(gyro_bias_walk: float = 0.0) -> ImuTruth:
    """A noise-free, bias-free unit with K = I and a stable temperature."""
    return ImuTruth(
        serial="IDEAL",
        accel_bias=np.zeros(3),
        accel_K=np.eye(3),
        gyro_bias=np.zeros(3),
        gyro_K=np.eye(3),
        accel_noise_density=0.0,
        gyro_noise_density=0.0,
        accel_bias_walk=0.0,
        gyro_bias_walk=gyro_bias_walk,
        temperature_drift_c=0.0,
    )


def test_euler_convention_is_rz_ry_rx() -> None:
    rng = np.random.default_rng(11)
    for o, m, i in rng.uniform(-180.0, 180.0, (5, 3)):
        expected = Rz(math.radians(o)) @ Ry(math.radians(m)) @ Rx(math.radians(i))
        scipy_matrix = Rotation.from_euler("ZYX", [o, m, i], degrees=True).as_matrix()
        np.testing.assert_allclose(scipy_matrix, expected, atol=1e-14)
        np.testing.assert_allclose(GEOMETRY.C_nb([o, m, i]), expected, atol=1e-14)


@pytest.mark.parametrize("axes", ["zyx", "xyz", "zxz", "yzy"])
def test_attitudes_and_rates_agree_with_scipy_rotation(axes: str) -> None:
    """Arrays of attitudes for any axis order, and the rotation vector between two of them."""
    rng = np.random.default_rng(5)
    geometry = SimGeometry(axes=axes)
    first = rng.uniform(-180.0, 180.0, (50, 3))
    second = first + rng.normal(0.0, 40.0, (50, 3))  # relative turns up to well past 90 deg
    second[:5] = first[:5]  # and none at all
    np.testing.assert_allclose(
        geometry.C_nb(first),
        Rotation.from_euler(axes.upper(), first, degrees=True).as_matrix(),
        atol=1e-14,
    )
    dt = rng.uniform(0.1, 2.0, 50)
    start = Rotation.from_euler(axes.upper(), first, degrees=True)
    end = Rotation.from_euler(axes.upper(), second, degrees=True)
    expected = (start.inv() * end).as_rotvec() / dt[:, None]
    rate = _mean_rate(geometry.C_nb(first), geometry.C_nb(second), dt)
    np.testing.assert_allclose(rate, expected, atol=1e-12)


def test_at_rest_at_zero_the_inputs_are_earth_rate_and_gravity() -> None:
    x = true_inputs(SITE, GEOMETRY, polynomial((0.0, 0.0, 0.0)), np.array([0.0, 5.0]))
    np.testing.assert_allclose(
        x.angular_rate, [[0.0, OMEGA * math.cos(LAT), OMEGA * math.sin(LAT)]] * 2, atol=1e-15
    )
    np.testing.assert_allclose(x.specific_force, [[0.0, 0.0, G]] * 2, atol=1e-12)


def test_middle_at_90_deg_is_the_papers_second_position() -> None:
    x = true_inputs(SITE, GEOMETRY, polynomial((0.0, 90.0, 0.0)), np.array([1.0]))
    np.testing.assert_allclose(x.specific_force, [[-G, 0.0, 0.0]], atol=1e-12)
    np.testing.assert_allclose(
        x.angular_rate, [[-OMEGA * math.sin(LAT), OMEGA * math.cos(LAT), 0.0]], atol=1e-15
    )


def test_mounting_rotates_the_inputs_into_imu_axes() -> None:
    # IMU x along body y (North), IMU y along body -x (West).
    x = true_inputs(
        SITE, GEOMETRY, polynomial((0.0, 0.0, 0.0)), np.array([0.0]), mounting=Rz(math.pi / 2)
    )
    np.testing.assert_allclose(
        x.angular_rate, [[OMEGA * math.cos(LAT), 0.0, OMEGA * math.sin(LAT)]], atol=1e-15
    )
    np.testing.assert_allclose(x.specific_force, [[0.0, 0.0, G]], atol=1e-12)


def test_differenced_body_rate_matches_the_closed_form_for_constant_gimbal_rates() -> None:
    angle0, rates = (5.0, 30.0, -40.0), (10.0, -20.0, 35.0)
    t = np.array([0.0, 0.3, 1.7, 12.5])
    measured = true_inputs(SITE, GEOMETRY, polynomial(angle0, rates), t).angular_rate
    w_o, w_m, w_i = np.radians(rates)
    e_x, e_y, e_z = np.eye(3)
    earth_n = OMEGA * np.array([0.0, math.cos(LAT), math.sin(LAT)])
    for k, tk in enumerate(t):
        o, m, i = (math.radians(a0 + w * tk) for a0, w in zip(angle0, rates, strict=True))
        closed = w_i * e_x + Rx(i).T @ (w_m * e_y) + (Ry(m) @ Rx(i)).T @ (w_o * e_z)
        earth_b = (Rz(o) @ Ry(m) @ Rx(i)).T @ earth_n
        np.testing.assert_allclose(measured[k], closed + earth_b, atol=1e-9)


def test_lever_arm_adds_centripetal_and_tangential_terms() -> None:
    r = 0.02
    lever = np.array([r, 0.0, 0.0])
    # Constant outer rate: f = [-w^2 r, 0, g].
    w = math.radians(200.0)
    x = true_inputs(
        SITE,
        GEOMETRY,
        polynomial((0.0, 0.0, 0.0), (200.0, 0.0, 0.0)),
        np.array([0.4, 2.0]),
        lever_arm_m=lever,
    )
    np.testing.assert_allclose(x.specific_force, [[-w * w * r, 0.0, G]] * 2, atol=1e-7)
    # Constant outer acceleration alpha: at time t, w = alpha t, f = [-w^2 r, alpha r, g].
    alpha = math.radians(50.0)
    t = 3.0
    x = true_inputs(
        SITE,
        GEOMETRY,
        polynomial((0.0, 0.0, 0.0), accel_deg_s2=(50.0, 0.0, 0.0)),
        np.array([t]),
        lever_arm_m=lever,
    )
    np.testing.assert_allclose(
        x.specific_force, [[-((alpha * t) ** 2) * r, alpha * r, G]], atol=1e-7
    )


def test_output_reflects_the_truth_one_group_delay_earlier() -> None:
    truth = ideal_truth()
    unit = ImuSimulator(truth, SITE, GEOMETRY, np.random.default_rng(0))
    t = np.array([1.0, 2.0, 3.0])
    out = unit.outputs(t, polynomial((0.0, 0.0, 0.0), accel_deg_s2=(10.0, 0.0, 0.0)), 100.0)
    expected_z = OMEGA * math.sin(LAT) + math.radians(10.0) * (t - truth.group_delay_s)
    np.testing.assert_allclose(out.angular_rate[:, 2], expected_z, atol=1e-10)
    np.testing.assert_allclose(out.temperature_c, truth.temperature_c)


def test_static_noise_matches_the_density() -> None:
    truth = dataclasses.replace(
        ImuTruth.random(5, "N1"), accel_bias_walk=0.0, gyro_bias_walk=0.0, temperature_drift_c=0.0
    )
    rate_hz, n = 100.0, 100_000
    unit = ImuSimulator(truth, SITE, GEOMETRY, np.random.default_rng(1))
    out = unit.outputs(np.arange(n) / rate_hz, polynomial((0.0, 0.0, 0.0)), rate_hz)
    x = true_inputs(SITE, GEOMETRY, polynomial((0.0, 0.0, 0.0)), np.array([0.0]))
    for y, x_true, K, b, density in (
        (
            out.specific_force,
            x.specific_force[0],
            truth.accel_K,
            truth.accel_bias,
            truth.accel_noise_density,
        ),
        (
            out.angular_rate,
            x.angular_rate[0],
            truth.gyro_K,
            truth.gyro_bias,
            truth.gyro_noise_density,
        ),
    ):
        sigma = density * math.sqrt(rate_hz)
        # 5 sigma of the sample std (relative 1/sqrt(2(n-1))) and of the sample mean.
        np.testing.assert_allclose(
            y.std(axis=0, ddof=1), sigma, rtol=5.0 / math.sqrt(2.0 * (n - 1))
        )
        np.testing.assert_allclose(
            y.mean(axis=0), K @ x_true + b, rtol=0, atol=5.0 * sigma / math.sqrt(n)
        )


def test_bias_walk_is_continuous_across_calls() -> None:
    q, dt = 1.0e-3, 0.01
    unit = ImuSimulator(ideal_truth(gyro_bias_walk=q), SITE, GEOMETRY, np.random.default_rng(2))
    gimbal = polynomial((0.0, 0.0, 0.0))
    first = unit.outputs(np.arange(0, 1000) * dt, gimbal, 1.0 / dt).angular_rate
    second = unit.outputs(np.arange(1000, 2000) * dt, gimbal, 1.0 / dt).angular_rate
    steps = np.diff(np.vstack([first, second]), axis=0)  # pure walk increments
    np.testing.assert_allclose(
        steps.std(axis=0), q * math.sqrt(dt), rtol=5.0 / math.sqrt(2.0 * steps.shape[0])
    )
    assert np.all(np.abs(second[0] - first[-1]) < 5.0 * q * math.sqrt(dt))
    with pytest.raises(ValueError, match="increase"):
        unit.outputs(np.array([5.0]), gimbal, 1.0 / dt)


def test_random_unit_is_deterministic_and_plausible() -> None:
    a, b = ImuTruth.random(42, "0388A1F2"), ImuTruth.random(42, "0388A1F2")
    assert parameter_truth(a) == parameter_truth(b)
    assert a.clock_offset_s == b.clock_offset_s and a.clock_drift_ppm == b.clock_drift_ppm
    assert parameter_truth(ImuTruth.random(43, "X")) != parameter_truth(a)
    mg = 1e-3 * 9.80665
    assert np.all(np.abs(a.accel_bias) < 5 * 10 * mg)
    assert np.all(np.abs(a.gyro_bias) < 5 * math.radians(0.2))
    for K in (a.accel_K, a.gyro_K):
        assert np.all(np.abs(np.diag(K) - 1.0) < 5 * 3000e-6)
        assert np.all(np.abs(K - np.diag(np.diag(K))) < 5 * 2e-3)
    assert -0.5 <= a.clock_offset_s <= 0.5
    assert a.accel_noise_density == pytest.approx(100e-6 * 9.80665)
    assert a.gyro_noise_density == pytest.approx(math.radians(0.005))


def test_parameter_truth_names_and_values() -> None:
    truth = ImuTruth.random(3, "P")
    params = parameter_truth(truth)
    names = [f"b.{axis}" for axis in "xyz"] + [f"K.{r}{c}" for r in "xyz" for c in "xyz"]
    expected = [f"{triad}.{name}" for triad in ("accel", "gyro") for name in names]
    assert list(params) == expected
    assert params["accel.K.xy"] == truth.accel_K[0, 1]
    assert params["gyro.K.zx"] == truth.gyro_K[2, 0]
    assert params["gyro.b.z"] == truth.gyro_bias[2]


def test_sample_clock_model_round_trips() -> None:
    truth = ImuTruth.random(9, "C")
    t = np.array([0.0, 10.0, 1000.0])
    clock = truth.sample_clock_s(t)
    np.testing.assert_allclose(clock, t * (1 + truth.clock_drift_ppm * 1e-6) + truth.clock_offset_s)
    np.testing.assert_allclose(truth.true_time_s(clock), t, atol=1e-12)
