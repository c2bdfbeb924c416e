"""Putting the turntable and an IMU on one clock: pure numpy.

The IMU's own sample clock is the time base of a window. Turntable readings
carry host monotonic times; a :class:`ClockMap` fitted to the host arrival
times of IMU frames maps them onto the sample clock. What the clocks cannot
see (filter delay, link latency, scheduling) is estimated from the data: the
measured rates are fitted against the kinematic prediction with a common time
shift, a clock-rate error and a small phase per axis (:func:`estimate_time_base`).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.optimize import linprog

FloatArray = NDArray[np.float64]


MAX_SHIFT_STEP_DEG = 10.0
"""Largest change, in one Gauss-Newton step, of where the trajectory puts any axis
at any sample of the window (deg): the predicted rates are close to linear in the
angles over that much. A step beyond it is shortened along its own direction, so
that a move along which the trajectory does not change (a common offset traded
for phases of every axis) is never cut, which clipping each parameter did: the
fit then crawled instead of converging."""


class TimingError(ValueError):
    """Too little data to relate the clocks."""


class TimeBaseError(ValueError):
    """The measured rates settle on no time base: the fit did not converge."""


@dataclass(frozen=True)
class ClockMap:
    """``host_time = intercept_s + slope * sample_time`` (lower envelope of arrivals).

    ``spread_s`` is a robust spread of the arrival latencies on the sample
    clock: how far the mapping may be off before the data refine it.
    """

    slope: float
    intercept_s: float
    spread_s: float

    def to_sample_time(self, host_time_s: FloatArray) -> FloatArray:
        """Host monotonic times -> IMU sample-clock times."""
        result: FloatArray = (np.asarray(host_time_s, dtype=float) - self.intercept_s) / self.slope
        return result


CLOCK_BINS = 400
"""Largest number of arrivals the clock map's linear programme is given (one per bin)."""


def fit_clock(sample_time_s: FloatArray, host_time_s: FloatArray) -> ClockMap:
    """Fit the sample clock to host arrival times: the line under every arrival.

    Every arrival is no earlier than the sample it carries, and a reader that
    fell behind (a stalled host) delivers whole stretches late. So the line is
    the lower envelope of the arrivals, not a least-squares one, which such a
    stretch tilts: of the lines below every arrival, the one closest to them
    in sum (a linear programme, as for one-way network delays, Moon et al.
    1999), which is the envelope's edge over the middle of the span. It runs
    through prompt arrivals on either side of a stall. A reader that fell
    behind before the middle and was still behind at the end tilts it too:
    callers reach back far enough that the middle lies in prompt time
    (``service.streams.CLOCK_CONTEXT_S``).

    The programme sees one arrival per bin of sample time (``CLOCK_BINS``):
    the lowest under the line of a first pass, so that the bins cost nothing
    but the first pass's slope error across one bin.
    """
    sample = np.asarray(sample_time_s, dtype=float)
    host = np.asarray(host_time_s, dtype=float)
    if len(sample) < 2 or np.ptp(sample) <= 0:
        raise TimingError("need arrivals spanning some sample time to fit the clock")
    first, last = int(np.argmin(sample)), int(np.argmax(sample))
    slope = (host[last] - host[first]) / (sample[last] - sample[first])
    for _ in range(2):  # the line through the span's ends, then the first envelope's
        intercept, slope = _envelope(*_lowest_per_bin(sample, host, slope))
    if slope <= 0:
        raise TimingError(f"host time does not advance with sample time (slope {slope})")
    latency = host - (intercept + slope * sample)
    spread_host = 1.4826 * float(np.median(np.abs(latency - np.median(latency))))
    sample_period = float(np.median(np.diff(np.sort(sample))))
    return ClockMap(
        slope=slope, intercept_s=intercept, spread_s=max(spread_host / slope, sample_period)
    )


def _lowest_per_bin(
    sample: FloatArray, host: FloatArray, slope: float
) -> tuple[FloatArray, FloatArray]:
    """Per bin of sample time, the arrival lowest under a line of ``slope``."""
    if len(sample) <= CLOCK_BINS:
        return sample, host
    span = float(np.ptp(sample))
    bins = np.minimum(((sample - sample.min()) / span * CLOCK_BINS).astype(int), CLOCK_BINS - 1)
    order = np.lexsort((host - slope * sample, bins))  # by bin, lowest first within a bin
    lowest = order[np.r_[True, np.diff(bins[order]) != 0]]
    return sample[lowest], host[lowest]


