"""IMU truth model and the simulator's own physics of the table.

This is deliberately an independent implementation of the kinematics (the
service has an analytic one; the simulator is its check): the attitude is the
product of the gimbals' elementary rotation matrices (the tests check it
against ``scipy.spatial.transform.Rotation``) and the body rate comes from
differencing attitudes, ``w_b(t) = rotvec(C_nb(t-h)^T C_nb(t+h)) / 2h``
(h = 0.1 ms); the angular acceleration is a central difference of ``w_b``.
Plain numpy, not ``Rotation``: a bench at 200x real time makes 40,000 samples
per second, and with ``Rotation`` a block of 100 or 200 samples cost a third
to a half more (``bench/bench_sim_bench.py``); on a loaded host the
in-process bench's IMU readers fell further behind.

Frames: local ENU; body = inner-gimbal frame; IMU axes = body rotated by the
slot's mounting ``R_mount`` (IMU axes to body). SI units throughout: m/s^2,
rad/s, s, degC; gimbal angles from the table are in degrees.

Sensor model per triad: ``y = Q(K(T) x + b(t, T) + noise)`` with ``K = I + M``
(row = output axis, column = input axis), ``b`` = initial bias + random walk,
both plus their change with the unit's own temperature T (polynomials with an
optional hysteresis, ``thermal_truth.py``), noise = white + bias instability
(Gauss-Markov terms, ``noise.py``), and Q the output quantisation.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from turncal.drivers.sim.noise import GaussMarkov, GaussMarkovState, quantised
from turncal.drivers.sim.thermal_truth import HysteresisPlay, ThermalTruth

FloatArray = NDArray[np.float64]

EARTH_RATE_RAD_S = 7.2921150e-5
"""Earth's rotation rate (WGS-84), rad/s."""

STANDARD_GRAVITY_M_S2 = 9.80665
"""Conventional g, used only to convert mg and ug specifications to m/s^2."""

DIFF_STEP_S = 1.0e-4
"""Half step of the central differences of the attitude, s."""

GimbalTrajectory = Callable[[FloatArray], FloatArray]
"""True gimbal angles (deg, shape (n, 3), outer/middle/inner) at true times (s, shape (n,))."""


@dataclass(frozen=True)
class Site:
    """Station latitude (deg) and local gravity magnitude (m/s^2)."""

    latitude_deg: float
    gravity_m_s2: float

    def earth_rate_n(self) -> FloatArray:
        """Earth rate in the local ENU frame, Omega [0, cos(lat), sin(lat)] (rad/s)."""
        lat = math.radians(self.latitude_deg)
        return EARTH_RATE_RAD_S * np.array([0.0, math.cos(lat), math.sin(lat)])

    def specific_force_n(self) -> FloatArray:
        """Specific force at rest in the local ENU frame, [0, 0, +g] (m/s^2)."""
        return np.array([0.0, 0.0, self.gravity_m_s2])


@dataclass(frozen=True)
class SimGeometry:
    """Gimbal axes (outer, middle, inner), encoder signs and zero offsets.

    ``encoder_deg = sign * true_gimbal_deg + zero_offset_deg``. With axes "zyx",
    ``C_nb = Rz(outer) Ry(middle) Rx(inner)`` (intrinsic Euler sequence "ZYX").
    """

    axes: str = "zyx"
    signs: tuple[int, int, int] = (1, 1, 1)
    zero_offset_deg: tuple[float, float, float] = (0.0, 0.0, 0.0)

    def __post_init__(self) -> None:
        letters = self.axes.lower()
        valid = len(letters) == 3 and set(letters) <= set("xyz")
        if not valid or letters[0] == letters[1] or letters[1] == letters[2]:
            raise ValueError(f"axes must be three of x/y/z, no two neighbours equal: {self.axes!r}")
        if any(sign not in (1, -1) for sign in self.signs):
            raise ValueError(f"signs must be +1 or -1: {self.signs}")

    def gimbal_deg(self, encoder_deg: ArrayLike) -> FloatArray:
        """True gimbal angles (deg) from encoder angles (deg), shape (..., 3)."""
        encoder = np.asarray(encoder_deg, dtype=float)
        gimbal: FloatArray = np.asarray(self.signs) * (encoder - np.asarray(self.zero_offset_deg))
        return gimbal

    def C_nb(self, gimbal_deg: ArrayLike) -> FloatArray:
        """Body-to-local rotation matrices for true gimbal angles (deg): (n, 3, 3) for
        angles (n, 3), (3, 3) for (3,)."""
        angles = np.radians(np.asarray(gimbal_deg, dtype=float))
        result = np.broadcast_to(np.eye(3), (*angles.shape[:-1], 3, 3))
        for k, letter in enumerate(self.axes.lower()):
            result = result @ _elementary(letter, angles[..., k])
        return result


