"""One simulated turntable axis: limits, trapezoidal profiles, settle, encoder.

Units are the table's: degrees, deg/s, deg/s^2, times in sim seconds. Angles
are encoder angles (the geometry maps them to true gimbal angles).

The commanded motion is a piecewise-constant-acceleration trajectory: segments
``(t0, theta0, rate0, accel)``, each valid until the next one starts. A command
issued at ``t_now`` keeps the history before ``t_now`` and replaces the future,
so evaluating past times always gives the same answer. After every position
profile a small damped oscillation (the servo settling) is added to the true
angle, consistently in position, rate and acceleration.

Continuous axes take a position demand literally, with no shortest-path wrap:
from 350 deg a demand of 0 deg turns back through 350 deg (a demand of 360
would go forward by 10 deg).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from turncal.drivers.turntable.base import AxisMode

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class AxisLimits:
    """Servo limits of one axis; no position limits means a continuous axis."""

    rate_max_deg_s: float
    accel_max_deg_s2: float
    position_min_deg: float | None = None
    position_max_deg: float | None = None

    def __post_init__(self) -> None:
        if not (self.rate_max_deg_s > 0 and self.accel_max_deg_s2 > 0):
            raise ValueError("rate and acceleration limits must be positive")
        if (self.position_min_deg is None) != (self.position_max_deg is None):
            raise ValueError("give both position limits or neither")
        lo, hi = self.position_min_deg, self.position_max_deg
        if lo is not None and hi is not None and lo >= hi:
            raise ValueError("position_min_deg must be below position_max_deg")

    @property
    def continuous(self) -> bool:
        """True when the axis has no position limits (slip rings)."""
        return self.position_min_deg is None

    def position_problem(self, position_deg: float) -> str | None:
        """Why a position demand (deg) is refused, or None when it is within limits."""
        if not math.isfinite(position_deg):
            return f"position {position_deg} deg is not finite"
        lo, hi = self.position_min_deg, self.position_max_deg
        if lo is not None and hi is not None and not lo <= position_deg <= hi:
            return f"position {position_deg} deg outside [{lo}, {hi}] deg"
        return None

    def rate_problem(self, rate_deg_s: float) -> str | None:
        """Why a rate demand (deg/s) is refused, or None when it is acceptable.

        Rate mode needs a continuous axis: a bounded axis only accepts rate 0.
        """
        if not math.isfinite(rate_deg_s):
            return f"rate {rate_deg_s} deg/s is not finite"
        if abs(rate_deg_s) > self.rate_max_deg_s:
            return f"rate {rate_deg_s} deg/s beyond the limit {self.rate_max_deg_s} deg/s"
        if rate_deg_s != 0.0 and not self.continuous:
            return f"rate {rate_deg_s} deg/s on a bounded axis (rate mode needs slip rings)"
        return None


@dataclass(frozen=True)
class SettleModel:
    """Damped oscillation added after a position profile, in the direction of motion."""

    amplitude_deg: float = 2.0e-4
    frequency_hz: float = 15.0
    time_constant_s: float = 0.15

    @property
    def duration_s(self) -> float:
        """Time after which the oscillation is below 1e-17 of its amplitude (deg)."""
        return 40.0 * self.time_constant_s


@dataclass(frozen=True)
class AxisMotion:
    """True axis state at an array of times: deg, deg/s, deg/s^2 (shape of the times)."""

    position_deg: FloatArray
    rate_deg_s: FloatArray
    accel_deg_s2: FloatArray


def quantise(value: float, resolution: float) -> float:
    """Round ``value`` to the nearest multiple of ``resolution``.

    For resolutions 1/N (1e-5, 0.001, ...) the result is the float nearest to
    the decimal value, so readings print cleanly.
    """
    steps = round(1.0 / resolution)
    if steps >= 1 and math.isclose(steps * resolution, 1.0, rel_tol=1e-12):
        return round(value * steps) / steps
    return round(value / resolution) * resolution


class SimAxis:
    """One axis: commanded trajectory, settle oscillation, quantised readout."""

    def __init__(
        self,
        limits: AxisLimits,
        *,
        settle: SettleModel | None = None,
        encoder_resolution_deg: float = 1.0e-5,
        rate_resolution_deg_s: float = 1.0e-5,
        initial_deg: float = 0.0,
    ) -> None:
        self.limits = limits
        self.settle = settle or SettleModel()
        self.encoder_resolution_deg = encoder_resolution_deg
        self.rate_resolution_deg_s = rate_resolution_deg_s
        self.mode: AxisMode = "off"
        # Columns t0, theta0, rate0, accel. The first segment (at rest since
        # forever) has t0 = -inf and is never replaced.
        self._segments: list[tuple[float, float, float, float]] = [
            (-math.inf, initial_deg, 0.0, 0.0)
        ]
        self._table = np.array(self._segments)
        self._settle_start_s: list[float] = []
        self._settle_amplitude_deg: list[float] = []
        self._profile_end_s = -math.inf

    # ----------------------------------------------------------------- state
    def evaluate(self, t: ArrayLike) -> AxisMotion:
        """True position, rate and acceleration at times ``t`` (sim s), vectorised."""
        times = np.asarray(t, dtype=float)
        table = self._table
        index = np.searchsorted(table[:, 0], times, side="right") - 1
        index = np.maximum(index, 0)
        t0, theta0, rate0, accel = (table[index, k] for k in range(4))
        dt = np.where(np.isfinite(t0), times - t0, 0.0)
        position = theta0 + rate0 * dt + 0.5 * accel * dt * dt
        rate = rate0 + accel * dt
        settle = self._settle_terms(times)
        return AxisMotion(
            position_deg=np.asarray(position + settle[0]),
            rate_deg_s=np.asarray(rate + settle[1]),
            accel_deg_s2=np.asarray(accel + settle[2]),
        )

    def encoder_deg(self, t: float) -> float:
        """Encoder reading at ``t``: true angle quantised to the resolution (deg)."""
        return quantise(float(self.evaluate(t).position_deg), self.encoder_resolution_deg)

    def readback_rate_deg_s(self, t: float) -> float:
        """Rate readback at ``t``: true rate quantised to the rate resolution (deg/s)."""
        return quantise(float(self.evaluate(t).rate_deg_s), self.rate_resolution_deg_s)

    def profile_complete(self, t: float) -> bool:
        """True once the last commanded profile (trapezoid or rate ramp) has ended."""
        return t >= self._profile_end_s

    # -------------------------------------------------------------- commands
    def command_position(self, t_now: float, target_deg: float) -> None:
        """Time-optimal trapezoid (or triangle) to ``target_deg`` from the state at ``t_now``.

        A moving axis first decelerates to rest at the acceleration limit.
        """
        problem = self.limits.position_problem(target_deg)
        if problem:
            raise ValueError(problem)
        a_max = self.limits.accel_max_deg_s2
        theta, rate = self._replace_future(t_now)
        t, theta = self._ramp(t_now, theta, rate, 0.0)
        distance = target_deg - theta
        span = abs(distance)
        direction = math.copysign(1.0, distance if span > 0.0 else rate)
        peak = min(self.limits.rate_max_deg_s, math.sqrt(span * a_max))
        if span > 0.0:
            t_ramp = peak / a_max
            t_cruise = (span - peak * t_ramp) / peak
            self._segments.append((t, theta, 0.0, direction * a_max))
            t += t_ramp
            theta += 0.5 * direction * peak * t_ramp
            if t_cruise > 0.0:
                self._segments.append((t, theta, direction * peak, 0.0))
                t += t_cruise
            theta = target_deg - 0.5 * direction * peak * t_ramp
            self._segments.append((t, theta, direction * peak, -direction * a_max))
            t += t_ramp
        self._segments.append((t, target_deg, 0.0, 0.0))
        if t > t_now:
            self._settle_start_s.append(t)
            self._settle_amplitude_deg.append(direction * self.settle.amplitude_deg)
        self._finish("position", t)

    def command_rate(self, t_now: float, rate_deg_s: float) -> None:
        """Ramp at the acceleration limit from the state at ``t_now`` to ``rate_deg_s``, hold."""
        problem = self.limits.rate_problem(rate_deg_s)
        if problem:
            raise ValueError(problem)
        self._command_rate(t_now, rate_deg_s, "rate")

    def stop(self, t_now: float) -> None:
        """Ramp to rest at the acceleration limit and hold (mode off)."""
        self._command_rate(t_now, 0.0, "off")

    # -------------------------------------------------------------- internal
    def _command_rate(self, t_now: float, rate_deg_s: float, mode: AxisMode) -> None:
        theta, rate = self._replace_future(t_now)
        t, theta = self._ramp(t_now, theta, rate, rate_deg_s)
        self._segments.append((t, theta, rate_deg_s, 0.0))
        self._finish(mode, t)

    def _replace_future(self, t_now: float) -> tuple[float, float]:
        """Drop what starts at or after ``t_now``; return the nominal position and rate there."""
        state = self._nominal(t_now)
        self._segments = [seg for seg in self._segments if seg[0] < t_now]
        kept = [k for k, start in enumerate(self._settle_start_s) if start < t_now]
        self._settle_start_s = [self._settle_start_s[k] for k in kept]
        self._settle_amplitude_deg = [self._settle_amplitude_deg[k] for k in kept]
        return state

    def _nominal(self, t: float) -> tuple[float, float]:
        """Commanded (settle-free) position and rate at ``t``."""
        t0, theta0, rate0, accel = next(seg for seg in reversed(self._segments) if seg[0] <= t)
        dt = t - t0 if math.isfinite(t0) else 0.0
        return theta0 + rate0 * dt + 0.5 * accel * dt * dt, rate0 + accel * dt

    def _ramp(self, t: float, theta: float, rate: float, target_rate: float) -> tuple[float, float]:
        """Append a constant-acceleration ramp from ``rate`` to ``target_rate``; return its end."""
        change = target_rate - rate
        if change == 0.0:
            return t, theta
        duration = abs(change) / self.limits.accel_max_deg_s2
        accel = math.copysign(self.limits.accel_max_deg_s2, change)
        self._segments.append((t, theta, rate, accel))
        return t + duration, theta + 0.5 * (rate + target_rate) * duration

    def _finish(self, mode: AxisMode, profile_end_s: float) -> None:
        self._table = np.array(self._segments)
        self._profile_end_s = profile_end_s
        self.mode = mode

    def _settle_terms(self, times: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
        """Settle oscillation and its two derivatives at ``times`` (deg, deg/s, deg/s^2)."""
        flat = times.ravel()
        terms = np.zeros((3, flat.size))
        duration = self.settle.duration_s
        omega = 2.0 * math.pi * self.settle.frequency_hz
        inv_tau = 1.0 / self.settle.time_constant_s
        starts = np.asarray(self._settle_start_s)
        first = int(np.searchsorted(starts, flat.min(initial=np.inf) - duration))
        last = int(np.searchsorted(starts, flat.max(initial=-np.inf), side="right"))
        for start, amplitude in zip(
            starts[first:last], self._settle_amplitude_deg[first:last], strict=True
        ):
            index = np.flatnonzero((flat >= start) & (flat <= start + duration))
            if index.size == 0:
                continue
            s = flat[index] - start
            envelope = amplitude * np.exp(-s * inv_tau)
            sin, cos = np.sin(omega * s), np.cos(omega * s)
            terms[0, index] += envelope * sin
            terms[1, index] += envelope * (omega * cos - inv_tau * sin)
            terms[2, index] += envelope * (
                (inv_tau**2 - omega**2) * sin - 2 * omega * inv_tau * cos
            )
        position, rate, accel = (row.reshape(times.shape) for row in terms)
        return position, rate, accel
