"""A unit's thermal model from its stored calibrations, one point per run, and the CLI."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from tests.support.store import PROFILES, calibration, window
from turncal.service.calibration.records import ParameterEstimate
from turncal.service.calibration.thermal_exports import PARAMETERS
from turncal.service.calibration.thermal_model import ThermalModelError
from turncal.service.cli import app
from turncal.service.reports.unit_thermal import thermal_model_json, unit_thermal_model
from turncal.service.store import Store
from turncal.service.store.runs import SlotRequest

SET_POINTS = [-20.0, 25.0, 60.0]


def bias_at(temperature_c: float) -> float:
    """A bias of 1 mm/s^2 at 25 degC moving 20 um/s^2 per degC."""
    return 1e-3 + 2e-5 * (temperature_c - 25.0)


def calibrated_at(store: Store, temperature_c: float, estimate: float) -> None:
    run_id = store.create_run("st1", PROFILES, "ab12", {}, [SlotRequest(1, "S1", "L1", "P")])
    ids = [
        store.add_window(window(run_id, 1, k, temperature_c=temperature_c + 0.1 * k))
        for k in range(3)
    ]
    record = calibration("S1", run_id, ids)
    params = {name: ParameterEstimate(float(name[-2] == name[-1]), 1e-5) for name in PARAMETERS}
    params["accel.b.x"] = ParameterEstimate(estimate, 1e-6)
    store.add_calibration(dataclasses.replace(record, params=params))


@pytest.fixture
def db(tmp_path: Path) -> Path:
    path = tmp_path / "turncal.sqlite"
    with Store.open(path) as store:
        store.add_unit("S1", "P", "L1")
        for temperature in SET_POINTS:
            calibrated_at(store, temperature, bias_at(temperature + 0.1))
        # the last run solved again (another mode): its windows, its newest version only
        last = store.history("S1")[-1]
        again = {**last.params, "accel.b.x": ParameterEstimate(bias_at(60.1) + 1e-7, 1e-6)}
        store.add_calibration(dataclasses.replace(last, params=again))
    return path


def test_one_point_per_run_at_its_windows_temperature(db: Path) -> None:
    with Store.open(db) as store:
        model = unit_thermal_model(store, "S1")
    assert [point.record.version for point in model.points] == [1, 2, 4]
    temperatures = [point.temperature_c for point in model.points]
    np.testing.assert_allclose(temperatures, np.array(SET_POINTS) + 0.1)
    assert all(point.spread_c == pytest.approx(0.2) for point in model.points)
    fit = model.parameters["accel.b.x"]
    assert fit.valid_c == pytest.approx((-19.9, 60.1))
    assert fit.weights[0] == 0.0 and fit.weights[1] == max(fit.weights)  # a line, mostly
    value, sigma = fit.value(np.array([0.0, 40.0]))
    np.testing.assert_allclose(value, [bias_at(0.0), bias_at(40.0)], atol=3e-7)
    assert np.all(sigma < 1e-6)
    document = thermal_model_json(model)
    assert document["parameters"]["accel.b.x"]["weights"] == list(fit.weights)
    assert len(document["points"]) == 3


def test_a_unit_calibrated_at_one_temperature_has_no_model(tmp_path: Path) -> None:
    with Store.open(tmp_path / "one.sqlite") as store:
        store.add_unit("S1", "P", "L1")
        store.add_unit("S2", "P", "L1")
        calibrated_at(store, 25.0, bias_at(25.0))
        with pytest.raises(
            ThermalModelError, match=r"unit S1, accel\.b\.x: need calibrations at two"
        ):
            unit_thermal_model(store, "S1")
        with pytest.raises(ThermalModelError, match="unit S2 has no calibration"):
            unit_thermal_model(store, "S2")


def test_the_command_prints_the_model_and_writes_its_json(db: Path, tmp_path: Path) -> None:
    out, header = tmp_path / "thermal.json", tmp_path / "thermal.h"
    command = ["thermal", "S1", "--db", str(db), "--json", str(out), "--c-header", str(header)]
    result = CliRunner().invoke(app, command)
    assert result.exit_code == 0, result.output
    assert "#define TURNCAL_THERMAL_PARAMETERS 24" in header.read_text()
    assert "v1 at -19.90, v2 at 25.10, v4 at 60.10 degC" in header.read_text()
    assert "accel.b.x" in result.output and "-19.9..60.1" in result.output
    document = json.loads(out.read_text())
    assert document["serial"] == "S1" and "AIC" in document["criterion"]
    refused = CliRunner().invoke(app, ["thermal", "S9", "--db", str(db)])
    assert refused.exit_code == 2 and "unknown unit serial S9" in refused.output
