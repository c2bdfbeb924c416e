"""The simulated bench: sim clock, 3-axis table, IMU slots, faults, in-process adapters.

Sim time runs ``speed`` times faster than ``time.monotonic()`` and starts at
0 when the bench is made. The table's axes work in encoder degrees (axis
order outer, middle, inner); the geometry maps them to true gimbal angles,
which drive the IMU physics. ``SimTurntable`` and ``SimImuLink`` implement
the ``drivers.turntable.Turntable`` and ``drivers.imu.Imu`` protocols
directly on the bench (no wire protocol); host times are ``time.monotonic()``.
"""

from __future__ import annotations

import asyncio
import math
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import NDArray

from turncal.drivers.imu.base import ImuError, ImuInfo, ImuTimeout, SampleBlock
from turncal.drivers.sim.axis import AxisLimits, SimAxis, quantise
from turncal.drivers.sim.imu_model import (
    FloatArray,
    ImuSimulator,
    ImuTruth,
    SimGeometry,
    Site,
    parameter_truth,
)
from turncal.drivers.sim.thermal import ThermalChamber, ThermalConstants
from turncal.drivers.sim.thermal_truth import thermal_coefficients
from turncal.drivers.sim.truth import UnitTruth
from turncal.drivers.turntable.base import (
    AXES,
    AxesReading,
    CommandRejected,
    InterlockFault,
    TableStatus,
    TurntableError,
    TurntableTimeout,
)

DEFAULT_LIMITS = AxisLimits(rate_max_deg_s=500.0, accel_max_deg_s2=300.0)
"""Continuous axis, 500 deg/s, 300 deg/s^2."""

DEFAULT_RATE_HZ = 100.0
"""A slot's output rate (Hz) unless the bench is given one."""

DriveDemand = Literal["position", "rate"]
"""What a per-axis drive demands of its axis."""

MAX_BLOCK_S = 2.0
"""Longest stretch of samples (s, IMU clock) returned by one ``read_block``."""
MAX_LATE_S = 10.0
"""Sample-clock seconds a unit's samples may fall behind (its process short of CPU)
before all but the last ``MAX_BLOCK_S`` of them are dropped: a unit sends each
sample when it is taken, and a link drops what it cannot carry."""


class SimClock:
    """Sim time (s) = ``speed`` x wall time elapsed since the clock was made."""

    def __init__(self, speed: float) -> None:
        if not (math.isfinite(speed) and speed > 0.0):
            raise ValueError(f"speed must be positive, got {speed}")
        self.speed = speed
        self._t0 = time.monotonic()

    def now(self) -> float:
        """Current sim time (s)."""
        return self.speed * (time.monotonic() - self._t0)

    def wall_s(self, sim_s: float) -> float:
        """Wall seconds that ``sim_s`` sim seconds take."""
        return sim_s / self.speed


@dataclass(frozen=True)
class TableCommand:
    """A command the table received: sim time (s), name, arguments, whether it was obeyed."""

    sim_time_s: float
    name: str
    args: tuple[float, ...]
    accepted: bool


