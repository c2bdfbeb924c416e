"""The command-line contract: profile check, run --json, errors as one line."""

import dataclasses
import hashlib
import json
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from tests.service.store.test_store import PROFILES, calibration
from turncal.service.cli import app
from turncal.service.store import Store
from turncal.service.store.runs import SlotRequest

runner = CliRunner()

STATION = """
name = "cli-test"
[site]
latitude_deg = 44.82
height_m = 117.0
[turntable]
driver = "sim"
[sim]
speed = 200.0
[[slot]]
id = 1
format = "sim"
"""


def test_profile_check_prints_rank_condition_and_time() -> None:
    result = runner.invoke(app, ["profile", "check", "paper-accel-72"])
    assert result.exit_code == 0, result.output
    assert "accel: 72 windows, rank 4, condition 3.61" in result.output
    assert "total run time" in result.output


def test_profile_check_rejects_a_rank_deficient_plan(tmp_path: Path) -> None:
    plan = tmp_path / "flat.yaml"
    steps = "\n".join(f"  - static: {{angles_deg: [{k * 10}, 0, 0]}}" for k in range(6))
    plan.write_text(f"name: flat\ndescription: outer only\nsteps:\n{steps}\n")
    result = runner.invoke(app, ["profile", "check", str(plan)])
    assert result.exit_code == 1
    assert "accel: design matrix has rank 1 < 4" in result.output


def test_unknown_profile_is_a_one_line_error() -> None:
    result = runner.invoke(app, ["profile", "check", "no-such-plan"])
    assert result.exit_code == 2
    assert "no-such-plan" in result.output and len(result.output.strip().splitlines()) == 1


def test_run_writes_the_json_contract(tmp_path: Path) -> None:
    station = tmp_path / "station.toml"
    station.write_text(STATION)
    out = tmp_path / "result.json"
    arguments = [
        "run",
        "--profile",
        "accel-24",
        "--profile",
        "gyro-quick",
        "--serial",
        "1=0388A1F2",
    ]
    arguments += ["--config", str(station), "--lot", "L-7", "--part", "SIM-IMU"]
    result = runner.invoke(
        app, [*arguments, "--json", str(out), "--db", str(tmp_path / "db.sqlite")]
    )
    assert result.exit_code == 0, result.output
    payload = json.loads(out.read_text())
    assert set(payload) == {"run_id", "units", "wall_s"}
    unit = payload["units"][0]
    assert (unit["slot"], unit["serial"], unit["lot"], unit["version"]) == (1, "0388A1F2", "L-7", 1)
    assert len(unit["params"]) == 24
    assert set(unit["params"]["gyro.K.zz"]) == {"estimate", "sigma", "true"}
    assert set(unit["residual_rms"]) == set(unit["condition"]) == {"accel", "gyro"}
    shown = runner.invoke(app, ["show", "0388A1F2", "--db", str(tmp_path / "db.sqlite")])
    assert shown.exit_code == 0, shown.output
    assert "0388A1F2" in shown.output
    with Store.open(tmp_path / "db.sqlite") as store:
        (record,) = store.history("0388A1F2")
    # --part judges the unit against the part's limits file (the simulated truths lie
    # some 6 sigma of the truth spread inside SIM-IMU's limits).
    assert (record.part, record.passed, record.failures) == ("SIM-IMU", True, [])
    assert record.limits_version is not None


def test_an_unknown_part_is_refused_before_anything_moves(tmp_path: Path) -> None:
    db = tmp_path / "db.sqlite"
    arguments = ["run", "--profile", "accel-24", "--serial", "1=0388A1F2", "--part", "NO-SUCH"]
    result = runner.invoke(app, [*arguments, "--db", str(db)])
    assert result.exit_code == 2
    assert "unknown part 'NO-SUCH'" in result.output
    with Store.open(db) as store:
        assert store.runs() == []


