"""The turntable contract every driver implements.

Axis order is always (outer, middle, inner). Angles are degrees, rates deg/s,
as at the protocol level. Host times are ``time.monotonic()`` seconds.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal, Protocol, runtime_checkable

AXES: tuple[str, str, str] = ("outer", "middle", "inner")

AxisMode = Literal["position", "rate", "off"]


class TurntableError(Exception):
    """Any failure talking to or commanding the table."""


class TurntableTimeout(TurntableError):
    """The table did not answer, or did not finish a motion, within its timeout."""


class LinkLost(TurntableError):
    """The link to the table closed or failed; reconnecting may bring it back."""


class InterlockFault(TurntableError):
    """The interlock string is open or faulted: the table cannot move."""


class CommandRejected(TurntableError):
    """The controller refused a command (out of limits, bad syntax, wrong mode)."""

    def __init__(self, command: str, reason: str) -> None:
        super().__init__(f"command {command!r} rejected: {reason}")
        self.command = command
        self.reason = reason


class DriveFault(TurntableError):
    """A per-axis drive reports a fault (alarm, EMCY, lost heartbeat).

    ``axis`` is "outer", "middle" or "inner"; ``code`` the drive's own fault code
    when it gave one; the message names the axis, the drive and the reason.
    """

    def __init__(self, axis: str, reason: str, code: int | None = None) -> None:
        suffix = f" (code 0x{code:04X})" if code is not None else ""
        super().__init__(f"{axis} axis drive fault: {reason}{suffix}")
        self.axis = axis
        self.reason = reason
        self.code = code


def demand_triple(values: Sequence[float], name: str) -> tuple[float, float, float]:
    """Three finite floats (outer, middle, inner), or CommandRejected before anything is sent."""
    if len(values) != 3 or not all(math.isfinite(v) for v in values):
        raise CommandRejected(
            f"{name} {list(values)}", "needs 3 finite values (outer, middle, inner)"
        )
    return float(values[0]), float(values[1]), float(values[2])


@dataclass(frozen=True)
class AxesReading:
    """One coherent read of all axes, taken in one control frame.

    ``host_time_s`` is the midpoint between sending the query and receiving
    the reply, on the host's monotonic clock; ``round_trip_s`` is how long
    that took, so a reading delayed in transit can be told apart. Drives read
    one after another give each axis its own midpoint in ``axis_time_s``
    (outer, middle, inner; None when all axes were read in one frame).
    """

    host_time_s: float
    position_deg: tuple[float, float, float]
    rate_deg_s: tuple[float, float, float]
    round_trip_s: float = 0.0
    axis_time_s: tuple[float, float, float] | None = None

    def times_s(self) -> tuple[float, float, float]:
        """Host time (s) of each axis's reading (outer, middle, inner)."""
        return self.axis_time_s or (self.host_time_s,) * 3


@dataclass(frozen=True)
class TableStatus:
    """Controller status: interlock and whether every axis profile is complete."""

    interlock_closed: bool
    interlock_fault: bool
    profiles_complete: bool
    mode: tuple[AxisMode, AxisMode, AxisMode]


@runtime_checkable
class Turntable(Protocol):
    """A 3-axis table. Every method has its own timeout and raises TurntableError."""

    async def connect(self) -> None:
        """Open the link (no motion)."""

    async def identify(self) -> str:
        """Controller identification string."""

    async def close_interlock(self) -> None:
        """Enable the servos on all axes (clears latched faults first)."""

    async def open_interlock(self) -> None:
        """Orderly shutdown of the servos on all axes."""

    async def move_to(self, position_deg: Sequence[float]) -> None:
        """Position mode on all axes, demand all three angles in one control frame."""

    async def run_at(self, rate_deg_s: Sequence[float]) -> None:
        """Rate mode on all axes, demand all three rates in one control frame."""

    async def read_axes(self) -> AxesReading:
        """Positions and rates of all axes from one control frame."""

    async def status(self) -> TableStatus:
        """Interlock state and profile-complete flag."""

    async def safe_stop(self) -> None:
        """Bring every axis to rest (mode off) and open the interlock."""

    async def close(self) -> None:
        """Close the link; does not move the table."""