class SimBench:
    """The table, its interlock and link, and the IMUs in their fixture slots.

    ``limits`` per axis (outer, middle, inner; default continuous, 500 deg/s,
    300 deg/s^2), ``imus`` by slot, ``speed`` = sim s per wall s, ``rate_hz``
    per slot (default 100 Hz). Each unit's noise comes from its own generator,
    seeded by ``(seed, slot)``. The table starts at rest at zero, interlock open.
    """

    def __init__(
        self,
        site: Site,
        geometry: SimGeometry | None = None,
        limits: Sequence[AxisLimits] | None = None,
        imus: Mapping[int, ImuTruth] | None = None,
        speed: float = 100.0,
        rate_hz: Mapping[int, float] | None = None,
        seed: int = 0,
        chamber: ThermalConstants | None = None,
    ) -> None:
        axis_limits = tuple(limits) if limits is not None else (DEFAULT_LIMITS,) * 3
        if len(axis_limits) != 3:
            raise ValueError("limits: one AxisLimits per axis (outer, middle, inner)")
        self.site = site
        self.geometry = geometry or SimGeometry()
        self.clock = SimClock(speed)
        self.axes = (SimAxis(axis_limits[0]), SimAxis(axis_limits[1]), SimAxis(axis_limits[2]))
        self.commands: list[TableCommand] = []
        self._truths = dict(imus or {})
        if any(slot < 0 for slot in self._truths):
            raise ValueError("slot numbers must be non-negative")
        self._rate_hz = {slot: (rate_hz or {}).get(slot, DEFAULT_RATE_HZ) for slot in self._truths}
        self.chamber = (
            None if chamber is None else ThermalChamber(chamber, self.slots, self.clock.now())
        )
        """The chamber around the table when the bench has one: it sets each unit's
        temperature (and so its bias, through the bias temperature coefficients)."""
        self._units = {
            slot: ImuSimulator(
                truth,
                site,
                self.geometry,
                np.random.default_rng([seed, slot]),
                self._unit_temperature(slot),
            )
            for slot, truth in self._truths.items()
        }
        self._links: dict[int, SimImuLink] = {}
        self._interlock_closed = False
        self._fault_latched = False
        self._fault_cause = False
        self._link_up = True

    def _unit_temperature(self, slot: int) -> Callable[[FloatArray], FloatArray] | None:
        chamber = self.chamber
        if chamber is None:
            return None
        return lambda times: chamber.unit_temperature(slot, times)

    # ---------------------------------------------------------------- truth
    def now(self) -> float:
        """Current sim time (s)."""
        return self.clock.now()

    def gimbal_deg(self, t: FloatArray) -> FloatArray:
        """True gimbal angles (deg, (n, 3)) at sim times ``t`` (s, (n,))."""
        encoder = np.stack([axis.evaluate(t).position_deg for axis in self.axes], axis=-1)
        return self.geometry.gimbal_deg(encoder)

    @property
    def slots(self) -> tuple[int, ...]:
        """Occupied fixture slots."""
        return tuple(sorted(self._truths))

    def truth(self, slot: int) -> ImuTruth:
        """True parameters of the IMU in ``slot``."""
        return self._truths[slot]

    def unit_truth(self, slot: int) -> UnitTruth:
        """The truth record of the unit in ``slot`` (walk history on its sample clock)."""
        truth = self._truths[slot]
        times, accel_walk, gyro_walk = self._units[slot].walk_history()
        return UnitTruth(
            truth.serial,
            parameter_truth(truth),
            truth.sample_clock_s(times),
            accel_walk,
            gyro_walk,
            truth.thermal.reference_c,
            thermal_coefficients(truth.thermal),
        )

    def run_truth(
        self, slot: int, window_clock_s: Mapping[str, Sequence[float]]
    ) -> dict[str, float]:
        """The 24 true parameters of ``slot``, each triad's bias averaged over its windows.

        ``window_clock_s`` gives, per triad ("accel", "gyro"), the mean sample
        times (IMU clock, s) of the windows a calibration used.
        """
        return self.unit_truth(slot).at_windows(window_clock_s)

    def rate_hz(self, slot: int) -> float:
        """The slot's configured output rate (Hz), for servers that stream unprompted."""
        return self._rate_hz[slot]

    # ------------------------------------------------------------- adapters
    def turntable(self, timeout_s: float = 1.0) -> SimTurntable:
        """A new in-process turntable connection (every connection drives the one table)."""
        return SimTurntable(self, timeout_s)

    def imu(self, slot: int) -> SimImuLink:
        """The link to the IMU in ``slot`` (one per slot, like its serial port)."""
        if slot not in self._truths:
            raise KeyError(f"no IMU in slot {slot}")
        return self._links.setdefault(slot, SimImuLink(self, slot))

    # ------------------------------------------------------ per-axis drives
    def drive_command(self, axis: int, kind: DriveDemand, value: float) -> float:
        """One drive's demand on ``axis`` (0 outer, 1 middle, 2 inner): deg or deg/s.

        Per-axis drives share no interlock command: each drive simulator keeps
        its own enable state and calls this only when enabled. A latched
        interlock fault (the safe-torque-off string) refuses every demand.
        Returns the sim time (s) the demand took effect; raises
        ``InterlockFault`` or ``CommandRejected`` (naming the axis and limit).
        """
        target = self.axes[axis]
        t = self.now()
        name = f"drive_{kind}"
        problem = (
            target.limits.position_problem(value)
            if kind == "position"
            else target.limits.rate_problem(value)
        )
        if self._fault_latched:
            self._record(t, name, (axis, value), accepted=False)
            raise InterlockFault("interlock fault latched: reset the drive fault first")
        if problem is not None:
            self._record(t, name, (axis, value), accepted=False)
            raise CommandRejected(f"{name} {AXES[axis]} {value}", problem)
        self._record(t, name, (axis, value), accepted=True)
        if kind == "position":
            target.command_position(t, value)
        else:
            target.command_rate(t, value)
        return t

    def drive_stop(self, axis: int) -> None:
        """Ramp ``axis`` to rest at its acceleration limit (a drive's stop or disable)."""
        t = self.now()
        self._record(t, "drive_stop", (axis,), accepted=True)
        self.axes[axis].stop(t)

    def drive_reading(self, axis: int, at_s: float | None = None) -> tuple[float, float, bool]:
        """``axis`` at sim time ``at_s`` (default now): encoder angle (deg, wrapped to
        [0, 360) if continuous), readback rate (deg/s), whether its last profile is
        complete. Drives sampling at one instant (a CANopen SYNC) pass the same ``at_s``."""
        target = self.axes[axis]
        t = self.now() if at_s is None else at_s
        return (
            _encoder_reading(target, t),
            target.readback_rate_deg_s(t),
            target.profile_complete(t),
        )

    @property
    def interlock_fault(self) -> bool:
        """True while the interlock fault is latched (its cause may already be gone)."""
        return self._fault_latched

    def reset_interlock_fault(self) -> bool:
        """Clear the latch if its cause is gone (a drive's fault reset); True when clear."""
        if not self._fault_cause:
            self._fault_latched = False
        return not self._fault_latched

    # --------------------------------------------------------------- faults
    def open_interlock_fault(self) -> None:
        """Break the interlock string (e-stop, door): axes ramp to rest, fault latched."""
        self._stop_all()
        self._fault_cause = True
        self._fault_latched = True

    def clear_interlock_fault(self) -> None:
        """Remove the fault's cause; the latch clears at the next ``close_interlock``."""
        self._fault_cause = False

    def drop_link(self) -> None:
        """The table stops answering: every call times out."""
        self._link_up = False

    def restore_link(self) -> None:
        """The table answers again."""
        self._link_up = True

    # ------------------------------------------------------------- internal
    def _stop_all(self) -> None:
        t = self.now()
        for axis in self.axes:
            axis.stop(t)
        self._interlock_closed = False

    def _record(self, t: float, name: str, args: tuple[float, ...], accepted: bool) -> None:
        self.commands.append(TableCommand(t, name, args, accepted))


