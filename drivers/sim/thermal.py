"""The simulated chamber's air and the units on the table: first-order thermal lags.

The controller's working set point moves toward the set point at the ramp rate
(or jumps there without a ramp). While the chamber conditions, the air follows
the working set point with time constant ``air_tau_s``; when it does not, it
relaxes toward ``ambient_c``. Each unit follows the air more slowly
(``unit_tau_s``) and runs ``self_heating_c`` above it once settled: the heat of
its own electronics. Times are sim seconds (the bench clock); the state is
integrated in steps of at most ``STEP_S`` with the exact solution of each step.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]

STEP_S = 0.5
"""Longest integration step (sim s)."""


@dataclass(frozen=True)
class ThermalConstants:
    """The chamber's and the units' thermal behaviour (degC, sim s)."""

    ambient_c: float = 23.0
    air_tau_s: float = 120.0
    unit_tau_s: float = 600.0
    self_heating_c: float = 3.0

    def __post_init__(self) -> None:
        if not (self.air_tau_s > 0.0 and self.unit_tau_s > 0.0):
            raise ValueError(f"thermal time constants must be > 0, got {self}")


class ThermalChamber:
    """The air and the units of the slots ``slots``, from ``start_s`` (sim s), all at
    ambient (the units at ambient + self-heating) and the chamber idle."""

    def __init__(self, constants: ThermalConstants, slots: tuple[int, ...], start_s: float) -> None:
        self.constants = constants
        self.setpoint_c = constants.ambient_c
        self.ramp_c_per_min: float | None = None
        self.conditioning = False
        self._time_s = start_s
        self._working_c = constants.ambient_c
        self._air_c = constants.ambient_c
        self._units = {slot: constants.ambient_c + constants.self_heating_c for slot in slots}
        self._history: list[tuple[float, dict[int, float]]] = [(start_s, dict(self._units))]

    def command(self, now_s: float, setpoint_c: float, ramp: float | None, on: bool) -> None:
        """What the controller is told at ``now_s``: set point, ramp (degC/min), output."""
        self.advance(now_s)
        if ramp is None:
            self._working_c = setpoint_c
        elif setpoint_c != self.setpoint_c:  # a ramp starts from where the air is
            self._working_c = self._air_c
        self.setpoint_c, self.ramp_c_per_min, self.conditioning = setpoint_c, ramp, on

    def air_c(self, now_s: float) -> float:
        """The air's temperature at ``now_s`` (the controller's process value)."""
        self.advance(now_s)
        return self._air_c

    def unit_temperature(self, slot: int, times_s: FloatArray) -> FloatArray:
        """The unit's temperature at increasing ``times_s``, interpolated in its history."""
        times = np.asarray(times_s, dtype=float)
        self.advance(float(np.max(times)))
        stamps = np.array([stamp for stamp, _ in self._history])
        values = np.array([units[slot] for _, units in self._history])
        result: FloatArray = np.interp(times, stamps, values)
        return result

    def advance(self, until_s: float) -> None:
        """Integrate up to ``until_s`` (earlier times: nothing to do)."""
        c = self.constants
        while self._time_s < until_s:
            step = min(STEP_S, until_s - self._time_s)
            if self.ramp_c_per_min is not None:
                reach = self.ramp_c_per_min / 60.0 * step
                gap = self.setpoint_c - self._working_c
                self._working_c += max(-reach, min(reach, gap))
            target = self._working_c if self.conditioning else c.ambient_c
            self._air_c = _toward(self._air_c, target, step, c.air_tau_s)
            for slot, value in self._units.items():
                self._units[slot] = _toward(
                    value, self._air_c + c.self_heating_c, step, c.unit_tau_s
                )
            self._time_s += step
            self._history.append((self._time_s, dict(self._units)))
        if len(self._history) > 4 * HISTORY_KEPT:
            del self._history[:-HISTORY_KEPT]


HISTORY_KEPT = 20_000
"""Steps of unit history kept (10,000 sim s): the IMU links ask only for recent times."""


def _toward(value: float, target: float, step_s: float, tau_s: float) -> float:
    """A first-order lag's exact step toward a constant target."""
    return target + (value - target) * math.exp(-step_s / tau_s)
