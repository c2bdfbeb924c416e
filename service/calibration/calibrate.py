"""From committed windows to a calibration of one unit.

In the windows mode accelerometer rows come from static windows only (a
rotating window's specific force has the lever-arm terms, whose error a mean
cannot tell from K); gyro rows come from every window, with the reference's own
timing sigma added to the measured standard error. With
``bias_drift`` (and window times recorded) each triad's bias may drift
linearly; the bias then refers to the mean time of that triad's windows (the
accelerometer's static windows in either mode).

The solver ``mode`` is "windows" (the window means alone, the paper's method)
or "samples": each triad then also uses every sample of its rate windows
(``samples_solver.py``), the accelerometer's with the slot's lever-arm error
estimated jointly. Rate windows recorded before they kept accelerometer moments
are left out of the accelerometer; a triad none of whose windows has moments is
solved as in the windows mode.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from turncal.service.calibration.noise_model import TriadNoise, instability_covariance
from turncal.service.calibration.records import (
    CalibrationRecord,
    ParameterEstimate,
    SolverMode,
    WindowRecord,
)
from turncal.service.calibration.samples_solver import solve_samples
from turncal.service.calibration.solver import (
    AXIS_NAMES,
    SOLVER_VERSION,
    SolverError,
    TriadSolution,
    design_condition,
    flatten,
    flatten_drift,
    solve_triad,
)

DEG = np.pi / 180.0
G_STANDARD = 9.80665
TRIADS = ("accel", "gyro")


@dataclass(frozen=True)
class TriadRows:
    """The windows one triad is solved from, as arrays (SI units)."""

    windows: list[WindowRecord]
    reference: np.ndarray
    measured: np.ndarray
    standard_error: np.ndarray

    @property
    def times(self) -> np.ndarray | None:
        """Window mean sample times (s), or None if any window lacks one."""
        times = [w.sample_time_s for w in self.windows]
        if any(t is None for t in times):
            return None
        return np.array(times, dtype=float)

    @property
    def span_s(self) -> tuple[np.ndarray, np.ndarray] | None:
        """Each window's start and end on the IMU clock (s), or None without window times."""
        times = self.times
        if times is None:
            return None
        half = np.array([w.duration_s for w in self.windows]) / 2.0
        return times - half, times + half


def _uses(window: WindowRecord, triad: str, mode: SolverMode) -> bool:
    """Whether ``triad`` is solved from ``window`` in ``mode``."""
    if triad == "gyro" or window.kind == "static":
        return True
    return mode == "samples" and window.force_moments is not None


def triad_rows(
    windows: Sequence[WindowRecord], triad: str, mode: SolverMode = "windows"
) -> TriadRows:
    """Select and stack the rows of ``triad`` ("accel" or "gyro") in ``mode``."""
    chosen = [w for w in windows if _uses(w, triad, mode)]
    if triad == "accel":
        reference = [w.reference_specific_force for w in chosen]
        measured = [w.measured_specific_force for w in chosen]
        error = np.array([w.specific_force_standard_error for w in chosen])
    else:
        reference = [w.reference_angular_rate for w in chosen]
        measured = [w.measured_angular_rate for w in chosen]
        error = np.hypot(
            np.array([w.angular_rate_standard_error for w in chosen]),
            np.array([w.reference_rate_sigma for w in chosen]),
        )
    return TriadRows(
        chosen,
        np.array(reference).reshape(-1, 3),
        np.array(measured).reshape(-1, 3),
        error.reshape(-1, 3),
    )


def solve_windows(
    windows: Sequence[WindowRecord],
    bias_drift: bool = True,
    noise: Mapping[str, TriadNoise] | None = None,
    mode: SolverMode = "windows",
) -> dict[str, TriadSolution]:
    """Solve both triads of one unit in ``mode``; raises SolverError naming the triad.

    ``noise`` is the part's stated noise per triad (None: none stated); the
    windows' correlated noise is then weighed in (``gls.py``).
    """
    solutions = {}
    for triad in TRIADS:
        rows = triad_rows(windows, triad, mode)
        times = rows.times if bias_drift else None
        span = rows.span_s
        terms = () if noise is None or triad not in noise else noise[triad].instability
        stated = None if span is None or not terms else instability_covariance(terms, *span)
        try:
            moments = [w.rate_moments if triad == "gyro" else w.force_moments for w in rows.windows]
            if mode == "samples" and any(moment is not None for moment in moments):
                solutions[triad] = solve_samples(
                    rows.reference, rows.measured, rows.standard_error, moments, times, stated, span
                )
            else:
                solutions[triad] = solve_triad(
                    rows.reference, rows.measured, rows.standard_error, times, stated, span
                )
        except SolverError as failure:
            raise SolverError(f"{triad}: {failure}") from None
    return solutions


def report_condition(triad: str, reference: np.ndarray) -> float:
    """Condition number of ``[1, x]`` in report units: x in g (accel) or deg/s (gyro)."""
    return design_condition(reference / (G_STANDARD if triad == "accel" else DEG))


def calibration_record(
    serial: str,
    run_id: int,
    profile_hash: str,
    windows: Sequence[WindowRecord],
    bias_drift: bool = True,
    noise: Mapping[str, TriadNoise] | None = None,
    mode: SolverMode = "windows",
) -> CalibrationRecord:
    """Solve a unit's windows into an unsaved calibration record (version set by the store)."""
    solutions = solve_windows(windows, bias_drift, noise, mode)
    params: dict[str, ParameterEstimate] = {}
    drift: dict[str, ParameterEstimate] = {}
    lever_arm_error: dict[str, ParameterEstimate] = {}
    condition: dict[str, float] = {}
    for triad, solution in solutions.items():
        for name, (estimate, sigma) in flatten(triad, solution).items():
            params[name] = ParameterEstimate(estimate, sigma)
        for name, (estimate, sigma) in flatten_drift(triad, solution).items():
            drift[name] = ParameterEstimate(estimate, sigma)
        # the paper's design [1, x]: its windows-mode rows in either mode
        condition[triad] = report_condition(triad, triad_rows(windows, triad).reference)
        if solution.lever_arm_error is not None and solution.lever_arm_error_sigma is not None:
            for axis, estimate, sigma in zip(
                AXIS_NAMES, solution.lever_arm_error, solution.lever_arm_error_sigma, strict=True
            ):
                lever_arm_error[f"{triad}.lever_arm_error.{axis}"] = ParameterEstimate(
                    estimate, sigma
                )
    return CalibrationRecord(
        serial=serial,
        version=0,
        run_id=run_id,
        solver_version=SOLVER_VERSION,
        profile_hash=profile_hash,
        params=params,
        residual_rms={triad: solution.residual_rms for triad, solution in solutions.items()},
        condition=condition,
        window_ids=[w.id for w in windows if w.id is not None],
        bias_drift=drift,
        solver_mode=mode,
        lever_arm_error=lever_arm_error,
    )