def _elementary(letter: str, angle_rad: FloatArray) -> FloatArray:
    """Right-handed rotation matrices (..., 3, 3) about the x, y or z axis."""
    axis = "xyz".index(letter)
    i, j = (axis + 1) % 3, (axis + 2) % 3
    cos, sin = np.cos(angle_rad), np.sin(angle_rad)
    matrix = np.zeros((*np.shape(angle_rad), 3, 3))
    matrix[..., axis, axis] = 1.0
    matrix[..., i, i] = cos
    matrix[..., j, j] = cos
    matrix[..., i, j] = -sin
    matrix[..., j, i] = sin
    return matrix


def _transpose_apply(C: FloatArray, vector: FloatArray) -> FloatArray:
    """``C^T v`` for matrices (n, 3, 3) and one vector (3,): (n, 3)."""
    result: FloatArray = np.einsum("nji,j->ni", C, vector)
    return result


@dataclass(frozen=True)
class TrueInputs:
    """True sensor inputs in IMU axes, shape (n, 3): specific force m/s^2, rate rad/s."""

    specific_force: FloatArray
    angular_rate: FloatArray


def _mean_rate(C_from: FloatArray, C_to: FloatArray, dt: FloatArray) -> FloatArray:
    """Body rate (rad/s, (n, 3)) that turns attitude ``C_from`` into ``C_to`` in ``dt`` (s).

    The rotation vector of ``C_from^T C_to`` (angle below 180 deg): its axis
    from the skew part, its angle from ``atan2(sin, cos)``.
    """
    relative = np.einsum("nji,njk->nik", C_from, C_to)
    skew = 0.5 * np.stack(
        [
            relative[:, 2, 1] - relative[:, 1, 2],
            relative[:, 0, 2] - relative[:, 2, 0],
            relative[:, 1, 0] - relative[:, 0, 1],
        ],
        axis=-1,
    )
    sine = np.linalg.norm(skew, axis=-1)
    cosine = 0.5 * (np.trace(relative, axis1=1, axis2=2) - 1.0)
    angle = np.arctan2(sine, cosine)
    if np.any(angle > math.pi - 1e-3):  # the axis from the skew part is lost near 180 deg
        raise ValueError("attitudes close to 180 deg apart: difference over a shorter step")
    safe = np.where(sine > 0.0, sine, 1.0)
    per_sine = np.where(angle > 1e-4, angle / safe, 1.0 + angle**2 / 6.0)  # angle / sin(angle)
    rate: FloatArray = skew * (per_sine / dt)[:, None]
    return rate


