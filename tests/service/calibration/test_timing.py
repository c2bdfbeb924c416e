"""The clock map: a line under the IMU arrivals that a stalled reader cannot tilt."""

import numpy as np
import pytest

from turncal.service.calibration.timing import TimingError, fit_clock
from turncal.service.station.streams import CLOCK_CONTEXT_S

SPEED = 200.0
"""Sample-clock seconds per host second, as on a simulated bench at 200x."""
PERIOD_S = 0.11
"""Sample-clock seconds between block arrivals (11 samples at 100 Hz)."""


def arrivals(seed: int, stall: bool) -> tuple[np.ndarray, np.ndarray, float]:
    """(last sample time of each block, its host arrival time, true intercept).

    Prompt arrivals come 0.1 to 0.5 ms (host) after their last sample. With
    ``stall`` the reader is held up for 40 ms (8 s of sample clock) a third of the
    way in, and then catches up at twice the stream's rate: every block in
    between arrives late, by up to the whole stall.
    """
    rng = np.random.default_rng(seed)
    sample = np.arange(0.0, 60.0, PERIOD_S) + 1000.0
    intercept = 5000.0 + rng.uniform(0.0, 1.0)
    host = intercept + sample / SPEED + rng.uniform(1e-4, 5e-4, sample.size)
    if stall:
        stalled_at = intercept + sample[sample.size // 3] / SPEED
        resumed = stalled_at + 0.04
        catching_up = resumed + (sample / SPEED - sample[sample.size // 3] / SPEED) / 2.0
        host = np.where(host > stalled_at, np.maximum(host, catching_up), host)
    return sample, host, intercept


@pytest.mark.parametrize("seed", range(3))
def test_prompt_arrivals_give_the_clock(seed: int) -> None:
    sample, host, intercept = arrivals(seed, stall=False)
    clock = fit_clock(sample, host)
    assert clock.slope == pytest.approx(1.0 / SPEED, rel=1e-4)
    # Mapped to the sample clock, host instants are off by at most the arrivals' latency.
    truth = (host - intercept) * SPEED
    error = clock.to_sample_time(host) - truth
    assert np.all(np.abs(error) < 2e-4 * SPEED), np.abs(error).max()


@pytest.mark.parametrize("seed", range(3))
def test_a_stalled_reader_does_not_tilt_the_clock(seed: int) -> None:
    """A least-squares line through these arrivals is about a second of sample clock off
    at the end of the span (the clock map before this one was); the lower envelope runs
    through the prompt arrivals on either side of the stall and stays within their
    latency (0.1 s of sample clock)."""
    sample, host, intercept = arrivals(seed, stall=True)
    late = (host - intercept) * SPEED - sample
    assert late.max() > 5.0  # seconds of sample clock: the stall is there
    clock = fit_clock(sample, host)
    instants = intercept + np.array([sample[0], sample[-1]]) / SPEED
    error = clock.to_sample_time(instants) - (instants - intercept) * SPEED
    assert np.all(np.abs(error) < 5e-4 * SPEED), error


@pytest.mark.parametrize("seed", range(3))
def test_a_reader_still_behind_at_the_end_needs_the_context_before_the_window(
    seed: int,
) -> None:
    """The reader falls 10 ms behind 30 % into a 63 s window and never catches up. The
    window's arrivals alone give a tilted line (its middle is in the late stretch); with
    the CLOCK_CONTEXT_S of prompt arrivals before it, the line holds."""
    rng = np.random.default_rng(seed)
    window_start = CLOCK_CONTEXT_S
    sample = np.arange(0.0, window_start + 63.0, PERIOD_S)
    intercept = 7000.0
    host = intercept + sample / SPEED + rng.uniform(1e-4, 5e-4, sample.size)
    host[sample > window_start + 0.3 * 63.0] += 0.010
    end = intercept + sample[-1] / SPEED  # a host instant at the window's end

    def error_at_end(first: int) -> float:
        clock = fit_clock(sample[first:], host[first:])
        return float(clock.to_sample_time(np.array([end]))[0] - sample[-1])

    window_only = int(np.searchsorted(sample, window_start))
    assert abs(error_at_end(window_only)) > 0.5  # seconds of sample clock
    assert abs(error_at_end(0)) < 5e-4 * SPEED


def test_many_arrivals_are_binned_without_moving_the_line() -> None:
    """20,000 arrivals (one sample per block, 100 Hz, 200 s): the programme sees one per
    bin, and the line is the one under every arrival to within a microsecond."""
    rng = np.random.default_rng(4)
    sample = np.arange(20_000) / 100.0
    host = 300.0 + sample * (1 + 2e-5) + rng.exponential(2e-4, sample.size)
    clock = fit_clock(sample, host)
    gaps = host - (clock.intercept_s + clock.slope * sample)
    assert gaps.min() > -1e-6
    assert np.sort(gaps)[1] < 1e-6  # it touches the envelope (two arrivals, up to binning)


def test_too_few_arrivals_are_refused() -> None:
    with pytest.raises(TimingError, match="spanning some sample time"):
        fit_clock(np.array([1.0]), np.array([2.0]))
    with pytest.raises(TimingError, match="spanning some sample time"):
        fit_clock(np.array([1.0, 1.0]), np.array([2.0, 3.0]))


def test_host_time_going_back_is_refused() -> None:
    with pytest.raises(TimingError, match="does not advance"):
        fit_clock(np.array([1.0, 2.0, 3.0]), np.array([3.0, 2.0, 1.0]))
