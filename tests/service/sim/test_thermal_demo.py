"""``turncal demo --thermal``: five set points, two units, each parameter's thermal model
against the simulated truth.

The K models are judged: every fitted coefficient and the model between the set
points within 4 sigma. The bias models are printed, not judged: each unit's bias
also walks (a rate random walk, ``ImuTruth.*_bias_walk``) over the hours of
simulated time between the runs, which a polynomial of temperature cannot hold
and the calibrations' sigmas do not carry (docs/method.md, "Thermal model").
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from turncal.service.sim.thermal_demo import SELF_HEATING_C, THERMAL_SET_POINTS

pytestmark = pytest.mark.system  # whole calibrations, processes or the browser


def test_the_thermal_demo_recovers_every_K_over_temperature(tmp_path: Path) -> None:
    out = tmp_path / "thermal.json"
    command = [sys.executable, "-m", "turncal.service.cli", "demo", "--thermal"]
    command += ["--db", str(tmp_path / "db.sqlite"), "--json", str(out)]
    finished = subprocess.run(command, capture_output=True, text=True, timeout=900)
    assert finished.returncode == 0, finished.stderr[-3000:]
    document = json.loads(out.read_text())
    assert len(document["runs"]) == len(THERMAL_SET_POINTS) and len(document["units"]) == 2
    errors: dict[str, list[float]] = {"K": [], "b": []}
    for unit in document["units"]:
        expected = np.array(THERMAL_SET_POINTS) + SELF_HEATING_C
        np.testing.assert_allclose(unit["temperatures_c"], expected, atol=1.0)
        assert len(unit["thermal"]) == 24
        for name, fitted in unit["thermal"].items():
            entries = [v for k, v in fitted.items() if k.startswith("c")]
            entries += list(fitted["held_out"].values())
            group = "K" if ".K." in name else "b"
            errors[group] += [entry["error"] for entry in entries]
    for group, values in errors.items():
        print(f"{group}: {len(values)} errors, worst {np.max(np.abs(values)):.2f}")
    assert np.max(np.abs(errors["K"])) < 4.0
