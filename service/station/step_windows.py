"""Taking one step's windows: every slot's IMU samples over the dwell, beside the table.

Once the step's motion is complete, the table is read at every poll while the
IMUs stream; each slot's window begins ``settle`` (static) or ``spin_up``
(rate) after that instant on the IMU's own sample clock and lasts the dwell.
Each slot's samples are then reduced to its window record against the table
readings, in a worker thread. A window that an IMU link fault cut raises
:class:`WindowCut`, one that holds fewer than ``MIN_COVERAGE`` of its samples
:class:`ShortWindow`: the sequencer takes it again (and at its last try keeps a
short one, whose fewer samples its sigmas already account for).
"""

from __future__ import annotations

import asyncio
import dataclasses
import time
from collections.abc import Awaitable, Callable

import numpy as np

from turncal.drivers.imu import ImuTimeout
from turncal.drivers.turntable import AxesReading, InterlockFault, TableStatus, Turntable
from turncal.service.calibration.records import WindowKind, WindowRecord
from turncal.service.calibration.windows import TableTrack, WindowHeader, reduce_on_arrivals
from turncal.service.plans.profiles import StaticStep, Step
from turncal.service.station.imu_readers import ImuReaders
from turncal.service.station.run_control import Progress, SlotSetup
from turncal.service.station.streams import SlotStream

MIN_COVERAGE = 0.5
"""Fewest samples a window may hold, as a fraction of its length times the output
rate, before it is taken again (a gap alone does not spoil a window's reference)."""
MIN_READINGS = 3
"""Table readings a window waits for, however soon its samples are in: a slow link (a
loaded host, drives read one after another at a high simulation speed) can take longer
to read the table once than the IMUs take to fill the window. The table holds its
position or rate until the next step's command, so a reading after the window's end
still describes it."""
INTERLOCK_POLLS = 10
"""Table readings between two looks at the interlock while a window records."""


class WindowCut(Exception):
    """An IMU link fault cut the window being recorded: it is taken again."""


class ShortWindow(WindowCut):
    """A window holds too few of its samples (a stream that paused, a reader far behind)."""


class StepWindows:
    """Records and reduces the windows of one step for ``slots``.

    ``slots`` is the sequencer's own list: a slot that fails alone leaves it, and
    its window is then not waited for. ``check`` is called at every poll (an abort
    or an IMU fault raises there), ``status`` reads the table's status,
    ``progress`` and ``reading`` are told of each poll; ``window_margin_s`` is how
    much longer than settle and dwell the window may take (host s).
    """

    def __init__(
        self,
        table: Turntable,
        slots: list[SlotSetup],
        readers: ImuReaders,
        check: Callable[[], None],
        status: Callable[[], Awaitable[TableStatus]],
        progress: Callable[[Progress], None],
        reading: Callable[[AxesReading], None] | None,
        poll_interval_s: float,
        window_margin_s: float,
    ) -> None:
        self.table, self.slots, self.readers = table, slots, readers
        self._check, self._status, self._progress = check, status, progress
        self._reading = reading
        self.poll_interval_s, self.window_margin_s = poll_interval_s, window_margin_s

    async def take(
        self,
        step: Step,
        progress: Progress,
        header: Callable[[int], WindowHeader],
        min_coverage: float,
    ) -> dict[int, WindowRecord]:
        """The step's window of every slot; ``header(slot)`` names each record; a window
        with fewer than ``min_coverage`` of its samples raises ShortWindow."""
        settle = step.settle_s if isinstance(step, StaticStep) else step.spin_up_s
        targets, readings = await self._record(settle, step.dwell_s, progress)
        streams = dict(self.readers.streams)  # the window's samples, whatever comes next
        track = TableTrack(
            host_time_s=np.array([r.times_s() for r in readings]),
            position_deg=np.array([r.position_deg for r in readings]),
            rate_deg_s=np.array([r.rate_deg_s for r in readings]),
            round_trip_s=np.array([r.round_trip_s for r in readings]),
        )
        kind: WindowKind = "static" if isinstance(step, StaticStep) else "rate"
        return {
            setup.slot: await self._reduce(
                setup,
                streams[setup.slot],
                kind,
                targets[setup.slot],
                track,
                header(setup.slot),
                min_coverage,
            )
            for setup in list(self.slots)
        }

    async def _record(
        self, settle_s: float, dwell_s: float, progress: Progress
    ) -> tuple[dict[int, tuple[float, float]], list[AxesReading]]:
        """Poll the table until every slot's window is complete: each slot's (start, end)
        on its sample clock, and the table readings."""
        complete_host = time.monotonic()
        targets: dict[int, tuple[float, float]] = {}
        readings: list[AxesReading] = []
        deadline = complete_host + settle_s + dwell_s + self.window_margin_s
        self.readers.cut.clear()
        while True:
            self._check()
            if cut := self.readers.interrupted():
                raise WindowCut(f"IMU link of slots {cut}")
            reading = await self.table.read_axes()
            readings.append(reading)
            if self._reading is not None:
                self._reading(reading)
            if len(readings) % INTERLOCK_POLLS == 0 and (await self._status()).interlock_fault:
                raise InterlockFault("interlock fault during a window")
            for setup in self.slots:
                if setup.slot not in targets:
                    first = self.readers.streams[setup.slot].sample_time_at(complete_host)
                    if first is not None:
                        targets[setup.slot] = (first + settle_s, first + settle_s + dwell_s)
            fractions = [
                ((self.readers.streams[s.slot].latest_sample_time or start) - start) / dwell_s
                for s in self.slots
                if s.slot in targets
                for start in [targets[s.slot][0]]
            ]
            complete = all(s.slot in targets for s in self.slots) and min(fractions) >= 1.0
            if complete and len(readings) >= MIN_READINGS:
                if (await self._status()).interlock_fault:  # however few polls the window had
                    raise InterlockFault("interlock fault during a window")
                break
            fraction = float(np.clip(min(fractions, default=0.0), 0.0, 1.0))
            self._progress(
                Progress(progress.profile, progress.step, progress.steps, "recording", fraction)
            )
            if time.monotonic() > deadline:
                missing = [s.slot for s in self.slots if s.slot not in targets] or list(targets)
                waited = deadline - complete_host
                raise ImuTimeout(f"window on slots {missing} not complete within {waited:.1f} s")
            await asyncio.sleep(self.poll_interval_s)
        if cut := self.readers.interrupted():  # a reconnect since the last poll
            raise WindowCut(f"IMU link of slots {cut}")
        return targets, readings

    async def _reduce(
        self,
        setup: SlotSetup,
        stream: SlotStream,
        kind: WindowKind,
        target: tuple[float, float],
        track: TableTrack,
        header: WindowHeader,
        min_coverage: float,
    ) -> WindowRecord:
        start, end = target
        sliced = stream.window(start, end)
        expected = (end - start) * setup.rate_hz
        if len(sliced.samples.sample_time_s) < min_coverage * expected:
            raise ShortWindow(
                f"slot {setup.slot}: {len(sliced.samples.sample_time_s)} of about "
                f"{expected:.0f} samples in the window"
            )
        header = dataclasses.replace(
            header, rejected_frames=sliced.rejected_frames, lost_samples=sliced.lost_samples
        )
        arrivals = stream.arrivals(start, end)
        # In a worker thread: the IMU streams and the table keep being read meanwhile.
        record = await asyncio.to_thread(
            reduce_on_arrivals, header, kind, sliced.samples, track, arrivals, setup.kinematics
        )
        stream.release_before(start)
        return record
