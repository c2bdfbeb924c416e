"""``turncal write`` as a process against ``turncal sim``: the approved version written
into the simulated VN-100 over TCP, or into the DBC CAN IMU over the socketcand hub, saved,
read back and verified; the Xsens unit in slot 1 refused."""

import json
import subprocess
import sys
from pathlib import Path

import pytest

from tests.service.sim import test_transports, test_wire
from tests.support.wire import Simulator, calibrate
from turncal.service.store import Store

pytestmark = pytest.mark.system  # whole calibrations, processes or the browser


def turncal_write(
    tmp_path: Path, where: dict[str, object], serial: str, slot: int
) -> subprocess.CompletedProcess[str]:
    imus = where["imu"]
    assert isinstance(imus, dict)
    command = [sys.executable, "-m", "turncal.service.cli", "write", serial, "--slot", str(slot)]
    command += ["--config", str(tmp_path / "station.toml"), "--turntable", str(where["turntable"])]
    command += [arg for s, url in imus.items() for arg in ("--imu", f"{s}={url}")]
    command += ["--db", str(tmp_path / "db.sqlite"), "--json", str(tmp_path / f"write-{slot}.json")]
    command += ["--actor", "line-7"]
    return subprocess.run(command, capture_output=True, text=True, timeout=600)


STATIONS = {
    "vectornav": (test_wire.STATION.format(speed=200.0), test_wire.SERIALS),
    "can-dbc": (test_transports.STATION, test_transports.SERIALS),
}


@pytest.mark.parametrize("unit", list(STATIONS))
def test_turncal_write_writes_saves_and_verifies(tmp_path: Path, unit: str) -> None:
    """Slot 2 holds the unit that takes a calibration."""
    station, serials = STATIONS[unit]
    (tmp_path / "station.toml").write_text(station)
    simulator = Simulator(tmp_path / "station.toml", tmp_path / "truth.json")
    try:
        where = simulator.where
        calibrate(tmp_path, where["turntable"], where["imu"], serials, ["rapid"])
        refused = turncal_write(tmp_path, where, serials[2], 2)
        assert refused.returncode == 2 and "is pending" in refused.stderr, refused.stderr
        xsens = turncal_write(tmp_path, where, serials[1], 1)
        assert xsens.returncode == 2, xsens.stderr
        assert "xsens unit takes no user calibration" in xsens.stderr, xsens.stderr
        with Store.open(tmp_path / "db.sqlite") as store:
            store.review_calibration(serials[2], 1, "approve", "qa")
        written = turncal_write(tmp_path, where, serials[2], 2)
        assert written.returncode == 0, written.stderr[-2000:]
    finally:
        simulator.stop()
    result = json.loads((tmp_path / "write-2.json").read_text())
    assert result["write"]["version"] == 1 and result["write"]["readback_difference"] < 1e-6
    (check,) = result["verification"]["units"]
    assert check["passed"] and check["serial"] == serials[2], check
    assert "calibration v1 in effect" in written.stdout, written.stdout
    with Store.open(tmp_path / "db.sqlite") as store:
        writes = [e for e in store.audit(limit=100) if e["method"] == "WRITE"]
    assert sum(e["actor"] == "line-7" for e in writes) == 2, writes
