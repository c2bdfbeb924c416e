"""Review of calibration versions over HTTP: approve, revoke, who may, where the active one goes."""

from __future__ import annotations

from typing import Any

import pytest

from tests.support.service import LiveService, assert_problem
from turncal.service.serve import SIM_SERIALS

pytestmark = pytest.mark.system  # whole calibrations, processes or the browser
SERIAL = SIM_SERIALS[2]


def version_of(run: dict[str, Any], serial: str) -> int:
    slot = next(slot for slot in run["slots"] if slot["serial"] == serial)
    version: int = slot["calibration"]["version"]
    return version


def test_a_new_calibration_is_active_and_pending(
    live: LiveService, completed_run: dict[str, Any]
) -> None:
    version = version_of(completed_run, SERIAL)
    with live.client("station") as client:
        unit = client.get(f"/api/v1/units/{SERIAL}").json()
        active = client.get(f"/api/v1/units/{SERIAL}/calibration").json()
        history = client.get(f"/api/v1/units/{SERIAL}/calibrations").json()
    assert (unit["serial"], unit["part"], unit["lot"]) == (SERIAL, "SIM-IMU", "L-COMPLETED")
    assert unit["active_version"] == version
    assert (active["version"], active["active"], active["approval"]) == (version, True, "pending")
    assert active["run_id"] == completed_run["id"] and active["reviews"] == []
    assert [c["version"] for c in history] == sorted(c["version"] for c in history)
    assert version in [c["version"] for c in history]
    stored = live.store.calibration(SERIAL, version)
    assert set(active["params"]) == set(stored.params)
    for name, value in stored.params.items():
        shown = active["params"][name]
        assert (shown["estimate"], shown["sigma"]) == (value.estimate, value.sigma)


def test_approve_then_revoke_moves_the_active_pointer(
    live: LiveService, completed_run: dict[str, Any]
) -> None:
    version = version_of(completed_run, SERIAL)
    path = f"/api/v1/units/{SERIAL}/calibrations/{version}"
    with live.client("station") as station:
        assert_problem(station.post(f"{path}/approve", json={}), 403)
        assert_problem(station.post(f"{path}/revoke", json={"reason": "no"}), 403)
        assert station.get(path).json()["approval"] == "pending"
    with live.client("technician") as technician:
        approved = technician.post(f"{path}/approve", json={"reason": "checked on the bench"})
        assert approved.status_code == 200, approved.text
        assert approved.json()["approval"] == "approved"
        assert [(r["action"], r["actor"], r["reason"]) for r in approved.json()["reviews"]] == [
            ("approve", "test-technician", "checked on the bench")
        ]
        no_reason = technician.post(f"{path}/revoke", json={})
        assert assert_problem(no_reason, 422)["errors"][0]["field"] == "body.reason"
        revoked = technician.post(f"{path}/revoke", json={"reason": "fixture swapped"})
        assert revoked.status_code == 200, revoked.text
        assert (revoked.json()["approval"], revoked.json()["active"]) == ("revoked", False)
        again = technician.post(f"{path}/approve")
        assert "revoked" in str(assert_problem(again, 409)["detail"])
        unit = technician.get(f"/api/v1/units/{SERIAL}").json()
        active = technician.get(f"/api/v1/units/{SERIAL}/calibration")
    assert unit["active_version"] != version
    if unit["active_version"] is None:
        assert_problem(active, 404)
    else:
        assert active.json()["version"] == unit["active_version"]
        assert active.json()["approval"] != "revoked"


def test_unknown_units_and_versions_are_404(live: LiveService) -> None:
    with live.client("technician") as client:
        assert_problem(client.get("/api/v1/units/NOSUCHUNIT"), 404)
        assert_problem(client.get("/api/v1/units/NOSUCHUNIT/calibrations"), 404)
        assert_problem(client.get("/api/v1/units/NOSUCHUNIT/calibration"), 404)
        assert_problem(client.get(f"/api/v1/units/{SERIAL}/calibrations/9999"), 404)
        assert_problem(client.post(f"/api/v1/units/{SERIAL}/calibrations/9999/approve"), 404)
        assert_problem(
            client.get(f"/api/v1/units/{SERIAL}/calibrations/9999/export", params={"format": "c"}),
            404,
        )


def test_reviews_are_audited(live: LiveService, completed_run: dict[str, Any]) -> None:
    version = version_of(completed_run, SIM_SERIALS[1])
    path = f"/api/v1/units/{SIM_SERIALS[1]}/calibrations/{version}/approve"
    with live.client("technician") as technician:
        assert technician.post(path).status_code == 200
    with live.client("admin") as admin:
        latest = admin.get("/api/v1/audit", params={"limit": 1}).json()[0]
    assert (latest["actor"], latest["role"], latest["path"], latest["status"]) == (
        "test-technician",
        "technician",
        path,
        200,
    )
