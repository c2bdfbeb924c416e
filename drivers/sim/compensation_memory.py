"""A simulated unit's compensation registers: those in effect and those saved.

The units keep their values as 32-bit floats, as the devices do; the output
of a triad is ``matrix @ (raw - bias)`` with the values in effect.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from turncal.drivers.imu.base import SampleBlock
from turncal.drivers.imu.compensation import TRIADS, Compensation, Triad


class CompensationMemory:
    """One unit's registers; ``factory`` is what the unit left the factory with (identity
    unless given), in effect and saved at power-up."""

    def __init__(self, factory: dict[Triad, Compensation] | None = None) -> None:
        start = {triad: Compensation.identity() for triad in TRIADS} | (factory or {})
        self.active: dict[Triad, Compensation] = {t: as_float32(c) for t, c in start.items()}
        self.saved: dict[Triad, Compensation] = dict(self.active)
        self.writes = 0

    def write(self, triad: Triad, compensation: Compensation) -> Compensation:
        """Put ``compensation`` into effect, as 32-bit floats; what the unit now holds."""
        self.active[triad] = as_float32(compensation)
        self.writes += 1
        return self.active[triad]

    def save(self) -> None:
        """The values in effect become those of the next power-up."""
        self.saved = dict(self.active)

    def power_cycle(self) -> None:
        """The unit restarts with the saved values."""
        self.active = dict(self.saved)

    def apply(self, block: SampleBlock) -> SampleBlock:
        """The block as the unit sends it: each triad corrected by its values in effect."""
        accel, gyro = self.active["accel"], self.active["gyro"]
        if accel.is_identity() and gyro.is_identity():
            return block
        return dataclasses.replace(
            block,
            specific_force=accel.apply(block.specific_force),
            angular_rate=gyro.apply(block.angular_rate),
        )


def as_float32(compensation: Compensation) -> Compensation:
    """The compensation with every value rounded to a 32-bit float."""
    return Compensation.of_values(compensation.values.astype(np.float32))
