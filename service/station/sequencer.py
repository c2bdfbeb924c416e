"""The sequencer: step the table through a plan and commit one window per slot and step.

Every completed window is a checkpoint: it is committed to the store before
the next step starts. A pause is taken at the next checkpoint, with the table
brought to rest; abort and every fault end in a safe stop of the table.
Settle and dwell are counted on each IMU's own sample clock.

A transient fault of the table link (no reply in time, the connection lost)
is ridden through (``recovery.py``): the link is reconnected within
``link_grace_s`` while the table goes on with its own motion, the step's motion
is commanded again (every command is absolute, so repeating it is harmless)
and its window is taken again. An IMU link that stalls or drops is reconnected
the same way by its reader, the unit's serial checked again, and the window it
cut is taken again once it streams; so is a window holding too few of its
samples (``step_windows.py``). An IMU that comes back as another unit fails its
slot alone: the run goes on with the others (and fails when none is left). A
fault that is not transient (the interlock, a drive alarm, a refused command),
a link down beyond its grace period, or more than ``RECOVERIES_PER_STEP``
recoveries in one step end the run in a safe stop.

A profile with a chamber temperature first brings the table to rest, gives the
chamber its set point and waits for every unit's soak (``soak.py``); a soak
that does not settle in time is a chamber fault (the chamber is made safe too).
"""

from __future__ import annotations

import asyncio
import contextlib
import dataclasses
import time
from collections.abc import Sequence
from dataclasses import dataclass, field

from turncal.drivers.imu import ImuError
from turncal.drivers.turntable import InterlockFault, TableStatus, Turntable, TurntableError
from turncal.service.calibration.records import WindowRecord
from turncal.service.calibration.windows import WindowHeader, WindowQualityError
from turncal.service.plans.acceptance import CheckedPlan
from turncal.service.plans.profiles import Profile, StaticStep, Step
from turncal.service.station.chamber_watch import ChamberFault, ChamberWatch
from turncal.service.station.imu_readers import ImuReaders
from turncal.service.station.raw_file import RawWriter
from turncal.service.station.recovery import TRANSIENT_TABLE_FAULTS, reconnect_table
from turncal.service.station.run_control import (
    Progress,
    RunAborted,
    RunControl,
    RunHooks,
    SlotSetup,
    Timeouts,
)
from turncal.service.station.soak import Soaker, SoakTimeout
from turncal.service.station.step_windows import MIN_COVERAGE, ShortWindow, StepWindows, WindowCut
from turncal.service.store import Store

RECOVERIES_PER_STEP = 3
"""Recoveries (table link, cut windows) one step may use before the run fails."""


class MotionIncomplete(TurntableError):
    """The table answered, but its motion did not complete in the time the plan allows."""


@dataclass
class RunStats:
    """Figures the benchmark and the run result report (the samples read: ``readers``)."""

    dwell_s: float = 0.0
    windows: int = 0
    retried_windows: int = 0
    link_recoveries: int = 0
    started_host_s: float = field(default_factory=time.monotonic)


