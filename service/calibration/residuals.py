"""Sensor errors per window before and after applying a calibration, in report units.

Per window a triad is solved from in the windows mode (accel static windows,
gyro every window: a rotating window's accelerometer mean needs the samples
mode's lever arm), with measured and reference vectors in the body frame (SI):

    before = measured - reference
    after  = K^-1 (measured - b) - reference

K and b are the calibration's ``{triad}.K.{row}{column}`` and ``{triad}.b.{axis}``.
The bias drift the solver may have estimated is NOT applied: firmware applies
a constant b, so ``after`` is what the calibrated unit would report. Report
units: accel mg, gyro deg/h. ``sigma`` is the 1-sigma the solver weighed the
window with: its standard error (gyro: combined with the reference's timing
sigma), in the same units.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from turncal.service.calibration.calibrate import TRIADS, triad_rows
from turncal.service.calibration.records import CalibrationRecord, WindowRecord
from turncal.service.calibration.units import report_scale

AXES = ("x", "y", "z")
REPORT_UNITS = {triad: report_scale(f"{triad}.b.x")[1] for triad in TRIADS}


def triad_parameters(record: CalibrationRecord, triad: str) -> tuple[np.ndarray, np.ndarray]:
    """(K, b) of one triad: K 3x3 (row = output axis, column = input axis), b SI."""
    params = record.params
    scale = np.array(
        [[params[f"{triad}.K.{row}{column}"].estimate for column in AXES] for row in AXES]
    )
    bias = np.array([params[f"{triad}.b.{axis}"].estimate for axis in AXES])
    return scale, bias


def corrected(measured: np.ndarray, scale: np.ndarray, bias: np.ndarray) -> np.ndarray:
    """K^-1 (measured - b) for each row of ``measured`` (n x 3, SI)."""
    return np.linalg.solve(scale, (measured - bias).T).T


def rms(values: np.ndarray) -> list[float] | None:
    """Root mean square per axis (column) of an n x 3 array; None when n is 0."""
    if len(values) == 0:
        return None
    return [float(value) for value in np.sqrt(np.mean(values**2, axis=0))]


def triad_residuals(
    record: CalibrationRecord, windows: Sequence[WindowRecord], triad: str
) -> tuple[list[dict[str, Any]], dict[str, list[float] | None]]:
    """The entries of one triad's windows and their before/after RMS (report units)."""
    rows = triad_rows(windows, triad)
    scale, bias = triad_parameters(record, triad)
    factor = report_scale(f"{triad}.b.x")[0]
    before = (rows.measured - rows.reference) * factor
    after = (corrected(rows.measured, scale, bias) - rows.reference) * factor
    sigma = rows.standard_error * factor
    entries = [
        {
            "window_id": window.id,
            "sequence": window.sequence,
            "profile": window.profile,
            "step": window.step_index,
            "kind": window.kind,
            "start_position_deg": list(window.start_position_deg),
            "mean_rate_deg_s": list(window.mean_rate_deg_s),
            "before": before[index].tolist(),
            "after": after[index].tolist(),
            "sigma": sigma[index].tolist(),
        }
        for index, window in enumerate(rows.windows)
    ]
    return entries, {"rms_before": rms(before), "rms_after": rms(after)}


def calibration_residuals(
    record: CalibrationRecord, windows: Sequence[WindowRecord]
) -> dict[str, Any]:
    """Before/after errors of every window each triad of ``record`` was solved from.

    ``windows`` are the calibration's windows (those of ``record.window_ids``).
    """
    result: dict[str, Any] = {
        "serial": record.serial,
        "version": record.version,
        "run_id": record.run_id,
        "units": dict(REPORT_UNITS),
        "summary": {},
    }
    for triad in TRIADS:
        result[triad], result["summary"][triad] = triad_residuals(record, windows, triad)
    return result
