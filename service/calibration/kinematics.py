"""Forward kinematics of a 3-axis table: pure functions over numpy arrays.

Frames: local ENU (x East, y North, z Up); body = inner-gimbal frame, which
is the IMU frame once the slot's mounting rotation is applied. Gimbal order
is (outer, middle, inner); ``C_nb = R_outer · R_middle · R_inner`` maps body
vectors to local. Inside this module: radians, rad/s, rad/s^2, m/s^2.
Arrays of n samples have shape (n, 3) or (n, 3, 3).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

FloatArray = NDArray[np.float64]

EARTH_RATE_RAD_S = 7.2921150e-5
"""Earth's rotation rate (WGS-84), rad/s."""

_UNIT = {axis: np.eye(3)[k] for k, axis in enumerate("xyz")}


@dataclass(frozen=True)
class Geometry:
    """Gimbal geometry: rotation axis of (outer, middle, inner), encoder signs and zeros.

    The true gimbal angle is ``sign * (encoder_deg - zero_offset_deg)``.
    """

    axes: str = "zyx"
    signs: tuple[int, int, int] = (1, 1, 1)
    zero_offset_deg: tuple[float, float, float] = (0.0, 0.0, 0.0)

    def __post_init__(self) -> None:
        if len(self.axes) != 3 or any(axis not in _UNIT for axis in self.axes):
            raise ValueError(f"geometry axes must be three of x/y/z, got {self.axes!r}")

    def unit_vectors(self) -> tuple[FloatArray, FloatArray, FloatArray]:
        """Rotation axis of each gimbal in its own frame: (e_outer, e_middle, e_inner)."""
        outer, middle, inner = (_UNIT[axis] for axis in self.axes)
        return outer, middle, inner

    def gimbal_angles_rad(self, encoder_deg: ArrayLike) -> FloatArray:
        """True gimbal angles (rad) from encoder readings (deg), shape (..., 3)."""
        encoder = np.asarray(encoder_deg, dtype=float)
        angles: FloatArray = np.deg2rad(
            np.asarray(self.signs) * (encoder - np.asarray(self.zero_offset_deg))
        )
        return angles

    def gimbal_rates_rad(self, encoder_rate_deg_s: ArrayLike) -> FloatArray:
        """True gimbal rates (rad/s) from encoder rates (deg/s), shape (..., 3)."""
        rates: FloatArray = np.deg2rad(
            np.asarray(self.signs) * np.asarray(encoder_rate_deg_s, dtype=float)
        )
        return rates


def axis_rotation(axis: str, angle_rad: ArrayLike) -> FloatArray:
    """Right-handed rotation matrices about ``axis`` for each angle, shape (..., 3, 3)."""
    angle = np.asarray(angle_rad, dtype=float)
    c, s = np.cos(angle), np.sin(angle)
    zero, one = np.zeros_like(angle), np.ones_like(angle)
    rows = {
        "x": ((one, zero, zero), (zero, c, -s), (zero, s, c)),
        "y": ((c, zero, s), (zero, one, zero), (-s, zero, c)),
        "z": ((c, -s, zero), (s, c, zero), (zero, zero, one)),
    }[axis]
    return np.stack([np.stack(row, axis=-1) for row in rows], axis=-2)


def _transpose(matrices: FloatArray) -> FloatArray:
    return np.swapaxes(matrices, -1, -2)


def _apply(matrices: FloatArray, vectors: FloatArray) -> FloatArray:
    result: FloatArray = np.einsum("...ij,...j->...i", matrices, vectors)
    return result


def gimbal_rotations(geometry: Geometry, gimbal_rad: ArrayLike) -> tuple[FloatArray, ...]:
    """(R_outer, R_middle, R_inner) for gimbal angles of shape (..., 3)."""
    angles = np.asarray(gimbal_rad, dtype=float)
    return tuple(axis_rotation(geometry.axes[k], angles[..., k]) for k in range(3))


def C_nb(geometry: Geometry, gimbal_rad: ArrayLike) -> FloatArray:
    """Body-to-local rotation ``R_outer · R_middle · R_inner``, shape (..., 3, 3)."""
    R_outer, R_middle, R_inner = gimbal_rotations(geometry, gimbal_rad)
    return R_outer @ R_middle @ R_inner


def body_rate(geometry: Geometry, gimbal_rad: ArrayLike, gimbal_rate: ArrayLike) -> FloatArray:
    """Body rate relative to the local frame, in body axes (rad/s), shape (..., 3).

    ``w_i e_i + R_i^T (w_m e_m) + (R_m R_i)^T (w_o e_o)``.
    """
    rate = np.asarray(gimbal_rate, dtype=float)
    _, R_middle, R_inner = gimbal_rotations(geometry, gimbal_rad)
    e_outer, e_middle, e_inner = geometry.unit_vectors()
    inner_part = rate[..., 2:3] * e_inner
    middle_part = _apply(_transpose(R_inner), rate[..., 1:2] * e_middle)
    outer_part = _apply(_transpose(R_middle @ R_inner), rate[..., 0:1] * e_outer)
    result: FloatArray = inner_part + middle_part + outer_part
    return result