class Sequencer:
    """Runs profiles on one table for a set of slots, committing each window to ``store``."""

    def __init__(
        self,
        table: Turntable,
        slots: Sequence[SlotSetup],
        store: Store,
        run_id: int,
        poll_interval_s: float = 0.01,
        timeouts: Timeouts | None = None,
        raw: RawWriter | None = None,
        hooks: RunHooks | None = None,
        control: RunControl | None = None,
        chamber: ChamberWatch | None = None,
    ) -> None:
        self.table = table
        self.chamber = chamber
        self.slots = list(slots)
        self.store = store
        self.run_id = run_id
        self.poll_interval_s = poll_interval_s
        self.timeouts = timeouts or Timeouts()
        self.hooks = hooks or RunHooks()
        self.raw = raw
        self.stats = RunStats()
        self.control = control or RunControl()
        self.readers = ImuReaders(
            self.slots, raw, self.timeouts.imu_block_s, self.timeouts.command_s, self._imu_recovered
        )
        self.step_windows = StepWindows(
            table,
            self.slots,
            self.readers,
            self._check,
            self._status,
            self._progress,
            self.hooks.reading,
            poll_interval_s,
            self.timeouts.window_margin_s,
        )
        self._sequence = 0
        self.safe_stop_failure: str | None = None

    def request_abort(self) -> None:
        """Ask the run to stop at the next poll; the table is then safely stopped."""
        self.control.abort.set()

    async def _status(self) -> TableStatus:
        status = await self.table.status()
        if self.hooks.status is not None:
            self.hooks.status(status)
        return status

    def _progress(self, progress: Progress) -> None:
        if self.hooks.progress is not None:
            self.hooks.progress(progress)

    def _imu_recovered(self, slot: int, fault: str, down_s: float) -> None:
        self.stats.link_recoveries += 1
        if self.hooks.imu_link is not None:
            self.hooks.imu_link(slot, fault, down_s)

    async def _imu_back(self) -> None:
        """Wait while an IMU link is being reconnected (its reader bounds the wait)."""
        while self.readers.down:
            self._check()
            await asyncio.sleep(self.poll_interval_s)

    def _check(self) -> None:
        if self.control.abort.is_set() or self.control.interrupt.is_set():
            raise RunAborted("aborted by request")
        if self.readers.error is not None:
            raise self.readers.error
        if self.chamber is not None and self.chamber.error is not None:
            raise self.chamber.error
        for setup in [s for s in self.slots if s.slot in self.readers.failed]:
            reason = f"slot {setup.slot}: {self.readers.failed[setup.slot]}"
            if len(self.slots) == 1:
                raise ImuError(reason)
            self.slots.remove(setup)  # the run goes on without it; its windows stay
            if self.hooks.slot_failed is not None:
                self.hooks.slot_failed(setup.slot, reason)

    async def _wait_motion(self, timeout_s: float) -> None:
        deadline = time.monotonic() + timeout_s
        await asyncio.sleep(self.poll_interval_s)
        while True:
            self._check()
            status = await self._status()
            if status.interlock_fault:
                raise InterlockFault("interlock fault while moving")
            if status.profiles_complete:
                return
            if time.monotonic() > deadline:
                raise MotionIncomplete(f"motion not complete within {timeout_s:.1f} s")
            await asyncio.sleep(self.poll_interval_s)

    async def _step(self, step: Step, progress: Progress, motion_timeout_s: float) -> None:
        recoveries = 0
        while True:
            try:
                await self._move(step, progress, motion_timeout_s)
                # The last try keeps a short window rather than fail the run over it.
                coverage = MIN_COVERAGE if recoveries < RECOVERIES_PER_STEP else 0.0
                records = await self._record_checked(step, progress, coverage)
                break
            except TRANSIENT_TABLE_FAULTS as error:
                recoveries += 1
                if recoveries > RECOVERIES_PER_STEP:
                    raise type(error)(
                        f"{error} (after {RECOVERIES_PER_STEP} recoveries in step {progress.step})"
                    ) from error
                down_s = await reconnect_table(
                    self.table,
                    error,
                    self.timeouts.link_grace_s,
                    self.timeouts.command_s,
                    self._check,
                    self.hooks.status,
                )
                self.stats.link_recoveries += 1
                if self.hooks.table_link is not None:
                    self.hooks.table_link(str(error), down_s)
            except ShortWindow:
                recoveries += 1
                self.stats.retried_windows += 1
            except WindowCut as cut:
                recoveries += 1
                if recoveries > RECOVERIES_PER_STEP:
                    raise ImuError(
                        f"{cut} cut step {progress.step} more than {RECOVERIES_PER_STEP} times"
                    ) from None
                await self._imu_back()
                self._check()  # a slot whose IMU came back as another unit leaves here
        committed = list(records.values())
        if self.raw is not None:  # the samples on disk before the windows made of them
            await asyncio.to_thread(self.raw.sync)  # an fsync must not stall the readers
        window_ids = self.store.add_windows(committed)
        if self.hooks.windows is not None:
            self.hooks.windows(
                [dataclasses.replace(r, id=i) for r, i in zip(committed, window_ids, strict=True)]
            )
        self._sequence += 1
        self.stats.windows += 1
        self.stats.dwell_s += step.dwell_s

    async def _move(self, step: Step, progress: Progress, motion_timeout_s: float) -> None:
        """Command the step's motion and wait until it is complete (or at its rates)."""
        self._progress(Progress(progress.profile, progress.step, progress.steps, "moving", 0.0))
        if isinstance(step, StaticStep):
            await self.table.move_to(step.angles_deg)
            await self._wait_motion(motion_timeout_s)
        else:
            await self.table.run_at((0.0, 0.0, 0.0))
            await self._wait_motion(motion_timeout_s)
            await self.table.move_to(step.start_deg)
            await self._wait_motion(motion_timeout_s)
            await self.table.run_at(step.rates_deg_s)
            await self._wait_motion(motion_timeout_s)

    async def _record_checked(
        self, step: Step, progress: Progress, min_coverage: float
    ) -> dict[int, WindowRecord]:
        """The step's windows, recorded once more when a window fails its quality checks."""

        def header(slot: int) -> WindowHeader:
            return WindowHeader(self.run_id, slot, self._sequence, progress.profile, progress.step)

        try:
            return await self.step_windows.take(step, progress, header, min_coverage)
        except WindowQualityError:
            self.stats.retried_windows += 1
        try:
            return await self.step_windows.take(step, progress, header, min_coverage)
        except WindowQualityError as error:
            raise WindowQualityError(f"step {progress.step}, second try: {error}") from None

    async def _hold(self, progress: Progress) -> None:
        """A pause at a checkpoint: bring the table to rest and wait for resume or abort."""
        self._progress(Progress(progress.profile, progress.step, progress.steps, "paused", 1.0))
        await self.table.run_at((0.0, 0.0, 0.0))
        await self._wait_motion(self.timeouts.motion_margin_s)
        if not self.control.pause.is_set():
            return  # the pause was cancelled while the table came to rest
        if self.hooks.paused is not None:
            self.hooks.paused()
        while not self.control.resume.is_set():
            self._check()
            await asyncio.sleep(self.poll_interval_s)
        self.control.pause.clear()
        self.control.resume.clear()
        if self.hooks.resumed is not None:
            self.hooks.resumed()

    async def _soak(self, profile: Profile, at: Progress) -> None:
        """The table at rest, the chamber at the profile's set point, every unit soaked."""
        temperature, watch = profile.temperature, self.chamber
        if temperature is None:
            return
        if watch is None:
            raise ChamberFault(f"profile {profile.name} needs a chamber: the station has none")
        await self.table.run_at((0.0, 0.0, 0.0))
        await self._wait_motion(self.timeouts.motion_margin_s)

        def progress(fraction: float) -> None:
            self._progress(Progress(at.profile, at.step, at.steps, "soaking", fraction))

        progress(0.0)
        soaker = Soaker(
            watch.chamber,
            self.readers.streams,
            self._check,
            progress,
            max(self.poll_interval_s, 0.05),
            self.timeouts.command_s,
        )
        try:
            summary = await soaker.soak(temperature)
        except SoakTimeout as error:
            watch.error = ChamberFault(str(error))
            raise watch.error from None
        if self.hooks.soaked is not None:
            self.hooks.soaked({"profile": profile.name, **summary})

    async def run(self, plan: CheckedPlan, skip_steps: int = 0) -> None:
        """Run every step of the plan; each step's predicted time bounds its motion (s).

        The first ``skip_steps`` steps are taken as done (a resumed run: their
        windows are committed). On any failure the table is safely stopped and
        the exception re-raised.
        """
        total = plan.steps
        self._sequence = skip_steps
        try:
            if self.chamber is not None:  # a chamber in fault refuses the run before it moves
                await self.chamber.start()
            await self.table.close_interlock()
            await self.readers.start()
            number = 0
            for profile, timeouts in zip(plan.profiles, plan.step_durations_s, strict=True):
                soaked = profile.temperature is None
                for step, timeout in zip(profile.steps, timeouts, strict=True):
                    number += 1
                    if number <= skip_steps:
                        continue
                    if not soaked:  # also when a resumed run starts inside the profile
                        await self._soak(profile, Progress(profile.name, number, total, "", 0.0))
                        soaked = True
                    progress = Progress(profile.name, number, total, "moving", 0.0)
                    await self._step(step, progress, timeout + self.timeouts.motion_margin_s)
                    if self.control.pause.is_set() and number < total:
                        await self._hold(progress)
            await self.table.run_at((0.0, 0.0, 0.0))
            await self._wait_motion(self.timeouts.motion_margin_s)
        finally:
            await self.readers.stop()
            if self.chamber is not None:
                await self.chamber.stop()
            await self._safe_stop()

    async def _safe_stop(self) -> None:
        """Stop the table, then the IMU streams (whatever an IMU link does); a chamber in
        fault stops conditioning."""
        try:
            await self._stop_table()
            watch = self.chamber
            if watch is not None and watch.error is not None:
                problem = await watch.safe_state()
                if problem is not None:
                    self.safe_stop_failure = "; ".join(
                        p for p in (self.safe_stop_failure, problem) if p
                    )
        finally:
            for setup in self.slots:
                with contextlib.suppress(Exception):  # the table is what must stop
                    await asyncio.wait_for(setup.imu.stop(), self.timeouts.command_s)

    async def _stop_table(self) -> None:
        """Stop every axis and open the interlock, reconnecting while the link is down.

        Retries for ``safe_stop_retry_s``; a stop that never got through is
        kept in ``safe_stop_failure`` for the run's reason.
        """
        deadline = time.monotonic() + self.timeouts.safe_stop_retry_s
        while True:
            try:
                await asyncio.wait_for(self.table.safe_stop(), self.timeouts.command_s * 5)
                return
            except (TurntableError, TimeoutError) as error:
                if time.monotonic() > deadline:
                    self.safe_stop_failure = f"safe stop failed: {error or type(error).__name__}"
                    return
            await asyncio.sleep(min(0.5, self.timeouts.safe_stop_retry_s / 4))
            with contextlib.suppress(TurntableError, TimeoutError):
                await self.table.close()
                left_s = max(self.timeouts.command_s, deadline - time.monotonic())
                await asyncio.wait_for(self.table.connect(), left_s)
