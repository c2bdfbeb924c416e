"""Kinematics against hand-computed cases, the paper's worked positions, the design's example."""

import numpy as np
import pytest

from turncal.service.calibration import kinematics as k

GEOMETRY = k.Geometry()
LATITUDE = 44.82
G = 9.806
OMEGA = k.EARTH_RATE_RAD_S
PHI = np.deg2rad(LATITUDE)


def references(angles_deg: list[float]) -> tuple[np.ndarray, np.ndarray]:
    C = k.C_nb(GEOMETRY, np.deg2rad(angles_deg))
    force = k.specific_force_body(C, G)
    rate = k.angular_rate_reference(C, k.earth_rate_local(LATITUDE), np.zeros(3))
    return force, rate


def test_initial_position_is_enu() -> None:
    """Paper: X_b=E, Y_b=N, Z_b=Up gives f = (0, 0, g), w = (0, U cos, U sin)."""
    force, rate = references([0, 0, 0])
    np.testing.assert_allclose(force, [0, 0, G], atol=1e-12)
    np.testing.assert_allclose(rate, [0, OMEGA * np.cos(PHI), OMEGA * np.sin(PHI)], atol=1e-18)


def test_ninety_degrees_about_y() -> None:
    """Paper: X_b=-Up, Y_b=N, Z_b=E gives f = (-g, 0, 0), w = (-U sin, U cos, 0)."""
    C = k.C_nb(GEOMETRY, np.deg2rad([0, 90, 0]))
    np.testing.assert_allclose(C @ [1, 0, 0], [0, 0, -1], atol=1e-15)
    np.testing.assert_allclose(C @ [0, 0, 1], [1, 0, 0], atol=1e-15)
    force, rate = references([0, 90, 0])
    np.testing.assert_allclose(force, [-G, 0, 0], atol=1e-12)
    np.testing.assert_allclose(rate, [-OMEGA * np.sin(PHI), OMEGA * np.cos(PHI), 0], atol=1e-18)


def test_single_axis_rates() -> None:
    w = 0.7
    np.testing.assert_allclose(k.body_rate(GEOMETRY, np.zeros(3), [0, 0, w]), [w, 0, 0])
    np.testing.assert_allclose(k.body_rate(GEOMETRY, np.zeros(3), [w, 0, 0]), [0, 0, w])
    # Outer rate seen from an inner gimbal turned 90 deg about x: Rx(90)^T e_z = e_y.
    turned = np.deg2rad([0, 0, 90])
    np.testing.assert_allclose(k.body_rate(GEOMETRY, turned, [w, 0, 0]), [0, w, 0], atol=1e-15)


