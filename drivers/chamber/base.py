"""The temperature chamber contract every driver implements.

Temperatures are degrees Celsius, ramp rates degC per minute. The chamber
conditions its air; what the units on the table feel lags behind it.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol, runtime_checkable


class ChamberError(Exception):
    """Any failure talking to or commanding the chamber."""


class ChamberTimeout(ChamberError):
    """The chamber did not answer within its timeout."""


@dataclass(frozen=True)
class ChamberInfo:
    """Identity of the controller: maker and model, serial number, firmware."""

    model: str
    serial: str
    firmware: str = ""


@dataclass(frozen=True)
class ChamberState:
    """One reading of the controller: the air's temperature (process value), the set
    point, the ramp rate (None: no ramp, the set point applies at once), whether the
    chamber conditions (its output on) and whether its sensor input is in error."""

    temperature_c: float
    setpoint_c: float
    ramp_c_per_min: float | None
    conditioning: bool
    input_error: bool


@runtime_checkable
class Chamber(Protocol):
    """A temperature chamber; every method has its own timeout and raises ChamberError."""

    async def connect(self) -> None:
        """Open the link and put the controller in the units and modes the driver uses."""

    async def identify(self) -> ChamberInfo:
        """The controller's identity."""

    async def state(self) -> ChamberState:
        """Read process value, set point, ramp, output and input state."""

    async def set_temperature(self, setpoint_c: float, ramp_c_per_min: float | None) -> None:
        """Condition the air toward ``setpoint_c``, ramping at ``ramp_c_per_min`` (None: at
        once); the controller's read-back must agree."""

    async def safe_state(self) -> None:
        """Stop conditioning (no ramp, output off): the air drifts back to ambient. What a
        fault asks for: a chamber whose sensor failed must not go on heating or cooling."""

    async def close(self) -> None:
        """Close the link (the chamber keeps conditioning as it was told)."""
