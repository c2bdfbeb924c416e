"""``turncal demo --thermal``: two simulated units calibrated at several chamber set points,
each parameter fitted over temperature and compared with the simulated truth.

As ``turncal demo``, the bench runs in its own ``turncal sim`` process and is
reached through the wire protocols (ACL table, Xsens and VectorNav units, a
Watlow F4T chamber). Every unit's b and K are third-order polynomials of its
own temperature (``[sim] thermal = "polynomial"``); the chamber's lags are
shortened (air 60 s, units 180 s) so that a soak takes minutes of simulated
time. One run per set point (accel-24 at the set point, then gyro-quick), then
the unit's thermal model (``reports/unit_thermal.py``).
"""

from __future__ import annotations

import dataclasses
import tempfile
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.polynomial import Polynomial

from turncal.drivers.sim.truth import UnitTruth
from turncal.service.calibration.thermal_model import ThermalFit
from turncal.service.plans.acceptance import accept_plan
from turncal.service.plans.profiles import Soak, Temperature
from turncal.service.plans.search_path import SearchPath
from turncal.service.plans.station_file import load_station
from turncal.service.reports.unit_thermal import UnitThermalModel, unit_thermal_model
from turncal.service.sim.demo import DEMO_FORMATS, SimulatorProcess, demo_requests, demo_station
from turncal.service.station.connections import build_drivers
from turncal.service.station.run_control import Progress, RunHooks
from turncal.service.station.runner import RunContext, RunResult, execute_run
from turncal.service.store import Store

THERMAL_SET_POINTS = (-20.0, 5.0, 30.0, 55.0, 80.0)
THERMAL_PROFILES = ("accel-24", "gyro-quick")
HELD_OUT_C = (17.5, 42.5)
"""Temperatures between the set points where the model is compared with the truth (degC of
the chamber's set point; the units run ``self_heating_c`` above it)."""
SOAK = Soak(max_rate_c_per_min=0.05, hold_s=120.0, timeout_s=7200.0)
THERMAL_STATION = """\
thermal = "polynomial"
[sim.chamber]
air_tau_s = 60.0
unit_tau_s = 180.0
self_heating_c = {self_heating_c!r}
[chamber]
url = "socket://127.0.0.1:0"
poll_interval_s = 0.5
"""
SELF_HEATING_C = 3.0


@dataclass(frozen=True)
class ThermalDemo:
    """The runs (one per set point), each unit's thermal model and its truth record."""

    runs: tuple[RunResult, ...]
    models: dict[int, UnitThermalModel]
    truths: dict[int, UnitTruth]


async def run_thermal_demo(
    store: Store,
    raw_dir: Path | None,
    speed: float,
    set_points: Sequence[float] = THERMAL_SET_POINTS,
    on_progress: Callable[[Progress], None] | None = None,
) -> ThermalDemo:
    """Calibrate two simulated units at each set point, then fit their thermal models."""
    requests = demo_requests(len(DEMO_FORMATS))
    serials = {r.slot: r.serial for r in requests}
    runs: list[RunResult] = []
    with tempfile.TemporaryDirectory(prefix="turncal-thermal-") as folder:
        station_file = Path(folder) / "station.toml"
        text = demo_station(speed, requests).replace(
            "[[slot]]", THERMAL_STATION.format(self_heating_c=SELF_HEATING_C) + "[[slot]]", 1
        )
        station_file.write_text(text, encoding="utf-8")
        simulator = SimulatorProcess(station_file, Path(folder) / "truth.json")
        try:
            station = simulator.station(load_station(station_file))
            search = SearchPath.of(station)
            for set_point in set_points:
                first, *rest = [search.profile(name) for name in THERMAL_PROFILES]
                first = dataclasses.replace(first, temperature=Temperature(set_point, None, SOAK))
                plan = accept_plan([first, *rest], station)
                context = RunContext(station, build_drivers(station, serials), store, raw_dir)
                started = time.monotonic()
                result = await execute_run(context, requests, plan, RunHooks(progress=on_progress))
                result.wall_s = time.monotonic() - started
                runs.append(result)
        finally:
            record = simulator.stop()
    truths = {int(slot): UnitTruth.from_json(entry) for slot, entry in record.items()}
    models = {slot: unit_thermal_model(store, serial) for slot, serial in serials.items()}
    return ThermalDemo(tuple(runs), models, truths)


def true_coefficients(truth: UnitTruth, name: str, reference_c: float) -> list[float]:
    """The truth's polynomial of ``name`` in ``T - reference_c`` (c0 first), without the
    bias walk."""
    about_truth = Polynomial([truth.params[name], *truth.thermal.get(name, [])])
    shift = Polynomial([reference_c - truth.thermal_reference_c, 1.0])
    coefficients: list[float] = about_truth(shift).coef.tolist()
    return coefficients


def _entry(estimate: float, sigma: float, true: float) -> dict[str, float]:
    return {"estimate": estimate, "sigma": sigma, "true": true, "error": (estimate - true) / sigma}


def fit_against_truth(fit: ThermalFit, truth: UnitTruth, name: str) -> dict[str, Any]:
    """The fitted coefficients c0..c_order and the model at ``HELD_OUT_C`` (plus the units'
    self-heating), each with its truth and normalised error."""
    true = true_coefficients(truth, name, fit.reference_c) + [0.0] * 4
    sigma = np.sqrt(np.diag(fit.covariance))
    coefficients = {
        f"c{k}": _entry(float(fit.coefficients[k]), float(sigma[k]), true[k])
        for k in range(fit.order + 1)
    }
    held_out = {}
    for set_point in HELD_OUT_C:
        temperature = set_point + SELF_HEATING_C
        value, value_sigma = fit.value(temperature)
        held_out[f"{temperature:g}"] = _entry(
            float(value[0]), float(value_sigma[0]), truth.at_temperature(name, temperature)
        )
    return {
        "order": fit.order,
        "reference_c": fit.reference_c,
        **coefficients,
        "held_out": held_out,
    }


def thermal_demo_json(demo: ThermalDemo) -> dict[str, Any]:
    """``--json`` of ``turncal demo --thermal``: the runs, then per unit its thermal model
    against the truth (``"thermal": {"gyro.b.x": {"c1": {"estimate", "sigma", "true"}}}``)."""
    units = []
    for slot, model in sorted(demo.models.items()):
        truth = demo.truths[slot]
        units.append(
            {
                "slot": slot,
                "serial": model.serial,
                "temperatures_c": [point.temperature_c for point in model.points],
                "thermal": {
                    name: fit_against_truth(fit, truth, name)
                    for name, fit in model.parameters.items()
                },
            }
        )
    return {
        "runs": [{"run_id": run.run_id, "wall_s": run.wall_s} for run in demo.runs],
        "units": units,
    }


def worst_errors(document: dict[str, Any]) -> tuple[float, float]:
    """The largest |normalised error| of the coefficients and of the held-out values."""
    coefficients, held_out = [0.0], [0.0]
    for unit in document["units"]:
        for fitted in unit["thermal"].values():
            coefficients += [abs(v["error"]) for k, v in fitted.items() if k.startswith("c")]
            held_out += [abs(v["error"]) for v in fitted["held_out"].values()]
    return max(coefficients), max(held_out)
