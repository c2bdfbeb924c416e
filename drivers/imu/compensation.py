"""User compensation held in the unit: a 3x3 matrix and a bias per sensor triad.

A unit that takes one corrects its raw output ``raw`` (IMU axes, SI units) into
``output = matrix @ (raw - bias)`` before it sends it. The calibration model
``raw = K @ truth + b`` is undone by ``matrix = K^-1`` and ``bias = b``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal, Protocol, runtime_checkable

import numpy as np
from numpy.typing import ArrayLike, NDArray

Triad = Literal["accel", "gyro"]
TRIADS: tuple[Triad, ...] = ("accel", "gyro")


@dataclass(frozen=True)
class Compensation:
    """One triad's correction: ``matrix`` 3x3 row-major (9 values) and ``bias`` (3 values),
    the bias in the triad's units (m/s^2 or rad/s)."""

    matrix: tuple[float, ...]
    bias: tuple[float, float, float]

    def __post_init__(self) -> None:
        if len(self.matrix) != 9 or len(self.bias) != 3:
            raise ValueError(
                f"compensation needs 9 matrix and 3 bias values, got {len(self.matrix)} and "
                f"{len(self.bias)}"
            )
        if not np.all(np.isfinite(self.values)):
            raise ValueError(f"compensation values must be finite, got {list(self.values)}")

    @classmethod
    def identity(cls) -> Compensation:
        """No correction: the unit sends its raw output."""
        return cls((1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0), (0.0, 0.0, 0.0))

    @classmethod
    def undoing(cls, scale_misalignment: ArrayLike, bias: ArrayLike) -> Compensation:
        """The correction that undoes ``raw = K @ truth + b``: matrix K^-1, bias b."""
        inverse = np.linalg.inv(np.asarray(scale_misalignment, dtype=np.float64).reshape(3, 3))
        offset = np.asarray(bias, dtype=np.float64).reshape(3)
        return cls(tuple(float(v) for v in inverse.ravel()), _three(offset))

    @classmethod
    def of_values(cls, values: ArrayLike) -> Compensation:
        """From the 12 values in register order: C00, C01, ..., C22, B0, B1, B2."""
        flat = np.asarray(values, dtype=np.float64).ravel()
        if flat.size != 12:
            raise ValueError(f"compensation needs 12 values, got {flat.size}")
        return cls(tuple(float(v) for v in flat[:9]), _three(flat[9:]))

    @property
    def values(self) -> NDArray[np.float64]:
        """The 12 values in register order: C00, C01, ..., C22, B0, B1, B2."""
        return np.array([*self.matrix, *self.bias], dtype=np.float64)

    def is_identity(self) -> bool:
        """True when the unit would send its raw output unchanged."""
        return bool(np.array_equal(self.values, Compensation.identity().values))

    def apply(self, raw: NDArray[np.float64]) -> NDArray[np.float64]:
        """``matrix @ (raw - bias)`` of every row of ``raw`` (n x 3)."""
        matrix = np.asarray(self.matrix, dtype=np.float64).reshape(3, 3)
        corrected: NDArray[np.float64] = (raw - np.asarray(self.bias)) @ matrix.T
        return corrected

    def largest_difference(self, other: Compensation) -> float:
        """The largest difference of any value from ``other``'s, relative to the value or
        to 1, whichever is larger (a read-back of 7 significant digits is within 1e-6)."""
        scale = np.maximum(np.abs(self.values), 1.0)
        return float(np.max(np.abs(self.values - other.values) / scale))


def _three(values: NDArray[np.float64]) -> tuple[float, float, float]:
    return float(values[0]), float(values[1]), float(values[2])


@runtime_checkable
class CompensatedImu(Protocol):
    """An IMU whose compensation registers the station may read and write.

    Writes take effect on the output at once; ``save_compensation`` makes them
    survive a power cycle. Every method has its own timeout and raises ImuError.
    """

    async def read_compensation(self, triad: Triad) -> Compensation:
        """The triad's compensation now in effect."""

    async def write_compensation(self, triad: Triad, compensation: Compensation) -> None:
        """Put ``compensation`` into effect for the triad (not yet saved)."""

    async def save_compensation(self) -> None:
        """Save the compensation in effect to non-volatile memory."""