def _envelope(sample: FloatArray, host: FloatArray) -> tuple[float, float]:
    """(intercept, slope) of the line under every point that is highest at their mean."""
    sample_centre, host_centre = float(np.mean(sample)), float(np.mean(host))
    # Variables: the line's height at the mean sample time (from the mean host time), and
    # its slope; the sum of the gaps is smallest when that height is greatest.
    solution = linprog(
        c=[-1.0, 0.0],
        A_ub=np.column_stack([np.ones(len(sample)), sample - sample_centre]),
        b_ub=host - host_centre,
        bounds=[(None, None), (None, None)],
        method="highs",
    )
    if solution.status != 0:
        raise TimingError(f"no line under the arrivals: {solution.message}")
    level, slope = (float(v) for v in solution.x)
    return host_centre + level - slope * sample_centre, slope


@dataclass(frozen=True)
class TimeBase:
    """Correction of a rate window's trajectory, fitted to the measured rates.

    Axis ``a`` of the table is evaluated at angle
    ``angle_ref[a] + phase_deg[a] + rate[a] * (tau * (1 + scale) + offset_s)`` for
    ``tau`` = sample time minus the window's reference time: ``offset_s`` is what
    the clocks got wrong in common, ``scale`` the IMU clock's rate error against
    the table's, and ``phase_deg`` what each axis's own readings got wrong (drives
    read one after another are not read at one instant). ``covariance`` is that of
    the parameters (offset_s, scale, phase outer, middle, inner);
    ``reference_sensitivity`` (3, 5) is the window-mean reference rate's
    derivative with respect to them, so that the reference's sigma follows.
    """

    offset_s: float
    scale: float
    phase_deg: FloatArray
    covariance: FloatArray
    reference_sensitivity: FloatArray

    @classmethod
    def none(cls) -> TimeBase:
        """No correction (static windows)."""
        return cls(0.0, 0.0, np.zeros(3), np.zeros((5, 5)), np.zeros((3, 5)))

    @property
    def offset_sigma_s(self) -> float:
        return float(np.sqrt(self.covariance[0, 0]))

    def reference_sigma(self) -> FloatArray:
        """1-sigma of the window-mean reference rate (rad/s, IMU axes) from this fit."""
        sensitivity = self.reference_sensitivity
        variance = np.einsum("ai,ij,aj->a", sensitivity, self.covariance, sensitivity)
        result: FloatArray = np.sqrt(np.maximum(variance, 0.0))
        return result


Prediction = Callable[[float, float, FloatArray], tuple[FloatArray, FloatArray]]
"""(offset, scale, phases (3,)) -> (predicted rate (n, 3), its derivative with respect to
each axis angle (3, n, 3), per degree)."""


def _projector_residual(basis: FloatArray, columns: FloatArray) -> FloatArray:
    """Residual of each column of ``columns`` after least squares on ``basis``."""
    coefficients = np.linalg.lstsq(basis, columns, rcond=None)[0]
    result: FloatArray = columns - basis @ coefficients
    return result


def time_base_jacobian(
    basis: FloatArray, derivatives: Sequence[FloatArray], free: NDArray[np.bool_]
) -> FloatArray:
    """Derivatives (3 n, free count) of a window's residual, after each axis's affine map
    on ``basis`` (n, 4: one, the predicted rate), with respect to its free time-base
    parameters; ``derivatives`` are the predicted rate's (n, 3) for each of the five."""
    sensitivity = _projector_residual(basis, np.column_stack(derivatives))
    return np.column_stack(
        [sensitivity[:, 3 * k : 3 * k + 3].T.ravel() for k in np.flatnonzero(free)]
    )


def parameter_derivatives(
    angle_partials: FloatArray, axis_rate_deg_s: FloatArray, tau: FloatArray
) -> list[FloatArray]:
    """Predicted rate's derivatives (n, 3) for (offset, scale, phase x3)."""
    along_trajectory: FloatArray = np.einsum("anj,a->nj", angle_partials, axis_rate_deg_s)
    return [along_trajectory, along_trajectory * tau[:, None], *angle_partials]