def _triple(values: Sequence[float], name: str) -> tuple[float, float, float]:
    if len(values) != 3:
        raise CommandRejected(f"{name} {list(values)}", "needs 3 values (outer, middle, inner)")
    return float(values[0]), float(values[1]), float(values[2])


class SimTurntable:
    """``drivers.turntable.Turntable`` on a ``SimBench``; every call yields like I/O."""

    def __init__(self, bench: SimBench, timeout_s: float = 1.0) -> None:
        self.timeout_s = timeout_s
        self._bench = bench
        self._connected = False

    async def _io(self, *, connecting: bool = False) -> None:
        if not (connecting or self._connected):
            raise TurntableError("turntable link not connected")
        await asyncio.sleep(0)
        if not self._bench._link_up:
            await asyncio.sleep(self.timeout_s)
            raise TurntableTimeout(f"no reply from the table within {self.timeout_s} s")

    async def connect(self) -> None:
        """Open the link (no motion)."""
        await self._io(connecting=True)
        self._connected = True

    async def identify(self) -> str:
        """Controller identification string."""
        await self._io()
        return "turncal,SimTable-3,0,sim-1"

    async def close_interlock(self) -> None:
        """Clear the latched fault (if its cause is gone) and enable the servos."""
        await self._io()
        bench = self._bench
        t = bench.now()
        if bench._fault_cause:
            bench._record(t, "close_interlock", (), accepted=False)
            raise InterlockFault("interlock string still open: clear the fault first")
        bench._fault_latched = False
        bench._interlock_closed = True
        bench._record(t, "close_interlock", (), accepted=True)

    async def open_interlock(self) -> None:
        """Ramp every axis to rest and disable the servos."""
        await self._io()
        self._bench._record(self._bench.now(), "open_interlock", (), accepted=True)
        self._bench._stop_all()

    async def move_to(self, position_deg: Sequence[float]) -> None:
        """Position mode on all axes, the three demands (deg) at one sim instant."""
        demand = _triple(position_deg, "move_to")
        await self._io()
        problems = [
            axis.limits.position_problem(v)
            for axis, v in zip(self._bench.axes, demand, strict=True)
        ]
        t = self._accept("move_to", demand, problems)
        for axis, value in zip(self._bench.axes, demand, strict=True):
            axis.command_position(t, value)

    async def run_at(self, rate_deg_s: Sequence[float]) -> None:
        """Rate mode on all axes, the three demands (deg/s) at one sim instant."""
        demand = _triple(rate_deg_s, "run_at")
        await self._io()
        problems = [
            axis.limits.rate_problem(v) for axis, v in zip(self._bench.axes, demand, strict=True)
        ]
        t = self._accept("run_at", demand, problems)
        for axis, value in zip(self._bench.axes, demand, strict=True):
            axis.command_rate(t, value)

    def _accept(
        self, name: str, demand: tuple[float, float, float], problems: list[str | None]
    ) -> float:
        """Check interlock and limits; record the command; return its sim time (s)."""
        bench = self._bench
        t = bench.now()
        command = f"{name} {list(demand)}"
        try:
            if bench._fault_latched:
                raise InterlockFault("interlock fault latched: clear it, then close the interlock")
            if not bench._interlock_closed:
                raise CommandRejected(command, "interlock open")
            for axis_name, problem in zip(AXES, problems, strict=True):
                if problem is not None:
                    raise CommandRejected(command, f"{axis_name} axis: {problem}")
        except TurntableError:
            bench._record(t, name, demand, accepted=False)
            raise
        bench._record(t, name, demand, accepted=True)
        return t

    async def read_axes(self) -> AxesReading:
        """Encoder positions (deg; continuous axes wrapped to [0, 360)) and rates (deg/s)."""
        before = time.monotonic()
        await self._io()
        t = self._bench.now()
        positions = tuple(_encoder_reading(axis, t) for axis in self._bench.axes)
        rates = tuple(axis.readback_rate_deg_s(t) for axis in self._bench.axes)
        await asyncio.sleep(0)
        after = time.monotonic()
        return AxesReading(
            host_time_s=0.5 * (before + after),
            round_trip_s=after - before,
            position_deg=(positions[0], positions[1], positions[2]),
            rate_deg_s=(rates[0], rates[1], rates[2]),
        )

    async def status(self) -> TableStatus:
        """Interlock state, latched fault, all-profiles-complete and the axis modes."""
        await self._io()
        bench = self._bench
        t = bench.now()
        outer, middle, inner = bench.axes
        return TableStatus(
            interlock_closed=bench._interlock_closed,
            interlock_fault=bench._fault_latched,
            profiles_complete=all(axis.profile_complete(t) for axis in bench.axes),
            mode=(outer.mode, middle.mode, inner.mode),
        )

    async def safe_stop(self) -> None:
        """Every axis ramps to rate 0 (mode off), then the interlock opens."""
        await self._io()
        self._bench._record(self._bench.now(), "safe_stop", (), accepted=True)
        self._bench._stop_all()

    async def close(self) -> None:
        """Close the link; the table keeps doing what it was doing."""
        await asyncio.sleep(0)
        self._connected = False


