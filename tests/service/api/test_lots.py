"""The dashboard's read routes over HTTP: lots, a lot's units, a calibration's residuals."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from tests.support.service import LiveService, assert_problem
from turncal.service.serve import SIM_SERIALS
from turncal.service.store import Store
from turncal.service.store.reviews import approval

pytestmark = pytest.mark.system  # whole calibrations, processes or the browser
SERIAL = SIM_SERIALS[1]
LOT = "L-COMPLETED"  # the completed_run fixture's lot
WITHIN = 5.0  # sigmas
# An after-residual over its sigma is at most a standard normal draw (a fitted residual is
# narrower still), so the chance of one entry beyond 5 sigma is erfc(5 / sqrt 2) ~ 6e-7: a
# 1 % share of such entries can only come from a wrong correction, never from noise.
OUTLIER_SHARE = 0.01


def unit_states(store: Store) -> dict[str, dict[str, Any]]:
    """Each unit's state, read one unit at a time through the store's plain methods."""
    states = {}
    for unit in store.units():
        serial = unit["serial"]
        active = store.active_version(serial)
        history = store.history(serial)
        reviews = store.reviews(serial)
        reported = (history[active - 1] if active else history[-1]) if history else None
        withdrawn = reported is not None and approval(reviews, reported.version) == "revoked"
        states[serial] = {
            "serial": serial,
            "part": unit["part"],
            "lot": unit["lot"],
            "active_version": active,
            "latest_version": history[-1].version if history else None,
            "passed": None if reported is None or withdrawn else reported.passed,
            "approval": None if active is None else approval(reviews, active),
        }
    return states


def test_the_lots_summary_counts_what_the_store_holds(
    live: LiveService, completed_run: dict[str, Any]
) -> None:
    with live.client("station") as client:
        response = client.get("/api/v1/lots")
    assert response.status_code == 200, response.text
    lots = response.json()
    states = list(unit_states(live.store).values())
    assert [lot["lot"] for lot in lots] == sorted({state["lot"] for state in states})
    assert LOT in [lot["lot"] for lot in lots]
    for lot in lots:
        members = [state for state in states if state["lot"] == lot["lot"]]
        assert lot == {
            "lot": lot["lot"],
            "part": ", ".join(sorted({state["part"] for state in members})),
            "units": len(members),
            "calibrated": len([s for s in members if s["active_version"] is not None]),
            "passed": len([s for s in members if s["passed"] is True]),
            "failed": len([s for s in members if s["passed"] is False]),
            "pending_approval": len([s for s in members if s["approval"] == "pending"]),
        }


def test_a_lots_units_are_listed_with_their_state(
    live: LiveService, completed_run: dict[str, Any]
) -> None:
    with live.client("station") as client:
        response = client.get(f"/api/v1/lots/{LOT}/units")
    assert response.status_code == 200, response.text
    states = unit_states(live.store)
    expected = [
        {name: value for name, value in state.items() if name != "lot"}
        for state in states.values()
        if state["lot"] == LOT
    ]
    assert response.json() == expected
    assert {slot["serial"] for slot in completed_run["slots"]} <= {u["serial"] for u in expected}


def test_an_unknown_lot_is_404_and_no_key_is_401(live: LiveService) -> None:
    with live.client("station") as client:
        problem = assert_problem(client.get("/api/v1/lots/NO-SUCH-LOT/units"), 404)
    assert problem["lot"] == "NO-SUCH-LOT" and "NO-SUCH-LOT" in str(problem["detail"])
    with live.client() as anonymous:
        assert_problem(anonymous.get("/api/v1/lots"), 401)
        assert_problem(anonymous.get(f"/api/v1/lots/{LOT}/units"), 401)
        assert_problem(anonymous.get(f"/api/v1/units/{SERIAL}/calibrations/1/residuals"), 401)


def test_residuals_show_the_calibration_removes_the_error(
    live: LiveService, completed_run: dict[str, Any]
) -> None:
    slot = next(slot for slot in completed_run["slots"] if slot["serial"] == SERIAL)
    version = slot["calibration"]["version"]
    with live.client("station") as client:
        response = client.get(f"/api/v1/units/{SERIAL}/calibrations/{version}/residuals")
    assert response.status_code == 200, response.text
    residuals = response.json()
    record = live.store.calibration(SERIAL, version)
    assert (residuals["serial"], residuals["version"]) == (SERIAL, version)
    listed = [entry["window_id"] for triad in ("accel", "gyro") for entry in residuals[triad]]
    assert set(listed) == set(record.window_ids)
    assert {entry["kind"] for entry in residuals["accel"]} == {"static"}
    assert len(residuals["gyro"]) == len(record.window_ids)
    accel = residuals["summary"]["accel"]
    assert all(a < b / 10 for a, b in zip(accel["rms_after"], accel["rms_before"], strict=True))
    for triad in ("accel", "gyro"):
        after = np.array([entry["after"] for entry in residuals[triad]])
        sigma = np.array([entry["sigma"] for entry in residuals[triad]])
        assert np.mean(np.abs(after) <= WITHIN * sigma) >= 1 - OUTLIER_SHARE, triad


def test_residuals_of_unknown_units_and_versions_are_404(live: LiveService) -> None:
    with live.client("station") as client:
        assert_problem(client.get("/api/v1/units/NOSUCHUNIT/calibrations/1/residuals"), 404)
        assert_problem(client.get(f"/api/v1/units/{SERIAL}/calibrations/9999/residuals"), 404)