def true_inputs(
    site: Site,
    geometry: SimGeometry,
    gimbal: GimbalTrajectory,
    t: ArrayLike,
    mounting: ArrayLike | None = None,
    lever_arm_m: ArrayLike | None = None,
    h: float = DIFF_STEP_S,
) -> TrueInputs:
    """True IMU inputs at true times ``t`` (s) for an IMU at ``lever_arm_m`` (body, m).

    ``mounting`` is R_mount, IMU axes to body (default identity); the lever
    arm defaults to zero (IMU at the rotation centre).

    rate = R_mount^T (C_bn Omega_ie^n + w), specific force =
    R_mount^T (C_bn [0, 0, g] + w x (w x r) + dw/dt x r), with w = w_nb^b.
    The attitude is evaluated on the stencil t + (-2h, -h, 0, h, 2h); the
    outer points (for dw/dt) only when there is a lever arm.
    """
    times = np.atleast_1d(np.asarray(t, dtype=float))
    r = np.zeros(3) if lever_arm_m is None else np.asarray(lever_arm_m, dtype=float)
    reach = 2 if np.any(r) else 1
    stencil = times[None, :] + h * np.arange(-reach, reach + 1)[:, None]
    n = times.size
    attitudes = geometry.C_nb(gimbal(stencil.ravel()))
    C = [attitudes[k * n : (k + 1) * n] for k in range(2 * reach + 1)]
    mid = reach
    omega = _mean_rate(C[mid - 1], C[mid + 1], stencil[mid + 1] - stencil[mid - 1])
    force_b = _transpose_apply(C[mid], site.specific_force_n())
    if reach == 2:
        omega_ahead = _mean_rate(C[2], C[4], stencil[4] - stencil[2])
        omega_behind = _mean_rate(C[0], C[2], stencil[2] - stencil[0])
        omega_dot = (omega_ahead - omega_behind) / (stencil[3] - stencil[1])[:, None]
        force_b += np.cross(omega, np.cross(omega, r)) + np.cross(omega_dot, r)
    rate_b = _transpose_apply(C[mid], site.earth_rate_n()) + omega
    R_mount = np.eye(3) if mounting is None else np.asarray(mounting, dtype=float)
    # Row vectors: x_imu^T = x_b^T R_mount, i.e. x_imu = R_mount^T x_b.
    return TrueInputs(specific_force=force_b @ R_mount, angular_rate=rate_b @ R_mount)


def _vector(value: ArrayLike, shape: tuple[int, ...], name: str) -> FloatArray:
    array = np.array(value, dtype=float)
    if array.shape != shape:
        raise ValueError(f"{name} must have shape {shape}, got {array.shape}")
    array.setflags(write=False)
    return array


@dataclass(frozen=True, eq=False)
class ImuTruth:
    """The true parameters of one simulated IMU (SI units, IMU axes).

    Biases and K are the values at ``thermal.reference_c`` (by default the mean
    temperature ``temperature_c``); the bias random walk and the temperature move
    them during a run. Clock: the IMU's sample
    clock reads ``t * (1 + drift_ppm 1e-6) + offset`` at true time t. The
    output at a sample instant reflects the inputs ``group_delay_s`` earlier.
    The bias instability terms are zero-mean noise about the bias; outputs are
    rounded to multiples of ``*_quantum`` (0: not rounded).
    """

    serial: str
    accel_bias: FloatArray
    accel_K: FloatArray  # noqa: N815 (K of the sensor model)
    gyro_bias: FloatArray
    gyro_K: FloatArray  # noqa: N815
    accel_noise_density: float = 100.0e-6 * STANDARD_GRAVITY_M_S2
    gyro_noise_density: float = math.radians(0.005)
    accel_bias_walk: float = 2.0e-6
    gyro_bias_walk: float = 2.0e-7
    temperature_c: float = 35.0
    temperature_drift_c: float = 0.05
    temperature_period_s: float = 600.0
    thermal: ThermalTruth = field(
        default_factory=lambda: ThermalTruth.linear_bias(
            35.0, np.full(3, 1.0e-5), np.full(3, 1.0e-6)
        )
    )
    group_delay_s: float = 1.0e-3
    clock_offset_s: float = 0.0
    clock_drift_ppm: float = 0.0
    mounting: FloatArray = field(default_factory=lambda: np.eye(3))
    lever_arm_m: FloatArray = field(default_factory=lambda: np.zeros(3))
    accel_bias_instability: tuple[GaussMarkov, ...] = ()
    gyro_bias_instability: tuple[GaussMarkov, ...] = ()
    accel_quantum: float = 0.0
    gyro_quantum: float = 0.0

    def __post_init__(self) -> None:
        shapes = {
            "accel_bias": (3,),
            "accel_K": (3, 3),
            "gyro_bias": (3,),
            "gyro_K": (3, 3),
            "mounting": (3, 3),
            "lever_arm_m": (3,),
        }
        for name, shape in shapes.items():
            object.__setattr__(self, name, _vector(getattr(self, name), shape, name))
        orthonormal = np.allclose(self.mounting @ self.mounting.T, np.eye(3), atol=1e-9)
        if not orthonormal or np.linalg.det(self.mounting) < 0.0:
            raise ValueError("mounting must be a rotation matrix")

    @classmethod
    def random(cls, seed: int, serial: str) -> ImuTruth:
        """A plausible tactical-grade MEMS unit, deterministic given ``seed``."""
        rng = np.random.default_rng(seed)
        mg, ppm, mrad = 1.0e-3 * STANDARD_GRAVITY_M_S2, 1.0e-6, 1.0e-3

        def k_matrix() -> FloatArray:
            M = rng.normal(0.0, 2.0 * mrad, (3, 3))
            np.fill_diagonal(M, rng.normal(0.0, 3000.0 * ppm, 3))
            K: FloatArray = np.eye(3) + M
            return K

        accel_bias = rng.normal(0.0, 10.0 * mg, 3)
        accel_K = k_matrix()
        gyro_bias = rng.normal(0.0, math.radians(0.2), 3)
        gyro_K = k_matrix()
        return cls(
            serial=serial,
            accel_bias=accel_bias,
            accel_K=accel_K,
            gyro_bias=gyro_bias,
            gyro_K=gyro_K,
            clock_offset_s=float(rng.uniform(-0.5, 0.5)),
            clock_drift_ppm=float(rng.normal(0.0, 30.0)),
        )

    def sample_clock_s(self, t_true: ArrayLike) -> FloatArray:
        """The IMU's sample clock (s) at true times (s)."""
        clock: FloatArray = (
            np.asarray(t_true, dtype=float) * (1.0 + self.clock_drift_ppm * 1e-6)
            + self.clock_offset_s
        )
        return clock

    def true_time_s(self, sample_clock_s: ArrayLike) -> FloatArray:
        """True times (s) at which the IMU's sample clock reads ``sample_clock_s``."""
        t_true: FloatArray = (np.asarray(sample_clock_s, dtype=float) - self.clock_offset_s) / (
            1.0 + self.clock_drift_ppm * 1e-6
        )
        return t_true

    def temperature_at(self, t_true: FloatArray) -> FloatArray:
        """Sensor temperature (degC) at true times: mean plus a slow sinusoidal drift."""
        phase = 2.0 * math.pi * t_true / self.temperature_period_s
        temperature: FloatArray = self.temperature_c + self.temperature_drift_c * np.sin(phase)
        return temperature


