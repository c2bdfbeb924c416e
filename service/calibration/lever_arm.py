"""The accelerometer's lever-arm term of the samples mode, linearised: pure numpy.

A rate window's accelerometer sample obeys ``y = K (f + L d) + ...`` with ``f`` the
specific force at the station file's lever arm, ``L`` the specific force per metre
of lever arm (IMU axes) and ``d`` the lever arm's error (m, body frame): bilinear
in K and d. About a point ``(K0, d0)`` (a Gauss-Newton step):

    K (f + L d) ~ K (f + L d0) + K0 L d - K0 L d0

so K's columns see ``f + L d0``, d's columns see ``K0 L``, and ``K0 L d0`` moves to
the measured side. The moments keep the 12-value reference ``z = [f, L row-major]``
(``moments.py``); all three are linear maps of ``z``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]

REFERENCE_SIZE = 12
"""Values of an accelerometer rate window's reference: the force (3), then L (9)."""


@dataclass(frozen=True)
class LeverPoint:
    """Where the lever-arm term is linearised: K (3, 3) and the lever arm's error (3,; m,
    body frame)."""

    K: FloatArray
    error_m: FloatArray

    @classmethod
    def at(cls, K: FloatArray) -> LeverPoint:
        """K with no lever-arm error (the start)."""
        return cls(np.asarray(K, dtype=float), np.zeros(3))

    def sample_map(self, axis: int) -> tuple[FloatArray, FloatArray]:
        """For output axis ``axis``: the (12, 6) map from ``z`` to the design of its K row
        and of d (``design = z @ map``), and the (12,) vector whose product with ``z`` is
        added to the measured value."""
        mapping = np.zeros((REFERENCE_SIZE, 6))
        shift = np.zeros(REFERENCE_SIZE)
        mapping[:3, :3] = np.eye(3)
        for column in range(3):
            rows = slice(3 + 3 * column, 6 + 3 * column)
            mapping[rows, column] = self.error_m
            mapping[rows, 3:] = self.K[axis, column] * np.eye(3)
            shift[rows] = self.K[axis, column] * self.error_m
        return mapping, shift
