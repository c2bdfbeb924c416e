"""The example line program against ``turncal serve --sim``: a tray calibrated end to end."""

from __future__ import annotations

import json
import os
import select
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import pytest

from turncal.service.serve import SIM_SERIALS

pytestmark = pytest.mark.system  # whole calibrations, processes or the browser
EXAMPLE = Path(__file__).parents[2] / "examples" / "line_program.py"
TURNCAL = [sys.executable, "-m", "turncal.service.cli"]
EXAMPLE_RUN = [sys.executable, str(EXAMPLE)]


@pytest.fixture
def served(tmp_path: Path) -> Iterator[tuple[str, str]]:
    """``turncal serve --sim`` on a free port; its url and a station key."""
    db = tmp_path / "turncal.sqlite"
    created = subprocess.run(
        [*TURNCAL, "keys", "create", "--role", "station", "--name", "line", "--db", str(db)],
        capture_output=True,
        text=True,
        check=True,
    )
    key = created.stdout.strip().splitlines()[-1]
    command = [*TURNCAL, "serve", "--sim", "--speed", "200", "--port", "0", "--db", str(db)]
    process = subprocess.Popen(
        command, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True
    )
    assert process.stdout is not None
    ready, _, _ = select.select([process.stdout], [], [], 60.0)
    try:
        assert ready, "turncal serve did not print its ready line within 60 s"
        yield json.loads(process.stdout.readline())["url"], key
    finally:
        process.terminate()
        process.wait(60)


def test_the_line_program_calibrates_a_tray_and_fetches_each_export(
    served: tuple[str, str], tmp_path: Path
) -> None:
    url, key = served
    tray = [f"{slot}={serial}" for slot, serial in SIM_SERIALS.items()]
    out = tmp_path / "exports"
    finished = subprocess.run(
        [*EXAMPLE_RUN, "--lot", "LOT-EX", "--part", "SIM-IMU", "--out", str(out), *tray],
        env=os.environ | {"TURNCAL_URL": url, "TURNCAL_KEY": key},
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert finished.returncode == 0, finished.stdout + finished.stderr
    for serial in SIM_SERIALS.values():
        exported = json.loads((out / f"{serial}-v1.json").read_text())
        assert (exported["serial"], exported["version"], exported["lot"]) == (serial, 1, "LOT-EX")
        assert f"({serial}): PASS" in finished.stdout
    assert "run 1: completed" in finished.stdout


def test_a_tray_the_service_refuses_exits_2_with_the_reason(
    served: tuple[str, str], tmp_path: Path
) -> None:
    url, key = served
    finished = subprocess.run(
        [
            *EXAMPLE_RUN,
            "--out",
            str(tmp_path / "exports"),
            "--lot",
            "L",
            "--part",
            "SIM-IMU",
            "--profile",
            "no-such-plan",
            "1=0000A001",
        ],
        env=os.environ | {"TURNCAL_URL": url, "TURNCAL_KEY": key},
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert finished.returncode == 2, finished.stdout + finished.stderr
    assert "refused:" in finished.stderr and "no-such-plan" in finished.stderr
    assert finished.stdout == "" and not (tmp_path / "exports").exists()