def body_angular_acceleration(
    geometry: Geometry, gimbal_rad: ArrayLike, gimbal_rate: ArrayLike, gimbal_accel: ArrayLike
) -> FloatArray:
    """Time derivative of :func:`body_rate`, in body axes (rad/s^2), shape (..., 3)."""
    rate = np.asarray(gimbal_rate, dtype=float)
    accel = np.asarray(gimbal_accel, dtype=float)
    _, R_middle, R_inner = gimbal_rotations(geometry, gimbal_rad)
    e_outer, e_middle, e_inner = geometry.unit_vectors()
    spin_inner = rate[..., 2:3] * e_inner
    middle_in_body = _apply(_transpose(R_inner), rate[..., 1:2] * e_middle)
    outer_in_middle = _apply(_transpose(R_middle), rate[..., 0:1] * e_outer)
    outer_in_body = _apply(_transpose(R_inner), outer_in_middle)
    d_middle = -np.cross(spin_inner, middle_in_body) + _apply(
        _transpose(R_inner), accel[..., 1:2] * e_middle
    )
    d_outer_in_middle = -np.cross(rate[..., 1:2] * e_middle, outer_in_middle) + _apply(
        _transpose(R_middle), accel[..., 0:1] * e_outer
    )
    d_outer = -np.cross(spin_inner, outer_in_body) + _apply(_transpose(R_inner), d_outer_in_middle)
    result: FloatArray = accel[..., 2:3] * e_inner + d_middle + d_outer
    return result


def earth_rate_local(latitude_deg: float) -> FloatArray:
    """Earth rate in ENU, ``Omega [0, cos(lat), sin(lat)]`` (rad/s)."""
    latitude = np.deg2rad(latitude_deg)
    return EARTH_RATE_RAD_S * np.array([0.0, np.cos(latitude), np.sin(latitude)])


def normal_gravity(latitude_deg: float, height_m: float = 0.0) -> float:
    """WGS-84 normal gravity (m/s^2): Somigliana's formula with the free-air term to h^2."""
    semi_major_m = 6378137.0
    flattening = 1.0 / 298.257223563
    ratio_m = 0.00344978650684
    sin2 = np.sin(np.deg2rad(latitude_deg)) ** 2
    surface = 9.7803253359 * (1 + 0.00193185265241 * sin2) / np.sqrt(1 - 0.00669437999013 * sin2)
    height_factor = (
        1
        - 2 / semi_major_m * (1 + flattening + ratio_m - 2 * flattening * sin2) * height_m
        + 3 * height_m**2 / semi_major_m**2
    )
    return float(surface * height_factor)


def mounting_matrix(mounting_deg: Sequence[float]) -> FloatArray:
    """IMU-axes-to-body rotation from z-y-x angles (deg): ``Rz(a) · Ry(b) · Rx(c)``."""
    a, b, c = np.deg2rad(np.asarray(mounting_deg, dtype=float))
    matrix: FloatArray = axis_rotation("z", a) @ axis_rotation("y", b) @ axis_rotation("x", c)
    return matrix


def angular_rate_reference(
    C_nb_matrices: FloatArray, earth_rate_n: FloatArray, table_rate_body: FloatArray
) -> FloatArray:
    """Inertial body rate a gyro senses: ``C_bn Omega_ie^n + w_nb^b`` (rad/s), (..., 3)."""
    result: FloatArray = _apply(_transpose(C_nb_matrices), earth_rate_n) + table_rate_body
    return result


def specific_force_body(
    C_nb_matrices: FloatArray,
    g_local: float,
    table_rate_body: FloatArray | None = None,
    table_accel_body: FloatArray | None = None,
    lever_arm_m: ArrayLike | None = None,
) -> FloatArray:
    """Specific force an accelerometer senses, in body axes (m/s^2), (..., 3).

    ``C_bn [0, 0, g] + w x (w x r) + dw/dt x r`` for an IMU at lever arm ``r``
    (metres, body frame) from the rotation centre.
    """
    force = _apply(_transpose(C_nb_matrices), np.array([0.0, 0.0, g_local]))
    if lever_arm_m is None or table_rate_body is None:
        return force
    lever = np.broadcast_to(np.asarray(lever_arm_m, dtype=float), force.shape)
    force = force + np.cross(table_rate_body, np.cross(table_rate_body, lever))
    if table_accel_body is not None:
        force = force + np.cross(table_accel_body, lever)
    return force


def lever_arm_sensitivity(table_rate_body: FloatArray, table_accel_body: FloatArray) -> FloatArray:
    """Specific force per metre of lever arm, body axes: the matrix of ``r -> w x (w x r)
    + dw/dt x r`` (1/s^2), (..., 3, 3)."""
    rate, accel = np.asarray(table_rate_body), np.asarray(table_accel_body)
    return _cross_matrix(rate) @ _cross_matrix(rate) + _cross_matrix(accel)


def _cross_matrix(vectors: FloatArray) -> FloatArray:
    """``[v]x``, the matrix of ``r -> v x r``, (..., 3, 3)."""
    x, y, z = vectors[..., 0], vectors[..., 1], vectors[..., 2]
    zero = np.zeros_like(x)
    rows = ((zero, -z, y), (z, zero, -x), (-y, x, zero))
    return np.stack([np.stack(row, axis=-1) for row in rows], axis=-2)


def to_imu_axes(vectors_body: FloatArray, mounting: FloatArray) -> FloatArray:
    """Rotate body-frame vectors into IMU axes: ``mounting^T v``."""
    return _apply(mounting.T, vectors_body)