def _encoder_reading(axis: SimAxis, t: float) -> float:
    """Quantised encoder angle (deg), wrapped into [0, 360) on a continuous axis."""
    reading = axis.encoder_deg(t)
    if not axis.limits.continuous:
        return reading
    wrapped = quantise(reading % 360.0, axis.encoder_resolution_deg)
    return wrapped - 360.0 if wrapped >= 360.0 else wrapped


class SimImuLink:
    """``drivers.imu.Imu`` for one slot: samples on the unit's own clock, made per block."""

    def __init__(self, bench: SimBench, slot: int) -> None:
        self._bench = bench
        self._truth = bench.truth(slot)
        self._unit = bench._units[slot]
        self._connected = False
        self._rate_hz: float | None = None
        self._next_tick = 0

    def _check_connected(self) -> None:
        if not self._connected:
            raise ImuError(f"IMU {self._truth.serial} not connected")

    async def connect(self) -> None:
        """Open the link."""
        await asyncio.sleep(0)
        self._connected = True

    async def identify(self) -> ImuInfo:
        """The unit's serial number and model."""
        self._check_connected()
        await asyncio.sleep(0)
        return ImuInfo(serial=self._truth.serial, model="SimIMU-1", firmware="sim-1")

    async def start(self, rate_hz: float) -> None:
        """Stream from the next tick of the IMU clock at ``rate_hz`` (tick k at k / rate_hz s).

        The IMU clock starts at 0 s: there is no tick before it (counter >= 0).
        """
        self._check_connected()
        if not (math.isfinite(rate_hz) and rate_hz > 0.0):
            raise ImuError(f"invalid output rate {rate_hz} Hz")
        await asyncio.sleep(0)
        clock_now = float(self._truth.sample_clock_s(self._bench.now()))
        self._next_tick = max(math.floor(clock_now * rate_hz) + 1, 0)
        self._rate_hz = rate_hz

    async def read_block(self, timeout_s: float) -> SampleBlock:
        """Every due, undelivered sample (at most 2 s of them); wait for one if none is due.

        Samples more than ``MAX_LATE_S`` overdue are dropped (the counter shows the gap).
        """
        deadline = time.monotonic() + timeout_s
        await asyncio.sleep(0)
        if self.overdue_s() > MAX_LATE_S:
            self.drop_overdue(MAX_BLOCK_S)
        while True:
            rate_hz = self._streaming_rate()
            now = self._bench.now()
            ticks = self._due_ticks(now, rate_hz)
            if ticks.size:
                return self._block(ticks, rate_hz)
            next_due = float(self._truth.true_time_s(self._next_tick / rate_hz))
            remaining = deadline - time.monotonic()
            if remaining <= 0.0:
                raise ImuTimeout(f"IMU {self._truth.serial}: no sample within {timeout_s} s")
            await asyncio.sleep(min(max(self._bench.clock.wall_s(next_due - now), 0.0), remaining))

    async def stop(self) -> None:
        """Stop streaming."""
        await asyncio.sleep(0)
        self._rate_hz = None

    async def close(self) -> None:
        """Stop streaming and close the link."""
        await self.stop()
        self._connected = False

    def _streaming_rate(self) -> float:
        self._check_connected()
        if self._rate_hz is None:
            raise ImuError(f"IMU {self._truth.serial} is not streaming")
        return self._rate_hz

    def overdue_s(self) -> float:
        """Sample-clock seconds since the oldest undelivered sample fell due (0: none due)."""
        if self._rate_hz is None:
            return 0.0
        clock_now = float(self._truth.sample_clock_s(self._bench.now()))
        return max(clock_now - self._next_tick / self._rate_hz, 0.0)

    def drop_overdue(self, keep_s: float) -> int:
        """Skip the undelivered samples that fell due more than ``keep_s`` ago; how many
        (the counter shows the gap)."""
        if self._rate_hz is None:
            return 0
        oldest = float(self._truth.sample_clock_s(self._bench.now())) - keep_s
        skipped = max(math.ceil(oldest * self._rate_hz) - self._next_tick, 0)
        self._next_tick += skipped
        return skipped

    def _due_ticks(self, now: float, rate_hz: float) -> NDArray[np.int64]:
        """Ticks from the next undelivered one whose true instant is <= ``now`` (capped)."""
        last_due = math.floor(float(self._truth.sample_clock_s(now)) * rate_hz)
        cap = max(1, round(MAX_BLOCK_S * rate_hz))
        ticks = np.arange(self._next_tick, min(last_due, self._next_tick + cap - 1) + 1)
        due = np.searchsorted(self._truth.true_time_s(ticks / rate_hz), now, side="right")
        return ticks[:due].astype(np.int64)

    def _block(self, ticks: NDArray[np.int64], rate_hz: float) -> SampleBlock:
        sample_time = ticks / rate_hz
        outputs = self._unit.outputs(
            self._truth.true_time_s(sample_time), self._bench.gimbal_deg, rate_hz
        )
        self._next_tick = int(ticks[-1]) + 1
        return SampleBlock(
            counter=ticks,
            sample_time_s=sample_time,
            host_time_s=np.full(ticks.size, time.monotonic()),
            specific_force=outputs.specific_force,
            angular_rate=outputs.angular_rate,
            temperature_c=outputs.temperature_c,
        )