def parameter_truth(truth: ImuTruth, temperature_c: float | None = None) -> dict[str, float]:
    """The 24 true parameters by name ("accel.b.x" ... "gyro.K.zz"; b in m/s^2, rad/s).

    At ``temperature_c`` (the unit's effective temperature, degC), or at the
    thermal model's reference (None). Biases are the initial values: with a bias
    walk and a temperature drift the effective bias of a run (its mean) differs
    from them by a small amount.
    """
    names = "xyz"
    params: dict[str, float] = {}
    at = np.array([truth.thermal.reference_c if temperature_c is None else temperature_c])
    accel_bias_change, gyro_bias_change = truth.thermal.bias_change(at)
    accel_K_change, gyro_K_change = truth.thermal.K_change(at)
    for triad, bias, K in (
        ("accel", truth.accel_bias + accel_bias_change[0], truth.accel_K + accel_K_change[0]),
        ("gyro", truth.gyro_bias + gyro_bias_change[0], truth.gyro_K + gyro_K_change[0]),
    ):
        for i, axis in enumerate(names):
            params[f"{triad}.b.{axis}"] = float(bias[i])
        for i, row in enumerate(names):
            for j, col in enumerate(names):
                params[f"{triad}.K.{row}{col}"] = float(K[i, j])
    return params


@dataclass(frozen=True)
class ImuOutputs:
    """Sensor outputs in IMU axes, shape (n, 3) / (n,): m/s^2, rad/s, degC."""

    specific_force: FloatArray
    angular_rate: FloatArray
    temperature_c: FloatArray


