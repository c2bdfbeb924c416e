"""A calibration written into a unit over HTTP and verified by a run, on a service of its
own (the write changes the unit and its approvals, which the shared service's tests see).

Slot 2 of ``turncal serve --sim`` is a simulated VN-100 on the wire (its compensation
registers applied to its packets), slot 1 an Xsens unit, which takes no calibration.
"""

from __future__ import annotations

from collections.abc import Iterator

import pytest

from tests.support.service import (
    SPEED,
    LiveService,
    assert_problem,
    run_to_end,
    running_service,
    start_body,
)
from turncal.client import TurncalClient
from turncal.service.serve import SIM_SERIALS, simulated_bench

pytestmark = pytest.mark.system  # whole calibrations, processes or the browser
VECTORNAV, XSENS = SIM_SERIALS[2], SIM_SERIALS[1]


@pytest.fixture(scope="module")
def own_live(tmp_path_factory: pytest.TempPathFactory) -> Iterator[LiveService]:
    folder = tmp_path_factory.mktemp("compensation")
    with simulated_bench(SPEED) as station, running_service(station, folder) as service:
        yield service


def test_an_approved_calibration_is_written_over_http_and_verified(own_live: LiveService) -> None:
    with own_live.client("station") as station:
        calibrated = run_to_end(station, start_body(lot="L-WRITE"))
        assert calibrated["status"] == "completed", calibrated
        slot = next(s for s in calibrated["slots"] if s["serial"] == VECTORNAV)
        version = slot["calibration"]["version"]
        path = f"/api/v1/units/{VECTORNAV}/compensation"
        pending = assert_problem(station.post(path, json={"slot": 2}), 409)
        assert f"v{version} is pending" in str(pending["detail"]), pending
        xsens = assert_problem(
            station.post(f"/api/v1/units/{XSENS}/compensation", json={"slot": 1}), 409
        )
        assert "xsens unit takes no user calibration" in str(xsens["detail"]), xsens
        invalid = station.post(path, json={"slot": 2, "version": 0})
        assert assert_problem(invalid, 422)["errors"] == invalid.json()["errors"]
        assert invalid.json()["errors"][0]["field"] == "body.version"
        with own_live.client("technician") as technician:
            approved = technician.post(
                f"/api/v1/units/{VECTORNAV}/calibrations/{version}/approve", json={}
            )
            assert approved.status_code == 200, approved.text
    with TurncalClient(own_live.url, own_live.keys["station"]) as line:  # as a line program
        report = line.write_compensation(VECTORNAV, slot=2)
        assert report.version == version and report.readback_difference < 1e-6
        assert set(report.written) == {"accel", "gyro"} and len(report.written["gyro"]) == 12
        started = line.start_run({2: VECTORNAV}, "L-WRITE", "SIM-IMU", ["verify"], verify=True)
        checks = [e.data for e in line.events(started.id) if e.name == "verification"]
        assert len(checks) == 1 and checks[0]["passed"], checks
    with own_live.client("station") as station:
        verified = station.get(f"/api/v1/runs/{started.id}").json()
    assert verified["status"] == "completed", verified
    assert [s["status"] for s in verified["slots"]] == ["completed"], verified
    (check,) = [
        e["data"] for e in own_live.store.events(verified["id"]) if e["kind"] == "verification"
    ]
    assert check["passed"] and check["version"] == version, check
    print(f"worst {check['worst']} {check['parameters'][check['worst']]['normalised']:+.2f} sigma")
    assert own_live.store.run_calibrations(verified["id"]) == []
    writes = [e for e in own_live.store.audit(limit=200) if e["method"] == "WRITE"]
    purposes = [e["detail"]["purpose"] for e in writes]
    assert purposes.count(f"calibration v{version}") == 2, purposes
    assert all(e["actor"] == "test-station" for e in writes if "calibration v" in str(e)), writes