PRIOR_SCALE_SIGMA = 1e-4
"""Prior 1-sigma of the IMU clock's rate error against the table's, in a window."""
COARSE_SPAN_SIGMAS = 4.0
"""The coarse offset search covers this many prior sigmas either side of zero."""
COARSE_STEP_DEG = 45.0
"""Spacing of the coarse offset search: this much turn of the fastest axis."""
COARSE_MAX_POINTS = 201
COARSE_GAIN = 0.5
"""The grid's best offset replaces zero only when its misfit is below this share of zero's."""
HALVINGS = 10
"""Times a Gauss-Newton step is halved, at most, until it lowers the objective."""
CONVERGED_SIGMAS = 0.01
"""The fit has converged when no parameter steps by more than this share of its sigma."""
COARSE_SAMPLES = 400
"""About this many samples of a window are enough to place the offset's basin."""


def coarse_offset(
    measured: FloatArray,
    rate_at_offset: Callable[[float], FloatArray],
    axis_rate_deg_s: FloatArray,
    prior_offset_sigma_s: float,
) -> float:
    """The grid offset (s) whose trajectory leaves the least residual, K and b free.

    Gauss-Newton only finds the minimum of the basin it starts in, and a loaded
    host can put the clocks off by more than a basin (a fraction of a turn of
    the fastest axis): so its start comes from a grid over the prior's range.
    ``measured`` (m, 3) and ``rate_at_offset(offset)`` (m, 3) may be a subsample.
    """
    fastest = float(np.max(np.abs(axis_rate_deg_s)))
    span = COARSE_SPAN_SIGMAS * prior_offset_sigma_s
    if fastest == 0.0 or span * fastest < COARSE_STEP_DEG:
        return 0.0
    half = min(int(np.ceil(span * fastest / COARSE_STEP_DEG)), COARSE_MAX_POINTS // 2)
    offsets = np.linspace(-span, span, 2 * half + 1)
    ones = np.ones(len(measured))
    misfits = []
    for offset in offsets:
        residual = _projector_residual(
            np.column_stack([ones, rate_at_offset(float(offset))]), measured
        )
        misfits.append(float(np.sum(residual**2)))
    best = int(np.argmin(misfits))
    # A shift the per-window K absorbs changes the misfit little: leave zero unless
    # another basin fits clearly better (a wrong trajectory leaves many times the misfit).
    if misfits[best] > COARSE_GAIN * misfits[half]:
        return 0.0
    return float(offsets[best])


def _step_share(step: FloatArray, axis_rate_deg_s: FloatArray, tau_span_s: float) -> float:
    """Share of a Gauss-Newton step (offset, scale, phases) to take: at most 1, and
    small enough that no axis moves by more than ``MAX_SHIFT_STEP_DEG`` at any sample."""
    common = step[2:] + axis_rate_deg_s * step[0]
    shift = np.abs(common) + np.abs(axis_rate_deg_s * step[1]) * tau_span_s
    largest = float(np.max(shift))
    return 1.0 if largest <= MAX_SHIFT_STEP_DEG else MAX_SHIFT_STEP_DEG / largest


def estimate_time_base(
    measured_rate: FloatArray,
    tau_s: FloatArray,
    axis_rate_deg_s: FloatArray,
    predict: Prediction,
    prior_offset_sigma_s: float,
    prior_phase_sigma_deg: FloatArray,
    prior_scale_sigma: float = PRIOR_SCALE_SIGMA,
    iterations: int = 30,
    start_offset_s: float = 0.0,
) -> TimeBase:
    """Time offset, clock-rate error and per-axis phases from the measured rates.

    Model per window: ``y(t) = K w(trajectory) + b`` with K and b the window's
    own (so scale and misalignment errors of the IMU cannot bias the time base).
    Gauss-Newton with Gaussian priors ``0 +- prior sigma``, started at
    ``start_offset_s`` (from :func:`coarse_offset`): the phase priors are what the encoder readings
    themselves tell of each axis's angle (a zero sigma holds that phase at zero).
    The noise variance that weighs the data against the priors is the start's, held
    while iterating (re-estimated at every step, it made the weights chase the misfit
    and the steps oscillate), and a step that does not lower the objective is halved.
    TimeBaseError if it has not converged after ``iterations`` steps.
    """
    measured = np.asarray(measured_rate, dtype=float)
    tau = np.asarray(tau_s, dtype=float)
    rates = np.asarray(axis_rate_deg_s, dtype=float)
    n = len(measured)
    phase_sigma = np.asarray(prior_phase_sigma_deg, dtype=float)
    # A phase with no prior uncertainty is held at zero (not fitted with a huge weight,
    # which would leave the normal equations badly conditioned).
    free = np.concatenate([[True, True], phase_sigma > 0.0])
    prior_variances = np.concatenate(
        [[prior_offset_sigma_s**2, prior_scale_sigma**2], phase_sigma**2]
    )[free]
    prior_information = np.diag(1.0 / prior_variances)
    tau_span = float(np.max(np.abs(tau))) if n else 0.0
    dof = max(3 * n - 12 - int(free.sum()), 1)

    def residual_at(state: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
        """(residual after the window's own K and b, predicted rate, angle partials)."""
        rate, partials = predict(float(state[0]), float(state[1]), state[2:])
        basis = np.column_stack([np.ones(n), rate])
        return _projector_residual(basis, measured).T.ravel(), rate, partials

    def objective(state: FloatArray, residual: FloatArray, noise_variance: float) -> float:
        prior = state[free] @ prior_information @ state[free]
        return float(residual @ residual) / noise_variance + float(prior)

    def jacobian_at(rate: FloatArray, partials: FloatArray) -> FloatArray:
        basis = np.column_stack([np.ones(n), rate])
        return time_base_jacobian(basis, parameter_derivatives(partials, rates, tau), free)

    def noise_and_covariance(
        jacobian: FloatArray, residual: FloatArray
    ) -> tuple[float, FloatArray]:
        """The noise variance left after a linear step, and the parameters' covariance."""
        data_step = np.linalg.lstsq(jacobian, residual, rcond=None)[0]
        misfit = residual - jacobian @ data_step
        noise_variance = float(misfit @ misfit) / dof
        information = jacobian.T @ jacobian / noise_variance + prior_information
        return noise_variance, np.asarray(np.linalg.inv(information), dtype=np.float64)

    state = np.zeros(5)
    state[0] = start_offset_s
    residual, rate, angle_partials = residual_at(state)
    noise_variance, covariance = noise_and_covariance(jacobian_at(rate, angle_partials), residual)
    for _ in range(iterations):
        jacobian = jacobian_at(rate, angle_partials)
        information = jacobian.T @ jacobian / noise_variance + prior_information
        covariance = np.asarray(np.linalg.inv(information), dtype=np.float64)
        gradient = jacobian.T @ residual / noise_variance - prior_information @ state[free]
        step = np.zeros(5)
        step[free] = covariance @ gradient
        step *= _step_share(step, rates, tau_span)
        before = objective(state, residual, noise_variance)
        for _halving in range(HALVINGS):
            trial = state + step
            trial_residual, trial_rate, trial_partials = residual_at(trial)
            if objective(trial, trial_residual, noise_variance) <= before:
                break
            step /= 2.0
        else:
            break  # no step lowers the objective: this is its minimum
        state, residual, rate, angle_partials = trial, trial_residual, trial_rate, trial_partials
        if np.all(np.abs(step[free]) < CONVERGED_SIGMAS * np.sqrt(np.diag(covariance))):
            break
    else:
        # Still stepping (often at the step limit) after every iteration: the table did
        # not follow the trajectory its readings describe, e.g. it started late.
        raise TimeBaseError(
            f"time base did not converge in {iterations} steps: offset {state[0]:.4f} s, "
            f"last offset step {step[0]:.2e} s"
        )
    _, covariance = noise_and_covariance(jacobian_at(rate, angle_partials), residual)
    full_covariance = np.zeros((5, 5))
    full_covariance[np.ix_(free, free)] = covariance
    derivatives = parameter_derivatives(angle_partials, rates, tau)  # of the last iterate
    mean_sensitivity = np.stack([d.mean(axis=0) for d in derivatives], axis=-1)
    return TimeBase(float(state[0]), float(state[1]), state[2:], full_covariance, mean_sensitivity)
