"""Calibrations through real byte streams: ``turncal sim`` and ``turncal run`` as processes.

The run uses the production drivers (ACL, Xsens MTData2, VectorNav binary)
over TCP and a pty, exactly as it would talk to hardware.
"""

import json
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from service.simulated import file_truths
from service.store import Store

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

SERIALS = ["--serial", "1=0388A1F2", "--serial", "2=0100012345"]


class Simulator:
    """``turncal sim`` in its own process; ``where`` is its first line of output."""

    def __init__(self, station: Path, truth: Path, pty: bool) -> None:
        command = [sys.executable, "-m", "service.cli", "sim", "--config", str(station)]
        command += ["--truth", str(truth)] + (["--pty"] if pty else [])
        self.truth = truth
        self.process = subprocess.Popen(command, stdout=subprocess.PIPE, text=True)
        assert self.process.stdout is not None
        line = self.process.stdout.readline()
        assert line, "turncal sim ended before saying where it listens"
        self.where: dict[str, Any] = json.loads(line)

    def stop(self) -> dict[str, Any]:
        """Stop the simulator and return its truth record."""
        self.process.terminate()
        assert self.process.wait(timeout=20) == 0
        record: dict[str, Any] = json.loads(self.truth.read_text())
        return record


@pytest.fixture
def simulator(tmp_path: Path, request: pytest.FixtureRequest) -> Iterator[Simulator]:
    speed, pty = request.param
    station = tmp_path / "station.toml"
    station.write_text(STATION.format(speed=speed))
    running = Simulator(station, tmp_path / "truth.json", pty)
    yield running
    if running.process.poll() is None:
        running.process.kill()


def calibrate(tmp_path: Path, turntable: str, where: dict[str, Any], plan: list[str]) -> Path:
    """``turncal run`` in its own process against the simulator; returns the --json file."""
    result = tmp_path / "result.json"
    command = [
        sys.executable,
        "-m",
        "service.cli",
        "run",
        "--config",
        str(tmp_path / "station.toml"),
    ]
    command += [arg for name in plan for arg in ("--profile", name)] + SERIALS
    command += ["--turntable", turntable]
    command += [arg for slot, url in where["imu"].items() for arg in ("--imu", f"{slot}={url}")]
    command += ["--db", str(tmp_path / "db.sqlite"), "--json", str(result)]
    finished = subprocess.run(command, capture_output=True, text=True, timeout=600)
    assert finished.returncode == 0, finished.stderr[-2000:]
    return result


def normalised_errors(tmp_path: Path, result: Path, truth: dict[str, Any]) -> np.ndarray:
    payload = json.loads(result.read_text())
    store = Store.open(tmp_path / "db.sqlite")
    truths = file_truths(truth, store, payload["run_id"])
    store.close()
    return np.array(
        [
            (value["estimate"] - truths[unit["slot"]][name]) / value["sigma"]
            for unit in payload["units"]
            for name, value in unit["params"].items()
        ]
    )


@pytest.mark.parametrize("simulator", [(200.0, False)], indirect=True)
def test_paper_plans_over_tcp_recover_the_truth(tmp_path: Path, simulator: Simulator) -> None:
    """paper-accel-72 + paper-gyro-21, slot 1 on Xsens, slot 2 on VectorNav, all over TCP."""
    where = simulator.where
    result = calibrate(tmp_path, where["turntable"], where, ["paper-accel-72", "paper-gyro-21"])
    errors = normalised_errors(tmp_path, result, simulator.stop())
    assert len(errors) == 48
    assert np.max(np.abs(errors)) < 4.0, np.round(errors, 1)


@pytest.mark.parametrize("simulator", [(200.0, True)], indirect=True)
def test_turntable_over_a_pty(tmp_path: Path, simulator: Simulator) -> None:
    where = simulator.where
    assert where["turntable_pty"].startswith("acl+/dev/")
    result = calibrate(tmp_path, where["turntable_pty"], where, ["accel-24", "gyro-quick"])
    errors = normalised_errors(tmp_path, result, simulator.stop())
    assert np.max(np.abs(errors)) < 4.0, np.round(errors, 1)
