"""How a simulated unit's biases and K depend on its own temperature.

Each parameter is a polynomial in ``T_eff - reference_c`` (up to third order),
added to its value at ``reference_c``::

    b(T) = b_ref + sum_k c_k (T_eff - reference_c)^k      (k = 1 .. order)

and alike for each element of K. ``T_eff`` is the unit's temperature seen
through a play (backlash) of half-width ``hysteresis_c``: it follows the
temperature only once the temperature has moved more than ``hysteresis_c``
away from it, so a unit warming up reads its parameters ``hysteresis_c``
cooler than one cooling down through the same temperature (0: no hysteresis).
SI units (m/s^2, rad/s, degC); coefficient k of a bias is in unit / degC^k.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

FloatArray = NDArray[np.float64]

MAX_ORDER = 3


def _coefficients(value: ArrayLike, shape: tuple[int, ...], name: str) -> FloatArray:
    array = np.array(value, dtype=float)
    if array.ndim != len(shape) + 1 or array.shape[1:] != shape:
        raise ValueError(f"{name} must have shape (order, {', '.join(map(str, shape))})")
    if not 1 <= len(array) <= MAX_ORDER:
        raise ValueError(f"{name}: order {len(array)} is outside 1..{MAX_ORDER}")
    if not np.all(np.isfinite(array)):
        raise ValueError(f"{name} must be finite")
    array.setflags(write=False)
    return array


@dataclass(frozen=True, eq=False)
class ThermalTruth:
    """Polynomial coefficients of each parameter's change with temperature.

    ``*_bias`` are (order, 3): row k-1 multiplies ``(T_eff - reference_c)^k``;
    ``*_K`` are (order, 3, 3) alike. ``hysteresis_c`` is the play's half-width (degC).
    """

    reference_c: float
    accel_bias: FloatArray
    accel_K: FloatArray  # noqa: N815 (K of the sensor model)
    gyro_bias: FloatArray
    gyro_K: FloatArray  # noqa: N815
    hysteresis_c: float = 0.0

    def __post_init__(self) -> None:
        for name, shape in (
            ("accel_bias", (3,)),
            ("accel_K", (3, 3)),
            ("gyro_bias", (3,)),
            ("gyro_K", (3, 3)),
        ):
            object.__setattr__(self, name, _coefficients(getattr(self, name), shape, name))
        if not (np.isfinite(self.reference_c) and self.hysteresis_c >= 0.0):
            raise ValueError(
                f"reference_c must be finite and hysteresis_c >= 0, got "
                f"{self.reference_c}, {self.hysteresis_c}"
            )

    @classmethod
    def linear_bias(
        cls, reference_c: float, accel_bias_tempco: ArrayLike, gyro_bias_tempco: ArrayLike
    ) -> ThermalTruth:
        """Biases linear in temperature (m/s^2 / degC, rad/s / degC), K independent of it."""
        return cls(
            reference_c=reference_c,
            accel_bias=np.atleast_2d(np.asarray(accel_bias_tempco, dtype=float)),
            accel_K=np.zeros((1, 3, 3)),
            gyro_bias=np.atleast_2d(np.asarray(gyro_bias_tempco, dtype=float)),
            gyro_K=np.zeros((1, 3, 3)),
        )

    @classmethod
    def random(
        cls, rng: np.random.Generator, reference_c: float = 25.0, hysteresis_c: float = 0.0
    ) -> ThermalTruth:
        """A plausible industrial MEMS unit, third order: over -40..85 degC its accelerometer
        bias moves by a few mg, its gyro bias by a few tenths of deg/s and K by about a
        thousand ppm (the first-order terms dominate; each higher order adds about a
        third of the lower one's swing at 60 degC from the reference)."""
        mg, ppm = 1.0e-3 * 9.80665, 1.0e-6
        per_degree = {
            "accel_bias": (0.05 * mg, (3,)),
            "accel_K": (10.0 * ppm, (3, 3)),
            "gyro_bias": (np.radians(0.005), (3,)),
            "gyro_K": (10.0 * ppm, (3, 3)),
        }
        coefficients = {
            name: np.stack(
                [rng.normal(0.0, scale * (1.0 / 180.0) ** (k - 1), shape) for k in (1, 2, 3)]
            )
            for name, (scale, shape) in per_degree.items()
        }
        return cls(reference_c=reference_c, hysteresis_c=hysteresis_c, **coefficients)

    def bias_change(self, effective_c: FloatArray) -> tuple[FloatArray, FloatArray]:
        """(accel (n, 3) m/s^2, gyro (n, 3) rad/s): the biases' change from their reference
        values at effective temperatures (n,) degC."""
        powers = self._powers(effective_c, len(self.accel_bias))
        accel: FloatArray = powers @ self.accel_bias
        powers = self._powers(effective_c, len(self.gyro_bias))
        gyro: FloatArray = powers @ self.gyro_bias
        return accel, gyro

    def K_change(self, effective_c: FloatArray) -> tuple[FloatArray, FloatArray]:
        """(accel (n, 3, 3), gyro (n, 3, 3)): K's change from its reference value."""
        accel: FloatArray = np.einsum(
            "nk,kij->nij", self._powers(effective_c, len(self.accel_K)), self.accel_K
        )
        gyro: FloatArray = np.einsum(
            "nk,kij->nij", self._powers(effective_c, len(self.gyro_K)), self.gyro_K
        )
        return accel, gyro

    def changes_K(self) -> bool:
        """Whether K depends on temperature at all (a K-free model skips its per-sample K)."""
        return bool(np.any(self.accel_K) or np.any(self.gyro_K))

    def _powers(self, effective_c: FloatArray, order: int) -> FloatArray:
        offset = np.asarray(effective_c, dtype=float)[:, None] - self.reference_c
        powers: FloatArray = offset ** np.arange(1, order + 1)[None, :]
        return powers


def thermal_coefficients(model: ThermalTruth) -> dict[str, list[float]]:
    """Each parameter's coefficients c1.. of ``(T - reference_c)^k`` by name ("accel.b.x" ..
    "gyro.K.zz")."""
    names = "xyz"
    coefficients: dict[str, list[float]] = {}
    for triad, bias, K in (
        ("accel", model.accel_bias, model.accel_K),
        ("gyro", model.gyro_bias, model.gyro_K),
    ):
        for i, axis in enumerate(names):
            coefficients[f"{triad}.b.{axis}"] = bias[:, i].tolist()
        for i, row in enumerate(names):
            for j, col in enumerate(names):
                coefficients[f"{triad}.K.{row}{col}"] = K[:, i, j].tolist()
    return coefficients


class HysteresisPlay:
    """The play operator's state across successive blocks of one unit's temperatures."""

    def __init__(self, half_width_c: float) -> None:
        self.half_width_c = half_width_c
        self._effective: float | None = None

    def effective(self, temperature_c: FloatArray) -> FloatArray:
        """``T_eff`` (n,) degC for successive temperatures (n,) degC."""
        if self.half_width_c == 0.0:
            return np.asarray(temperature_c, dtype=float)
        half = self.half_width_c
        values = np.asarray(temperature_c, dtype=float).tolist()
        state = values[0] if self._effective is None else self._effective
        out = []
        for value in values:
            state = min(max(state, value - half), value + half)
            out.append(state)
        self._effective = state
        return np.array(out)