def trajectory(t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A smooth trajectory with non-zero gimbal accelerations on every axis."""
    start, rate, accel = (
        np.array([0.3, -0.2, 1.0]),
        np.array([0.5, -1.1, 2.0]),
        np.array([0.4, 0.3, -0.6]),
    )
    t = t[:, None]
    return (
        start + rate * t + 0.5 * accel * t**2,
        rate + accel * t,
        np.broadcast_to(accel, (len(t), 3)),
    )


def test_body_rate_matches_attitude_derivative() -> None:
    """Independent check: skew(C^T dC/dt) from finite differences of C_nb."""
    t, h = np.array([0.0, 0.4, 1.3]), 1e-6
    angles, rates, _ = trajectory(t)
    C = k.C_nb(GEOMETRY, angles)
    dC = (k.C_nb(GEOMETRY, trajectory(t + h)[0]) - k.C_nb(GEOMETRY, trajectory(t - h)[0])) / (2 * h)
    skew = np.swapaxes(C, -1, -2) @ dC
    numeric = np.stack([skew[:, 2, 1], skew[:, 0, 2], skew[:, 1, 0]], axis=-1)
    np.testing.assert_allclose(k.body_rate(GEOMETRY, angles, rates), numeric, atol=1e-8)


def test_angular_acceleration_matches_derivative_of_rate() -> None:
    t, h = np.array([0.0, 0.7, 2.1]), 1e-6
    angles, rates, accels = trajectory(t)
    plus, minus = trajectory(t + h), trajectory(t - h)
    numeric = (
        k.body_rate(GEOMETRY, plus[0], plus[1]) - k.body_rate(GEOMETRY, minus[0], minus[1])
    ) / (2 * h)
    analytic = k.body_angular_acceleration(GEOMETRY, angles, rates, accels)
    np.testing.assert_allclose(analytic, numeric, atol=1e-7)


def test_design_example_mean_body_rate() -> None:
    """200 deg/s step, outer w, middle sqrt(w), inner cbrt(w), 60 s from zero (design section 2)."""
    w = 200.0
    gimbal_rate = np.deg2rad([w, np.sqrt(w), np.cbrt(w)])
    t = np.arange(0, 60, 0.001)
    mean = k.body_rate(
        GEOMETRY, np.outer(t, gimbal_rate), np.broadcast_to(gimbal_rate, (len(t), 3))
    ).mean(0)
    np.testing.assert_allclose(np.rad2deg(mean), [-16.0, -13.3, 11.9], atol=0.1)


def test_lever_arm_centripetal() -> None:
    """Inner axis at w about x, IMU 2 cm along y: w x (w x r) = (0, -w^2 r, 0)."""
    w, r = np.deg2rad(200.0), 0.02
    C = k.C_nb(GEOMETRY, np.zeros(3))
    force = k.specific_force_body(C, G, np.array([w, 0, 0]), np.zeros(3), [0, r, 0])
    np.testing.assert_allclose(force, [0, -w * w * r, G], atol=1e-12)
    assert abs(w * w * r) / 9.80665 == pytest.approx(
        0.025, abs=0.001
    )  # docs/design.md section 2: 25 mg


def test_lever_arm_sensitivity_is_the_lever_arm_terms_per_metre() -> None:
    """``lever_arm_sensitivity(w, dw/dt) r`` is what the lever arm adds to the specific force."""
    random = np.random.default_rng(5)
    rate, accel, lever = random.normal(0.0, 2.0, (3, 20, 3))
    C = k.C_nb(GEOMETRY, random.uniform(-np.pi, np.pi, (20, 3)))
    added = k.specific_force_body(C, G, rate, accel, lever) - k.specific_force_body(C, G)
    per_metre = k.lever_arm_sensitivity(rate, accel)
    np.testing.assert_allclose(np.einsum("nij,nj->ni", per_metre, lever), added, atol=1e-12)


def test_normal_gravity() -> None:
    """Published WGS-84 normal gravity: 9.7803253359 at the equator, 9.8321849378 at the poles."""
    assert k.normal_gravity(0.0) == pytest.approx(9.7803253359, abs=1e-9)
    assert k.normal_gravity(90.0) == pytest.approx(9.8321849378, abs=1e-9)
    free_air = k.normal_gravity(45.0, 100.0) - k.normal_gravity(45.0)
    assert free_air == pytest.approx(-3.086e-4, abs=2e-6)


def test_mounting_rotates_into_imu_axes() -> None:
    mounting = k.mounting_matrix([90, 0, 0])
    np.testing.assert_allclose(
        k.to_imu_axes(np.array([1.0, 0, 0]), mounting), [0, -1, 0], atol=1e-15
    )


def test_geometry_signs_and_zero_offsets() -> None:
    geometry = k.Geometry(signs=(1, -1, 1), zero_offset_deg=(10.0, 0.0, 0.0))
    np.testing.assert_allclose(
        geometry.gimbal_angles_rad([10.0, 30.0, 0.0]), np.deg2rad([0, -30, 0])
    )
    with pytest.raises(ValueError, match="three of x/y/z"):
        k.Geometry(axes="zyq")
