"""A unit's thermal model: each parameter over temperature, from its stored calibrations.

Every run that calibrated the unit gives one point per parameter: its newest
version from that run (a run solved again, say in the other mode, reuses the
same windows, so its versions are not independent points) at the mean of its
windows' unit temperatures. Each parameter is then fitted over the points
(``calibration/thermal_model.py``: orders 0 to 3 averaged by their Akaike
weights).
A thermal model needs calibrations at two or more temperatures.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from turncal.service.calibration.records import CalibrationRecord
from turncal.service.calibration.thermal_exports import thermal_c_header
from turncal.service.calibration.thermal_model import ThermalFit, ThermalModelError, fit_thermal
from turncal.service.store import Store


@dataclass(frozen=True)
class ThermalPoint:
    """One calibration the model is fitted to: its unit temperature (mean and spread of
    its windows', degC)."""

    record: CalibrationRecord
    temperature_c: float
    spread_c: float


@dataclass(frozen=True)
class UnitThermalModel:
    serial: str
    points: tuple[ThermalPoint, ...]
    parameters: dict[str, ThermalFit]


def thermal_points(store: Store, serial: str) -> list[ThermalPoint]:
    """The newest version of each run that calibrated ``serial``, with its temperature."""
    newest: dict[int, CalibrationRecord] = {}
    for record in store.history(serial):
        newest[record.run_id] = record  # history is oldest first
    points = []
    for run_id, record in sorted(newest.items()):
        used = set(record.window_ids)
        temperatures = np.array(
            [window.temperature_c for window in store.windows(run_id) if window.id in used]
        )
        if len(temperatures):
            points.append(
                ThermalPoint(record, float(temperatures.mean()), float(np.ptp(temperatures)))
            )
    return points


def unit_thermal_model(store: Store, serial: str) -> UnitThermalModel:
    """Fit every parameter of ``serial`` over its calibrations' temperatures; raises
    ThermalModelError when they do not span two temperatures."""
    points = thermal_points(store, serial)
    if not points:
        raise ThermalModelError(f"unit {serial} has no calibration")
    parameters = {}
    for name in points[-1].record.params:
        kept = [point for point in points if name in point.record.params]
        estimates = [point.record.params[name] for point in kept]
        try:
            parameters[name] = fit_thermal(
                [point.temperature_c for point in kept],
                [estimate.estimate for estimate in estimates],
                [estimate.sigma for estimate in estimates],
            )
        except ThermalModelError as error:
            raise ThermalModelError(f"unit {serial}, {name}: {error}") from None
    return UnitThermalModel(serial, tuple(points), parameters)


def thermal_model_json(model: UnitThermalModel) -> dict[str, Any]:
    """The model as JSON: its points and, per parameter, the polynomial in ``T -
    reference_c`` (SI units per degC^k), its covariance, valid range and fit."""
    return {
        "serial": model.serial,
        "criterion": "orders 0..3 averaged with Akaike weights (AIC = chi^2 + 2 coefficients, "
        "sigmas known)",
        "points": [
            {
                "version": point.record.version,
                "run_id": point.record.run_id,
                "temperature_c": point.temperature_c,
                "temperature_spread_c": point.spread_c,
            }
            for point in model.points
        ],
        "parameters": {
            name: {
                "order": fit.order,
                "reference_c": fit.reference_c,
                "valid_c": list(fit.valid_c),
                "coefficients": fit.coefficients.tolist(),
                "covariance": fit.covariance.tolist(),
                "chi2": fit.chi2,
                "dof": fit.dof,
                "aic": list(fit.criterion),
                "weights": list(fit.weights),
            }
            for name, fit in model.parameters.items()
        },
    }


def thermal_model_c_header(store: Store, model: UnitThermalModel) -> str:
    """The model as a C header, its unit and calibrations named in the comment."""
    unit = store.unit(model.serial) or {}
    points = ", ".join(f"v{p.record.version} at {p.temperature_c:.2f}" for p in model.points)
    facts = {
        "part": unit.get("part", ""),
        "lot": unit.get("lot", ""),
        "calibrations": f"{points} degC",
        "order": "orders 0..3 averaged by Akaike weight",
    }
    return thermal_c_header(model.serial, model.parameters, facts)
