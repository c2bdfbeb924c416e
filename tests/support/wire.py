"""``turncal sim`` and ``turncal run`` as separate processes, for the wire-level tests."""

import json
import subprocess
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from turncal.service.station.runner import solve_run
from turncal.service.station.simulated_bench import file_truths
from turncal.service.store import Store


class Simulator:
    """``turncal sim`` in its own process; ``where`` is its first line of output."""

    def __init__(self, station: Path, truth: Path, pty: bool = False) -> None:
        command = [sys.executable, "-m", "turncal.service.cli", "sim", "--config", str(station)]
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

    def kill(self) -> None:
        """End the process if a test left it running."""
        if self.process.poll() is None:
            self.process.kill()


def calibrate(
    tmp_path: Path,
    turntable: str,
    imus: dict[str, str],
    serials: dict[int, str],
    plan: Sequence[str],
) -> Path:
    """``turncal run`` in its own process against the simulator; returns the --json file.

    ``imus`` maps a slot (as text) to its FORMAT+URL; the station file is
    ``tmp_path / "station.toml"`` and the database ``tmp_path / "db.sqlite"``.
    """
    result = tmp_path / "result.json"
    command = [sys.executable, "-m", "turncal.service.cli", "run"]
    command += ["--config", str(tmp_path / "station.toml")]
    command += [arg for name in plan for arg in ("--profile", name)]
    command += [arg for slot, serial in serials.items() for arg in ("--serial", f"{slot}={serial}")]
    command += ["--turntable", turntable]
    command += [arg for slot, url in imus.items() for arg in ("--imu", f"{slot}={url}")]
    command += ["--db", str(tmp_path / "db.sqlite"), "--json", str(result)]
    finished = subprocess.run(command, capture_output=True, text=True, timeout=600)
    assert finished.returncode == 0, finished.stderr[-2000:]
    return result


def normalised_errors(tmp_path: Path, result: Path, truth: dict[str, Any]) -> dict[str, float]:
    """(estimate - truth) / sigma of every parameter of every unit, as "slot:name"."""
    payload = json.loads(result.read_text())
    store = Store.open(tmp_path / "db.sqlite")
    truths = file_truths(truth, store, payload["run_id"])
    store.close()
    return {
        f"{unit['slot']}:{name}": (value["estimate"] - truths[unit["slot"]][name]) / value["sigma"]
        for unit in payload["units"]
        for name, value in unit["params"].items()
    }


def samples_mode_errors(tmp_path: Path, result: Path, truth: dict[str, Any]) -> dict[str, float]:
    """The run solved again from its stored windows in the samples mode, as normalised
    errors keyed "slot:name"."""
    run_id = json.loads(result.read_text())["run_id"]
    store = Store.open(tmp_path / "db.sqlite")
    truths = file_truths(truth, store, run_id)
    records = solve_run(store, run_id, mode="samples")
    store.close()
    return {
        f"{slot}:{name}": (value.estimate - truths[slot][name]) / value.sigma
        for slot, record in records.items()
        for name, value in record.params.items()
    }


def worst(errors: dict[str, float]) -> tuple[str, float]:
    """The parameter with the largest |normalised error|, and that error."""
    name = max(errors, key=lambda key: abs(errors[key]))
    return name, errors[name]
