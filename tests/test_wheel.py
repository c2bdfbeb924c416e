"""The wheel, installed in a fresh virtual environment and run from outside the source tree.

It must carry everything a station needs (profiles, part limits, the dashboard,
the EDS and DBC files) and nothing may be found through the source tree: the
commands run in an empty folder, with no PYTHONPATH. Slow (a build and an
install), so it is in the system tier.
"""

from __future__ import annotations

import json
import os
import select
import subprocess
import sys
import time
import venv
from collections.abc import Iterator
from pathlib import Path

import httpx
import pytest

pytestmark = pytest.mark.system

ROOT = Path(__file__).resolve().parents[1]
COMMAND_TIMEOUT_S = 600.0  # a bound on a hung command, not a measurement
SPEED = "200"


@pytest.fixture(scope="module")
def installed(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The bin folder of a fresh venv holding the wheel built from this tree."""
    folder = tmp_path_factory.mktemp("wheel")
    built = subprocess.run(
        [
            sys.executable,
            "-m",
            "pip",
            "wheel",
            "--no-deps",
            "--quiet",
            "-w",
            str(folder),
            str(ROOT),
        ],
        capture_output=True,
        text=True,
        timeout=COMMAND_TIMEOUT_S,
    )
    assert built.returncode == 0, built.stderr[-3000:]
    (wheel,) = folder.glob("turncal-*.whl")
    environment = folder / "venv"
    venv.create(environment, with_pip=True)
    pip = [str(environment / "bin" / "python"), "-m", "pip", "install", "--quiet"]
    installed = subprocess.run(
        [*pip, str(wheel)], capture_output=True, text=True, timeout=COMMAND_TIMEOUT_S
    )
    assert installed.returncode == 0, installed.stderr[-3000:]
    return environment / "bin"


@pytest.fixture
def outside(tmp_path: Path) -> Path:
    """An empty working folder, away from the source tree."""
    folder = tmp_path / "elsewhere"
    folder.mkdir()
    assert ROOT not in folder.parents
    return folder


def clean_environment(folder: Path) -> dict[str, str]:
    """The environment without anything that points into the source tree."""
    environ = {k: v for k, v in os.environ.items() if not k.startswith(("PYTHON", "TURNCAL_"))}
    return environ | {"HOME": str(folder), "XDG_DATA_HOME": str(folder / "data")}


def turncal(bin_folder: Path, folder: Path, *args: str) -> subprocess.CompletedProcess[str]:
    command = [str(bin_folder / "turncal"), *args]
    return subprocess.run(
        command,
        cwd=folder,
        env=clean_environment(folder),
        capture_output=True,
        text=True,
        timeout=COMMAND_TIMEOUT_S,
    )


def test_the_installed_package_is_the_wheel_and_carries_its_data(
    installed: Path, outside: Path
) -> None:
    probe = (
        "import json, turncal.service, turncal.drivers;"
        "from importlib.resources import files;"
        "print(json.dumps({'service': turncal.service.__file__,"
        "'profiles': sorted(p.name for p in files('turncal.profiles').iterdir()),"
        "'web': sorted(p.name for p in files('turncal.web').iterdir())}))"
    )
    found = subprocess.run(
        [str(installed / "python"), "-c", probe],
        cwd=outside,
        env=clean_environment(outside),
        capture_output=True,
        text=True,
        timeout=COMMAND_TIMEOUT_S,
    )
    assert found.returncode == 0, found.stderr
    where = json.loads(found.stdout)
    assert str(installed.parent) in where["service"] and str(ROOT) not in where["service"]
    assert {"paper-accel-72.yaml", "accel-24.yaml", "parts", "stations"} <= set(where["profiles"])
    assert "index.html" in where["web"]
    version = turncal(installed, outside, "--version")
    assert version.returncode == 0 and version.stdout.split()[-1][0].isdigit(), version
    listing = turncal(installed, outside, "profile", "list")
    assert listing.returncode == 0, listing.stderr
    assert "paper-accel-72" in listing.stdout and "shipped" in listing.stdout
    parts = turncal(installed, outside, "parts", "list")
    assert parts.returncode == 0 and "SIM-IMU" in parts.stdout, parts


def test_demo_then_a_lot_report_from_the_installed_wheel(installed: Path, outside: Path) -> None:
    db = str(outside / "demo.sqlite")
    demo = turncal(installed, outside, "demo", "--speed", SPEED, "--db", db, "--json", "-")
    assert demo.returncode in (0, 1), demo.stderr[-3000:]  # 1: a unit failed its limits
    result = json.loads(demo.stdout)
    assert len(result["units"]) == 2
    assert all(unit["verdict"] in ("passed", "failed") for unit in result["units"])
    lot = result["units"][0]["lot"]
    report = turncal(installed, outside, "report", "--lot", lot, "--format", "html", "--db", db)
    assert report.returncode == 0, report.stderr
    (page,) = outside.glob("report-*.html")
    assert lot in page.read_text(encoding="utf-8")


@pytest.fixture
def served(installed: Path, outside: Path) -> Iterator[tuple[str, str]]:
    """``turncal serve --sim`` from the wheel; (its url, a station key)."""
    db = str(outside / "serve.sqlite")
    key = turncal(installed, outside, "keys", "create", "--role", "station", "--db", db)
    assert key.returncode == 0, key.stderr
    command = [str(installed / "turncal"), "serve", "--sim", "--speed", SPEED, "--port", "0"]
    process = subprocess.Popen(
        [*command, "--db", db],
        cwd=outside,
        env=clean_environment(outside),
        stdout=subprocess.PIPE,
        text=True,
    )
    assert process.stdout is not None
    try:
        ready, _, _ = select.select([process.stdout], [], [], 120.0)  # a bound on start-up
        line = json.loads(process.stdout.readline() if ready else "{}")
        yield line["url"], key.stdout.strip()
    finally:
        process.terminate()
        process.wait(60)


def test_serve_from_the_installed_wheel_shows_the_dashboard_and_completes_a_run(
    served: tuple[str, str],
) -> None:
    url, key = served
    page = httpx.get(f"{url}/")
    assert page.status_code == 200 and "<html" in page.text.lower()
    headers = {"Authorization": f"Bearer {key}"}
    body = {
        "slots": [{"slot": 1, "serial": "0000A001"}, {"slot": 2, "serial": "0000A002"}],
        "lot": "L-WHEEL",
        "part": "SIM-IMU",
        "profiles": ["accel-24", "gyro-quick"],
    }
    started = httpx.post(f"{url}/api/v1/runs", json=body, headers=headers)
    assert started.status_code == 201, started.text
    run_id = started.json()["id"]
    deadline = time.monotonic() + COMMAND_TIMEOUT_S
    status = "queued"
    while status in ("queued", "running") and time.monotonic() < deadline:
        time.sleep(1.0)
        status = httpx.get(f"{url}/api/v1/runs/{run_id}", headers=headers).json()["status"]
    assert status == "completed"
