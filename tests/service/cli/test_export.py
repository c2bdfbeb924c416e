"""``turncal export``: a calibration version to a file or stdout, the API's formats."""

from __future__ import annotations

import csv
import dataclasses
import io
import json
from collections.abc import Iterator
from pathlib import Path

import pytest
from typer.testing import CliRunner

from tests.support.store import PROFILES, calibration, window
from turncal.service.calibration.records import ParameterEstimate
from turncal.service.cli import app
from turncal.service.plans.parts import PARAMETER_NAMES
from turncal.service.store import Store
from turncal.service.store.runs import SlotRequest

runner = CliRunner()


def estimate(name: str) -> float:
    """A value of each parameter that no other has; K near the identity."""
    return PARAMETER_NAMES.index(name) * 1e-4 + float(name[-2:] in ("xx", "yy", "zz"))


@pytest.fixture
def db(tmp_path: Path) -> Iterator[Path]:
    """A store with unit E0001 (one active version, made in lot L-E1, since moved to L-E2)
    and unit E0002 (one version, failed: none active)."""
    path = tmp_path / "turncal.sqlite"
    every = {name: ParameterEstimate(estimate(name), 1e-5) for name in PARAMETER_NAMES}
    with Store.open(path) as store:
        for serial in ("E0001", "E0002"):
            store.add_unit(serial, "PART-E", "L-E1")
        slots = [SlotRequest(1, "E0001", "L-E1", "PART-E"), SlotRequest(2, "E0002", "L-E1")]
        run_id = store.create_run("st", PROFILES, "ab12", {}, slots)
        for slot, serial in enumerate(("E0001", "E0002"), start=1):
            ids = store.add_windows([window(run_id, slot, sequence) for sequence in range(2)])
            record = dataclasses.replace(calibration(serial, run_id, ids), params=every)
            store.add_calibration(
                record if slot == 1 else dataclasses.replace(record, passed=False)
            )
        store.add_unit("E0001", "PART-E", "L-E2")
    yield path


def test_csv_and_json_on_stdout_hold_the_version(db: Path) -> None:
    as_csv = runner.invoke(
        app, ["export", "E0001", "--format", "csv", "--out", "-", "--db", str(db)]
    )
    as_json = runner.invoke(
        app, ["export", "E0001", "--format", "json", "--out", "-", "--db", str(db)]
    )
    assert as_csv.exit_code == 0 and as_json.exit_code == 0, as_csv.output + as_json.output
    rows = {row["parameter"]: row for row in csv.DictReader(io.StringIO(as_csv.stdout))}
    assert {name: float(rows[name]["estimate"]) for name in PARAMETER_NAMES} == {
        name: estimate(name) for name in PARAMETER_NAMES
    }
    document = json.loads(as_json.stdout)
    assert (document["serial"], document["version"], document["lot"]) == ("E0001", 1, "L-E1")


def test_the_default_file_is_named_after_the_version(
    db: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.chdir(tmp_path)
    result = runner.invoke(app, ["export", "E0001", "--format", "c", "--db", str(db)])
    assert result.exit_code == 0, result.output
    header = (tmp_path / "E0001-v1.h").read_text()
    assert "#define TURNCAL_CALIBRATION_VERSION 1" in header
    assert "E0001-v1.h" in result.stderr and result.stdout == ""


def test_a_unit_without_an_active_version_needs_one_named(db: Path) -> None:
    refused = runner.invoke(
        app, ["export", "E0002", "--format", "csv", "--out", "-", "--db", str(db)]
    )
    named = runner.invoke(
        app, ["export", "E0002", "--format", "csv", "--version", "1", "--out", "-", "--db", str(db)]
    )
    assert refused.exit_code != 0 and refused.stdout == ""
    assert "no active calibration version" in refused.stderr and "--version" in refused.stderr
    assert named.exit_code == 0, named.output


@pytest.mark.parametrize(
    ("arguments", "message"),
    [
        (["E0001", "--format", "csv", "--version", "3"], "has no version 3"),
        (["E9999", "--format", "csv"], "E9999"),
        (["E0001", "--format", "csv", "--out", "no/such/folder/x.csv"], "no/such/folder/x.csv"),
    ],
)
def test_a_missing_version_unit_or_folder_is_one_error_line(
    db: Path, arguments: list[str], message: str
) -> None:
    result = runner.invoke(app, ["export", *arguments, "--db", str(db)])
    assert result.exit_code != 0
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: ") and message in lines[0], result.stderr


def test_an_unknown_format_is_a_usage_error(db: Path) -> None:
    result = runner.invoke(app, ["export", "E0001", "--format", "xml", "--db", str(db)])
    assert result.exit_code == 2
    assert "xml" in result.output


@pytest.mark.parametrize(
    ("export_format", "filename"),
    [
        ("imucal", "E0001-v1.imucal.json"),
        ("imutk-accel", "E0001-v1.acc.calib"),
        ("imutk-gyro", "E0001-v1.gyro.calib"),
        ("ardupilot", "E0001-v1.parm"),
        ("px4", "E0001-v1.params"),
    ],
)
def test_a_tools_format_says_on_stderr_what_it_cannot_express(
    db: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch, export_format: str, filename: str
) -> None:
    monkeypatch.chdir(tmp_path)
    result = runner.invoke(app, ["export", "E0001", "--format", export_format, "--db", str(db)])
    assert result.exit_code == 0, result.output
    assert (tmp_path / filename).is_file()
    notes = [line for line in result.stderr.splitlines() if line.startswith("note: ")]
    if export_format in ("ardupilot", "px4"):
        assert any("misalignment not expressible" in line for line in notes), result.stderr
        assert any("no gyro scale parameter" in line for line in notes), result.stderr
    elif export_format == "imucal":
        assert any("K_ga" in line for line in notes), result.stderr
    else:
        assert notes == []
