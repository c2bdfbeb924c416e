"""From committed windows to a calibration of one unit.

Accelerometer rows come from static windows only (a rotating window adds the
lever-arm terms to the specific force); gyro rows come from every window, with
the reference's own timing sigma added to the measured standard error.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from service.records import CalibrationRecord, ParameterEstimate, WindowRecord
from service.solver import (
    SOLVER_VERSION,
    SolverError,
    TriadSolution,
    design_condition,
    flatten,
    solve_triad,
)

DEG = np.pi / 180.0
G_STANDARD = 9.80665


def _rows(windows: Sequence[WindowRecord], triad: str) -> tuple[np.ndarray, ...]:
    if triad == "accel":
        chosen = [w for w in windows if w.kind == "static"]
        reference = np.array([w.reference_specific_force for w in chosen])
        measured = np.array([w.measured_specific_force for w in chosen])
        error = np.array([w.specific_force_standard_error for w in chosen])
    else:
        chosen = list(windows)
        reference = np.array([w.reference_angular_rate for w in chosen])
        measured = np.array([w.measured_angular_rate for w in chosen])
        error = np.hypot(
            np.array([w.angular_rate_standard_error for w in chosen]),
            np.array([w.reference_rate_sigma for w in chosen]),
        )
    return reference.reshape(-1, 3), measured.reshape(-1, 3), error.reshape(-1, 3)


def solve_windows(windows: Sequence[WindowRecord]) -> dict[str, TriadSolution]:
    """Solve both triads of one unit; raises SolverError naming the triad."""
    solutions = {}
    for triad in ("accel", "gyro"):
        reference, measured, error = _rows(windows, triad)
        try:
            solutions[triad] = solve_triad(reference, measured, error)
        except SolverError as failure:
            raise SolverError(f"{triad}: {failure}") from None
    return solutions


def report_condition(triad: str, reference: np.ndarray) -> float:
    """Condition number of ``[1, x]`` in report units: x in g (accel) or deg/s (gyro)."""
    return design_condition(reference / (G_STANDARD if triad == "accel" else DEG))


def calibration_record(
    serial: str, run_id: int, profile_hash: str, windows: Sequence[WindowRecord]
) -> CalibrationRecord:
    """Solve a unit's windows into an unsaved calibration record (version set by the store)."""
    solutions = solve_windows(windows)
    params: dict[str, ParameterEstimate] = {}
    condition: dict[str, float] = {}
    for triad, solution in solutions.items():
        for name, (estimate, sigma) in flatten(triad, solution).items():
            params[name] = ParameterEstimate(estimate, sigma)
        condition[triad] = report_condition(triad, _rows(windows, triad)[0])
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
    )
