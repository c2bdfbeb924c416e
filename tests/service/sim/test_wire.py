"""Calibrations through real byte streams: ``turncal sim`` and ``turncal run`` as processes.

The run uses the production drivers (ACL, Xsens MTData2, VectorNav binary)
over TCP and a pty, exactly as it would talk to hardware.
"""

from collections.abc import Iterator
from pathlib import Path

import pytest

from tests.support.wire import Simulator, calibrate, normalised_errors, worst

pytestmark = pytest.mark.system  # whole calibrations, processes or the browser

STATION = """
name = "wire-test"
[site]
latitude_deg = 44.82
height_m = 117.0
[turntable]
driver = "acl"
url = "socket://127.0.0.1:0"
[sim]
speed = {speed}
[[slot]]
id = 1
format = "xsens"
url = "socket://127.0.0.1:0"
sim_serial = "0388A1F2"
[[slot]]
id = 2
format = "vectornav"
url = "socket://127.0.0.1:0"
sim_serial = "0100012345"
"""

SERIALS = {1: "0388A1F2", 2: "0100012345"}


@pytest.fixture
def simulator(tmp_path: Path, request: pytest.FixtureRequest) -> Iterator[Simulator]:
    speed, pty = request.param
    station = tmp_path / "station.toml"
    station.write_text(STATION.format(speed=speed))
    running = Simulator(station, tmp_path / "truth.json", pty)
    yield running
    running.kill()


@pytest.mark.parametrize("simulator", [(200.0, False)], indirect=True)
def test_paper_plans_over_tcp_recover_the_truth(tmp_path: Path, simulator: Simulator) -> None:
    """paper-accel-72 + paper-gyro-21, slot 1 on Xsens, slot 2 on VectorNav, all over TCP."""
    where = simulator.where
    plan = ["paper-accel-72", "paper-gyro-21"]
    result = calibrate(tmp_path, where["turntable"], where["imu"], SERIALS, plan)
    errors = normalised_errors(tmp_path, result, simulator.stop())
    assert len(errors) == 48
    assert abs(worst(errors)[1]) < 4.0, worst(errors)


@pytest.mark.parametrize("simulator", [(200.0, True)], indirect=True)
def test_turntable_over_a_pty(tmp_path: Path, simulator: Simulator) -> None:
    where = simulator.where
    assert where["turntable_pty"].startswith("acl+/dev/")
    plan = ["accel-24", "gyro-quick"]
    result = calibrate(tmp_path, where["turntable_pty"], where["imu"], SERIALS, plan)
    errors = normalised_errors(tmp_path, result, simulator.stop())
    assert abs(worst(errors)[1]) < 4.0, worst(errors)
