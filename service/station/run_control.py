"""What a running sequence is given and reports: its slots, limits, controls and hooks."""

from __future__ import annotations

import asyncio
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

from turncal.drivers.imu import Imu
from turncal.drivers.turntable import AxesReading, TableStatus
from turncal.service.calibration.records import WindowRecord
from turncal.service.calibration.windows import SlotKinematics


class RunAborted(Exception):
    """The operator asked to abort; the table was brought to a safe stop."""


@dataclass
class RunControl:
    """What the operator can ask of a running sequence, seen at every poll.

    ``interrupt`` stops it like ``abort`` but leaves it resumable (the service
    is shutting down).
    """

    abort: asyncio.Event = field(default_factory=asyncio.Event)
    pause: asyncio.Event = field(default_factory=asyncio.Event)
    resume: asyncio.Event = field(default_factory=asyncio.Event)
    interrupt: asyncio.Event = field(default_factory=asyncio.Event)


@dataclass(frozen=True)
class Progress:
    """Where a run is: step ``step`` (1-based) of ``steps`` overall, and the phase in it."""

    profile: str
    step: int
    steps: int
    phase: str
    window_fraction: float


@dataclass
class RunHooks:
    """Callbacks a run reports through: progress, committed windows, table readings,
    the moments a pause is taken and left, each IMU link's state as the run
    identifies it (``link(slot, None)`` when it answers, else the reason), each
    table-link and IMU-link fault ridden through (``table_link(fault, down_s)``,
    ``imu_link(slot, fault, down_s)``), each slot that fails alone while the
    run goes on (``slot_failed(slot, reason)``), and each soak at a profile's
    chamber temperature once reached (``soaked(summary)``)."""

    progress: Callable[[Progress], None] | None = None
    windows: Callable[[Sequence[WindowRecord]], None] | None = None
    reading: Callable[[AxesReading], None] | None = None
    status: Callable[[TableStatus], None] | None = None
    paused: Callable[[], None] | None = None
    resumed: Callable[[], None] | None = None
    link: Callable[[int, str | None], None] | None = None
    table_link: Callable[[str, float], None] | None = None
    imu_link: Callable[[int, str, float], None] | None = None
    slot_failed: Callable[[int, str], None] | None = None
    soaked: Callable[[dict[str, object]], None] | None = None


@dataclass(frozen=True)
class SlotSetup:
    """One fixture slot as the sequencer drives it: ``link_grace_s`` is how long its IMU
    link may be down (host s) before the run fails."""

    slot: int
    serial: str
    imu: Imu
    rate_hz: float
    kinematics: SlotKinematics
    link_grace_s: float = 10.0


@dataclass
class Timeouts:
    """Host-clock limits (s) on every wait for hardware; ``link_grace_s`` is the table
    link's (each IMU link has its slot's)."""

    command_s: float = 2.0
    imu_block_s: float = 2.0
    motion_margin_s: float = 30.0
    window_margin_s: float = 30.0
    safe_stop_retry_s: float = 10.0
    link_grace_s: float = 10.0
