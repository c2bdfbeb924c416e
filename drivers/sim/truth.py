"""The truth of simulated units, as a record that can leave the simulator's process.

A calibration estimates the bias a unit had while its windows were measured,
so the truth of a bias is the unit's initial bias plus its bias walk averaged
over the instants of the windows a triad used. The record keeps the walk's
history on the IMU's own sample clock (the clock windows are timed on), and
each parameter's change with temperature: coefficients c1..c3 of ``(T -
thermal_reference_c)^k`` (``thermal_truth.py``), ``params`` being the values at
that reference.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class UnitTruth:
    """One unit: its 24 initial parameters and its bias-walk history (sample clock)."""

    serial: str
    params: dict[str, float]
    clock_s: FloatArray
    accel_walk: FloatArray
    gyro_walk: FloatArray
    thermal_reference_c: float = 25.0
    thermal: dict[str, list[float]] = field(default_factory=dict)

    def at_temperature(self, name: str, temperature_c: float) -> float:
        """Parameter ``name`` at a unit temperature (degC), without the bias walk."""
        offset = temperature_c - self.thermal_reference_c
        change = sum(c * offset ** (k + 1) for k, c in enumerate(self.thermal.get(name, [])))
        return self.params[name] + change

    def at_windows(self, window_clock_s: Mapping[str, Sequence[float]]) -> dict[str, float]:
        """The 24 parameters with each triad's bias averaged over its windows' times."""
        params = dict(self.params)
        for triad, times in window_clock_s.items():
            if len(times) == 0 or len(self.clock_s) == 0:
                continue
            history = self.accel_walk if triad == "accel" else self.gyro_walk
            moments = np.asarray(times, dtype=float)
            for k, axis in enumerate("xyz"):
                walk = np.interp(moments, self.clock_s, history[:, k]).mean()
                params[f"{triad}.b.{axis}"] += float(walk)
        return params

    def to_json(self, max_points: int = 4000) -> dict[str, Any]:
        """A JSON-able record, the walk thinned to at most ``max_points`` entries."""
        step = max(1, len(self.clock_s) // max_points)
        return {
            "serial": self.serial,
            "params": self.params,
            "clock_s": self.clock_s[::step].tolist(),
            "accel_walk": self.accel_walk[::step].tolist(),
            "gyro_walk": self.gyro_walk[::step].tolist(),
            "thermal_reference_c": self.thermal_reference_c,
            "thermal": self.thermal,
        }

    @classmethod
    def from_json(cls, record: Mapping[str, Any]) -> UnitTruth:
        return cls(
            serial=str(record["serial"]),
            params={name: float(value) for name, value in record["params"].items()},
            clock_s=np.asarray(record["clock_s"], dtype=float),
            accel_walk=np.asarray(record["accel_walk"], dtype=float).reshape(-1, 3),
            gyro_walk=np.asarray(record["gyro_walk"], dtype=float).reshape(-1, 3),
            thermal_reference_c=float(record.get("thermal_reference_c", 25.0)),
            thermal={
                name: [float(c) for c in values]
                for name, values in record.get("thermal", {}).items()
            },
        )