class ImuSimulator:
    """A unit's outputs over successive calls: keeps the bias-walk state and its own rng."""

    def __init__(
        self,
        truth: ImuTruth,
        site: Site,
        geometry: SimGeometry,
        rng: np.random.Generator,
        temperature: Callable[[FloatArray], FloatArray] | None = None,
    ) -> None:
        self.truth = truth
        self.site = site
        self.geometry = geometry
        self.temperature = temperature
        """The unit's temperature (degC) at true times, when a chamber sets it; None: the
        truth's own slow drift (``ImuTruth.temperature_at``)."""
        self._rng = rng
        self._last_t: float | None = None
        self._accel_walk = np.zeros(3)
        self._gyro_walk = np.zeros(3)
        self._accel_instability = GaussMarkovState(truth.accel_bias_instability, rng)
        self._gyro_instability = GaussMarkovState(truth.gyro_bias_instability, rng)
        self._play = HysteresisPlay(truth.thermal.hysteresis_c)
        self._walk_history: list[tuple[float, FloatArray, FloatArray]] = []

    def walk_history(self) -> tuple[FloatArray, FloatArray, FloatArray]:
        """(true times (n,), accel walk (n, 3) m/s^2, gyro walk (n, 3) rad/s) at block ends."""
        if not self._walk_history:
            return np.zeros(0), np.zeros((0, 3)), np.zeros((0, 3))
        times = np.array([entry[0] for entry in self._walk_history])
        accel = np.array([entry[1] for entry in self._walk_history])
        gyro = np.array([entry[2] for entry in self._walk_history])
        return times, accel, gyro

    def outputs(self, t_true: ArrayLike, gimbal: GimbalTrajectory, rate_hz: float) -> ImuOutputs:
        """Outputs at strictly increasing true sample times (s), later than any earlier call.

        White noise has per-sample std ``density * sqrt(rate_hz)``.
        """
        truth = self.truth
        t = np.atleast_1d(np.asarray(t_true, dtype=float))
        if t.size == 0:
            raise ValueError("no sample times")
        previous = t[0] if self._last_t is None else self._last_t
        steps = np.diff(t, prepend=previous)
        if np.any(steps < 0.0) or (self._last_t is not None and steps[0] <= 0.0):
            raise ValueError("sample times must increase across calls")
        x = true_inputs(
            self.site,
            self.geometry,
            gimbal,
            t - truth.group_delay_s,
            truth.mounting,
            truth.lever_arm_m,
        )
        temperature = truth.temperature_at(t) if self.temperature is None else self.temperature(t)
        effective = self._play.effective(temperature)
        accel_warm, gyro_warm = truth.thermal.bias_change(effective)
        root_dt = np.sqrt(steps)[:, None]
        shape = (t.size, 3)
        accel_walk = self._accel_walk + np.cumsum(
            truth.accel_bias_walk * root_dt * self._rng.standard_normal(shape), axis=0
        )
        gyro_walk = self._gyro_walk + np.cumsum(
            truth.gyro_bias_walk * root_dt * self._rng.standard_normal(shape), axis=0
        )
        root_rate = math.sqrt(rate_hz)
        accel_noise = truth.accel_noise_density * root_rate * self._rng.standard_normal(shape)
        gyro_noise = truth.gyro_noise_density * root_rate * self._rng.standard_normal(shape)
        self._accel_walk, self._gyro_walk = accel_walk[-1], gyro_walk[-1]
        self._walk_history.append((float(t[-1]), accel_walk[-1].copy(), gyro_walk[-1].copy()))
        self._last_t = float(t[-1])
        accel = (
            x.specific_force @ truth.accel_K.T
            + truth.accel_bias
            + accel_walk
            + accel_warm
            + accel_noise
            + self._accel_instability.sample(steps)
        )
        gyro = (
            x.angular_rate @ truth.gyro_K.T
            + truth.gyro_bias
            + gyro_walk
            + gyro_warm
            + gyro_noise
            + self._gyro_instability.sample(steps)
        )
        if truth.thermal.changes_K():
            accel_K_change, gyro_K_change = truth.thermal.K_change(effective)
            accel += np.einsum("nij,nj->ni", accel_K_change, x.specific_force)
            gyro += np.einsum("nij,nj->ni", gyro_K_change, x.angular_rate)
        return ImuOutputs(
            specific_force=quantised(accel, truth.accel_quantum),
            angular_rate=quantised(gyro, truth.gyro_quantum),
            temperature_c=temperature,
        )