@pytest.mark.parametrize(
    "command",
    [
        ["show", "FFFFFFFF"],
        ["units"],
        ["solve", "1"],
        ["report", "--lot", "L-1"],
        ["keys", "list"],
        ["keys", "revoke", "1"],
    ],
)
def test_reading_a_missing_database_is_an_error_that_creates_nothing(
    tmp_path: Path, command: list[str]
) -> None:
    db = tmp_path / "db.sqlite"
    for target in (str(db), f"sqlite:///{db}"):
        result = runner.invoke(app, [*command, "--db", target])
        assert result.exit_code == 2, result.output
        assert f"no database at {target}" in " ".join(result.output.split())
        assert list(tmp_path.iterdir()) == []


def test_unknown_serial_and_unwritable_store(tmp_path: Path) -> None:
    db = tmp_path / "db.sqlite"
    Store.open(db).close()
    result = runner.invoke(app, ["show", "FFFFFFFF", "--db", str(db)])
    assert result.exit_code == 2 and "unknown unit serial FFFFFFFF" in result.output
    blocker = tmp_path / "afile"
    blocker.write_text("")
    result = runner.invoke(app, ["keys", "create", "--role", "admin", "--db", str(blocker / "db")])
    assert result.exit_code == 2 and "cannot open store" in result.output


def test_plan_beyond_the_table_limits_is_refused_before_anything_moves(tmp_path: Path) -> None:
    station = tmp_path / "limited.toml"
    limits = "[turntable.limits.middle]\nposition_min_deg = -90.0\nposition_max_deg = 90.0\n"
    station.write_text(STATION + limits)
    result = runner.invoke(app, ["profile", "check", "paper-accel-72", "--config", str(station)])
    assert result.exit_code == 1
    assert "middle" in result.output and "95" in result.output
    db = tmp_path / "db.sqlite"
    arguments = ["run", "--profile", "paper-accel-72", "--profile", "gyro-quick"]
    arguments += ["--serial", "1=0388A1F2", "--config", str(station), "--db", str(db)]
    refused = runner.invoke(app, arguments)
    assert refused.exit_code == 2 and "plan refused" in refused.output
    listed = runner.invoke(app, ["units", "--db", str(db)])
    assert "0388A1F2" not in listed.output


def test_raw_samples_are_kept_with_their_hash(tmp_path: Path) -> None:
    station = tmp_path / "station.toml"
    station.write_text(STATION)
    db = tmp_path / "db.sqlite"
    arguments = ["run", "--profile", "accel-24", "--profile", "gyro-quick"]
    arguments += ["--serial", "1=0388A1F2", "--config", str(station), "--db", str(db)]
    assert runner.invoke(app, arguments).exit_code == 0
    store = Store.open(db)
    (run,) = store.runs()
    store.close()
    raw = Path(run.raw_path)
    assert raw.parent == tmp_path / "raw"
    assert hashlib.sha256(raw.read_bytes()).hexdigest() == run.raw_sha256
    with np.load(raw) as arrays:
        counter = arrays["slot1/counter"]
        assert arrays["slot1/angular_rate"].shape == (len(counter), 3)
        assert np.all(np.diff(counter) == 1)


def test_show_lists_a_unit_whose_only_version_failed(tmp_path: Path) -> None:
    db = tmp_path / "db.sqlite"
    with Store.open(db) as store:
        store.add_unit("S-FAIL", "SIM-IMU", "L-1")
        run_id = store.create_run(
            "st", PROFILES, "ab12", {}, [SlotRequest(1, "S-FAIL", "L-1", "SIM-IMU")]
        )
        failures = [{"check": "accel.b.x", "message": "accel.b.x outside"}]
        record = calibration("S-FAIL", run_id, [])
        store.add_calibration(dataclasses.replace(record, passed=False, failures=failures))
        assert store.active_version("S-FAIL") is None
    shown = runner.invoke(app, ["show", "S-FAIL", "--db", str(db)])
    assert shown.exit_code == 0, shown.output
    assert "S-FAIL" in shown.output and "failed" in shown.output
