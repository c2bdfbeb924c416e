"""Buffers of IMU sample blocks, one per fixture slot, on the IMU's own clock."""

from __future__ import annotations

import bisect
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from turncal.drivers.imu import SampleBlock
from turncal.service.calibration.timing import ClockMap, TimingError, fit_clock
from turncal.service.calibration.windows import WindowSamples

FloatArray = NDArray[np.float64]

CLOCK_CONTEXT_S = 120.0
"""Sample-clock seconds of arrivals before a stretch that its clock map also uses: more
than the longest window (60 s and its spin-up), so that the middle of the span lies in
this earlier time and a reader still behind at the window's end cannot tilt the line."""


EMPTY_BLOCK = SampleBlock(
    counter=np.zeros(0, np.int64),
    sample_time_s=np.zeros(0),
    host_time_s=np.zeros(0),
    specific_force=np.zeros((0, 3)),
    angular_rate=np.zeros((0, 3)),
    temperature_c=np.zeros(0),
)
"""What a window of a stream that has no sample in it is made of."""


@dataclass(frozen=True)
class WindowSlice:
    """The samples of one window with the frame errors counted inside it."""

    samples: WindowSamples
    rejected_frames: int
    lost_samples: int


class SlotStream:
    """The recent blocks received from one IMU, searchable by sample time.

    Blocks older than the last window (less the clock context) are dropped: the
    raw sample file (``raw_file.py``) keeps every block, this only what windows
    and clock maps still need.
    """

    def __init__(self) -> None:
        self._blocks: list[SampleBlock] = []
        self._first_times: list[float] = []

    def add(self, block: SampleBlock) -> None:
        if len(block) == 0:
            if block.rejected_frames or block.lost_samples:
                self._blocks.append(block)
                self._first_times.append(self._first_times[-1] if self._first_times else 0.0)
            return
        self._blocks.append(block)
        self._first_times.append(float(block.sample_time_s[0]))

    @property
    def latest_sample_time(self) -> float | None:
        for block in reversed(self._blocks):
            if len(block):
                return float(block.sample_time_s[-1])
        return None

    def sample_time_at(self, host_time_s: float) -> float | None:
        """The sample-clock time of a host instant, once a later sample has arrived.

        Mapped through the clock fitted to the recent arrivals, so that samples
        still in flight at that instant (link latency, buffering) are not
        mistaken for later ones.
        """
        latest = self.latest_sample_time
        if latest is None or self._blocks[-1].host_time_s[-1] < host_time_s:
            return None
        try:
            mapped = float(self.clock(latest, latest).to_sample_time(np.array([host_time_s]))[0])
        except TimingError:
            return None
        return mapped if mapped <= latest else None

    def _span(self, start_s: float, end_s: float) -> list[SampleBlock]:
        low = max(bisect.bisect_right(self._first_times, start_s) - 1, 0)
        high = bisect.bisect_right(self._first_times, end_s)
        return self._blocks[low:high]

    def window(self, start_s: float, end_s: float) -> WindowSlice:
        """Samples with ``start_s <= sample_time < end_s``."""
        blocks = [b for b in self._span(start_s, end_s) if len(b)] or [EMPTY_BLOCK]
        time = np.concatenate([b.sample_time_s for b in blocks])
        chosen = (time >= start_s) & (time < end_s)
        samples = WindowSamples(
            sample_time_s=time[chosen],
            specific_force=np.concatenate([b.specific_force for b in blocks])[chosen],
            angular_rate=np.concatenate([b.angular_rate for b in blocks])[chosen],
            temperature_c=np.concatenate([b.temperature_c for b in blocks])[chosen],
        )
        inside = self._span(start_s, end_s)
        return WindowSlice(
            samples=samples,
            rejected_frames=sum(b.rejected_frames for b in inside),
            lost_samples=sum(b.lost_samples for b in inside),
        )

    def arrivals(self, start_s: float, end_s: float) -> tuple[FloatArray, FloatArray]:
        """(last sample time, host arrival time) of each block around ``[start_s, end_s]``
        and of those kept from the ``CLOCK_CONTEXT_S`` before it: what a clock map of
        that stretch is fitted to."""
        blocks = [b for b in self._span(start_s - CLOCK_CONTEXT_S, end_s) if len(b)]
        sample = np.array([b.sample_time_s[-1] for b in blocks])
        host = np.array([b.host_time_s[-1] for b in blocks])
        return sample, host

    def clock(self, start_s: float, end_s: float) -> ClockMap:
        """Clock map of the stretch ``[start_s, end_s]`` (see ``arrivals``)."""
        return fit_clock(*self.arrivals(start_s, end_s))

    def release_before(self, sample_time_s: float) -> None:
        """Drop blocks wholly before ``sample_time_s`` less ``CLOCK_CONTEXT_S`` (a later
        clock map still needs those)."""
        cut = sample_time_s - CLOCK_CONTEXT_S
        keep = max(bisect.bisect_right(self._first_times, cut) - 2, 0)
        del self._blocks[:keep]
        del self._first_times[:keep]
