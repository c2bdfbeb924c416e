"""A unit's thermal model over HTTP: the fit of its stored calibrations, or why not."""

from __future__ import annotations

import dataclasses
from typing import Any

import pytest

from tests.support.service import LiveService, assert_problem
from tests.support.store import PROFILES, calibration, window
from turncal.service.calibration.records import ParameterEstimate
from turncal.service.serve import SIM_SERIALS
from turncal.service.store.runs import SlotRequest

pytestmark = pytest.mark.system  # whole calibrations, processes or the browser
SERIAL = "THERMAL-1"


def calibrated_at(live: LiveService, temperature_c: float, bias: float) -> None:
    store = live.store
    run_id = store.create_run("st1", PROFILES, "ab12", {}, [SlotRequest(1, SERIAL, "L-T", "P")])
    ids = [store.add_window(window(run_id, 1, 0, temperature_c=temperature_c))]
    params = {"accel.b.x": ParameterEstimate(bias, 1e-6), "gyro.K.zz": ParameterEstimate(1, 1e-5)}
    store.add_calibration(dataclasses.replace(calibration(SERIAL, run_id, ids), params=params))


def test_the_model_of_a_unit_calibrated_at_three_temperatures(live: LiveService) -> None:
    live.store.add_unit(SERIAL, "P", "L-T")
    for temperature in (-20.0, 25.0, 60.0):
        calibrated_at(live, temperature, 1e-3 + 2e-5 * (temperature - 25.0))
    with live.client("station") as client:
        response = client.get(f"/api/v1/units/{SERIAL}/thermal-model")
    assert response.status_code == 200, response.text
    model: dict[str, Any] = response.json()
    assert [point["temperature_c"] for point in model["points"]] == [-20.0, 25.0, 60.0]
    bias = model["parameters"]["accel.b.x"]
    assert bias["valid_c"] == [-20.0, 60.0] and bias["weights"][1] == max(bias["weights"])
    assert bias["coefficients"][1] == pytest.approx(2e-5, rel=1e-6)


def test_one_temperature_is_a_conflict_and_an_unknown_unit_not_found(
    live: LiveService, completed_run: dict[str, Any]
) -> None:
    with live.client("station") as client:
        one = client.get(f"/api/v1/units/{SIM_SERIALS[1]}/thermal-model")
        unknown = client.get("/api/v1/units/NOPE/thermal-model")
    assert assert_problem(one, 409)["type"].endswith("no-thermal-model")
    assert "need calibrations at two or more temperatures" in str(one.json()["detail"])
    assert_problem(unknown, 404)
