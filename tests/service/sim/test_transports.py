"""The same calibration over every transport: ACL, Modbus TCP, Modbus RTU, CANopen.

Each case runs ``turncal sim`` and ``turncal run`` as processes: the table on
one transport, slot 1 on Xsens over TCP and slot 2 on the DBC CAN IMU over the
simulator's socketcand hub. The simulated units are the same in every case
(same seed, same serials), so the transports' results must also agree with
each other within their sigmas.
"""

import json
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from tests.support.wire import (
    Simulator,
    calibrate,
    normalised_errors,
    samples_mode_errors,
    worst,
)

pytestmark = pytest.mark.system  # whole calibrations, processes or the browser

SPEED = 50.0  # the per-axis exchange and host delays scale with it; 100x was load-sensitive
STATION = f"""
name = "transport-test"
[site]
latitude_deg = 44.82
height_m = 117.0
[turntable]
driver = "acl"
url = "socket://127.0.0.1:0"
[sim]
speed = {SPEED}
[[slot]]
id = 1
format = "xsens"
url = "socket://127.0.0.1:0"
sim_serial = "0388A1F2"
[[slot]]
id = 2
format = "can-dbc"
url = "socketcand://127.0.0.1:1/can1"
can_node = 2
sim_serial = "1A2B3C4D"
"""
SERIALS = {1: "0388A1F2", 2: "1A2B3C4D"}
TRANSPORTS = ["acl", "modbus-tcp", "modbus-rtu", "canopen"]
PLAN = ["accel-24", "gyro-quick"]

results: dict[str, dict[str, Any]] = {}
"""Per transport, the run's parameters, for the agreement check at the end."""


@pytest.fixture
def simulator(tmp_path: Path) -> Iterator[Simulator]:
    station = tmp_path / "station.toml"
    station.write_text(STATION)
    running = Simulator(station, tmp_path / "truth.json")
    yield running
    running.kill()


@pytest.mark.parametrize("transport", TRANSPORTS)
def test_every_transport_recovers_the_truth(
    tmp_path: Path, simulator: Simulator, transport: str
) -> None:
    where = simulator.where
    turntable = where["turntables"][transport]
    assert where["imu"]["2"].startswith("can-dbc+socketcand://127.0.0.1:")
    result = calibrate(tmp_path, turntable, where["imu"], SERIALS, PLAN)
    truth = simulator.stop()
    for mode, errors in (
        ("windows", normalised_errors(tmp_path, result, truth)),
        ("samples", samples_mode_errors(tmp_path, result, truth)),
    ):
        assert len(errors) == 48
        xsens = {name: value for name, value in errors.items() if name.startswith("1:")}
        can_imu = {name: value for name, value in errors.items() if name.startswith("2:")}
        assert abs(worst(xsens)[1]) < 4.0, (transport, mode, worst(xsens))
        assert abs(worst(can_imu)[1]) < 4.0, (transport, mode, worst(can_imu))
    payload = json.loads(result.read_text())
    results[transport] = {
        f"{unit['slot']}:{name}": value
        for unit in payload["units"]
        for name, value in unit["params"].items()
    }


def test_the_transports_agree_within_their_sigmas() -> None:
    missing = [t for t in TRANSPORTS if t not in results]
    if missing:
        pytest.skip(f"transport runs {missing} did not complete in this session")
    reference = results["acl"]
    for transport in TRANSPORTS[1:]:
        other = results[transport]
        for name, value in reference.items():
            combined = (value["sigma"] ** 2 + other[name]["sigma"] ** 2) ** 0.5
            difference = (other[name]["estimate"] - value["estimate"]) / combined
            assert abs(difference) < 4.0, (transport, name, difference)
