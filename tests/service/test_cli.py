"""The command-line contract (docs/design.md section 8): exit codes, --json, what goes to
stdout and stderr, the environment variables, the search-path listings."""

import dataclasses
import hashlib
import json
import socket
import subprocess
import sys
from importlib.metadata import version
from pathlib import Path

import numpy as np
import pytest
from click.testing import Result
from typer.testing import CliRunner

from tests.support.store import PROFILES, calibration
from turncal.service.cli import app
from turncal.service.cli.output import result_json, run_exit_code
from turncal.service.plans.search_path import shipped_folder
from turncal.service.sim.demo import SimulatorProcess
from turncal.service.station.raw_file import read_raw
from turncal.service.station.runner import RunResult
from turncal.service.station.simulated_bench import file_truths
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

# Limits no simulated unit meets: every bias within 1 ug or 0.01 deg/h of zero.
TIGHT_PART = """\
part: TIGHT-1
limits_version: 1
params:
  accel.b: [-0.001, 0.001]
  gyro.b: [-0.01, 0.01]
  accel.K.diag: [-18000, 18000]
  accel.K.off: [-12, 12]
  gyro.K.diag: [-18000, 18000]
  gyro.K.off: [-12, 12]
"""

# The middle axis stops at +-90 deg: paper-accel-72 goes to 95.
MIDDLE_LIMITS = "[turntable.limits.middle]\nposition_min_deg = -90.0\nposition_max_deg = 90.0\n"

QUICK_PLAN = ["--profile", "accel-24", "--profile", "gyro-quick"]


@pytest.fixture(autouse=True)
def environment(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """No turncal variable from the caller's shell, and a default database inside tmp_path."""
    for name in ("TURNCAL_DB", "TURNCAL_CONFIG", "TURNCAL_PROFILES", "TURNCAL_PARTS"):
        monkeypatch.delenv(name, raising=False)
    monkeypatch.setenv("XDG_DATA_HOME", str(tmp_path / "data"))


def station_file(folder: Path, text: str = STATION) -> Path:
    path = folder / "station.toml"
    path.write_text(text)
    return path


def closed_port() -> int:
    """A loopback port nothing listens on (taken free, then released)."""
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        port: int = probe.getsockname()[1]
    return port


def table_rows(text: str) -> list[list[str]]:
    """The cells of each row of a table printed by rich (single-word cells)."""
    return [line.replace("│", " ").split() for line in text.splitlines() if "│" in line]


def one_error_line(result: Result) -> str:
    """The single ``error: ...`` line a failed command leaves on stderr (and nothing on stdout)."""
    lines = result.stderr.strip().splitlines()
    assert result.stdout == "" and len(lines) == 1, result.output
    assert lines[0].startswith("error: "), result.stderr
    return lines[0]


# -- the program -----------------------------------------------------------------


def test_version_is_the_installed_distributions() -> None:
    result = runner.invoke(app, ["--version"])
    assert result.exit_code == 0, result.output
    assert result.stdout == f"turncal {version('turncal')}\n"


def test_help_states_the_exit_codes() -> None:
    result = runner.invoke(app, ["--help"])
    assert result.exit_code == 0, result.output
    for line in (
        "0  every unit passed",
        "1  a unit or slot failed",
        "2  usage or configuration error",
        "3  hardware or runtime fault",
    ):
        assert line in result.stdout


def test_a_bad_option_is_a_usage_error() -> None:
    result = runner.invoke(app, ["units", "--no-such-option"])
    assert result.exit_code == 2
    assert "--no-such-option" in result.stderr and result.stdout == ""


# -- profile check ---------------------------------------------------------------


def test_profile_check_prints_rank_condition_and_time() -> None:
    result = runner.invoke(app, ["profile", "check", "paper-accel-72"])
    assert result.exit_code == 0, result.output
    assert "accel: 72 windows, rank 4, condition 3.61" in result.stdout
    assert "total run time" in result.stdout


def test_profile_check_shows_both_modes_and_judges_a_target() -> None:
    """The paper's own plans reach the paper's target in either mode; the quick plan's gyro
    K sigmas miss it in the windows mode (exit 1 when that is the mode asked for)."""
    paper = runner.invoke(
        app, ["profile", "check", "paper-accel-72", "paper-gyro-21", "--target", "paper"]
    )
    assert paper.exit_code == 0, paper.output
    assert "windows mode reaches it: K sigma up to 1.00x" in paper.stdout
    assert "samples mode reaches it" in paper.stdout
    rows = [line for line in paper.stdout.splitlines() if "│ x " in line and "samples" in line]
    assert len(rows) == 2  # a samples row per triad (the accel's from its rate windows too)
    quick = ["profile", "check", "accel-24", "gyro-quick", "--target", "paper"]
    windows = runner.invoke(app, [*quick, "--mode", "windows"])
    assert windows.exit_code == 1
    assert "windows mode misses it" in windows.stdout
    assert "gyro.K." in windows.stdout.split("windows mode misses it")[1].splitlines()[0]
    bad = runner.invoke(app, [*quick, "--mode", "fast"])
    assert bad.exit_code == 2


def test_profile_check_rejects_a_rank_deficient_plan(tmp_path: Path) -> None:
    plan = tmp_path / "flat.yaml"
    steps = "\n".join(f"  - static: {{angles_deg: [{k * 10}, 0, 0]}}" for k in range(6))
    plan.write_text(f"name: flat\ndescription: outer only\nsteps:\n{steps}\n")
    result = runner.invoke(app, ["profile", "check", str(plan)])
    assert result.exit_code == 1
    assert "accel: design matrix has rank 1 < 4" in result.stderr


def test_unknown_profile_is_a_one_line_usage_error() -> None:
    result = runner.invoke(app, ["profile", "check", "no-such-plan"])
    assert result.exit_code == 2
    assert "no-such-plan" in one_error_line(result)


def test_an_unreadable_noise_spec_is_a_usage_error() -> None:
    result = runner.invoke(app, ["profile", "check", "accel-24", "--imu-noise", "accel_ug=lots"])
    assert result.exit_code == 2
    assert "accel_ug: 'lots' is not a number" in one_error_line(result)


def test_turncal_config_is_the_station_of_profile_check(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setenv("TURNCAL_CONFIG", str(station_file(tmp_path, STATION + MIDDLE_LIMITS)))
    result = runner.invoke(app, ["profile", "check", "paper-accel-72"])
    assert result.exit_code == 1
    assert "middle" in result.stderr and "95" in result.stderr


# -- where a run happens -----------------------------------------------------------


@pytest.mark.parametrize(
    ("command", "message"),
    [
        (["run", *QUICK_PLAN, "--serial", "1=0388A1F2"], "no station file: give --config FILE"),
        (["serve", "--port", "0"], "no station file: give --config FILE"),
        (["run", *QUICK_PLAN, "--serial", "1=0388A1F2", "--sim", "--config"], "exclude each other"),
        (["serve", "--sim", "--config"], "exclude each other"),
        (["serve", "--speed", "5", "--config"], "--speed: only for the simulated bench"),
        (
            ["run", *QUICK_PLAN, "--serial", "1=X", "--sim", "--turntable", "acl+/dev/null"],
            "not with --sim",
        ),
        (["run", *QUICK_PLAN, "--serial", "one=X", "--sim"], "expected SLOT=SERIAL"),
        (["run", "--sim", "--serial", "1=X"], "give --profile and --serial (or --resume RUN_ID)"),
        (["run", "--resume", "1", *QUICK_PLAN, "--sim"], "give no --profile, --serial"),
    ],
)
def test_run_and_serve_refuse_a_missing_or_doubled_bench(
    tmp_path: Path, command: list[str], message: str
) -> None:
    if command[-1] == "--config":
        command = [*command, str(station_file(tmp_path))]
    result = runner.invoke(app, [*command, "--db", str(tmp_path / "db.sqlite")])
    assert result.exit_code == 2
    assert message in one_error_line(result)
    if message.startswith("no station file"):
        assert "TURNCAL_CONFIG" in result.stderr and "--sim" in result.stderr
    assert not (tmp_path / "db.sqlite").exists()


def test_a_bad_station_file_is_a_usage_error(tmp_path: Path) -> None:
    station = station_file(tmp_path, STATION + "colour = 'blue'\n")
    arguments = ["run", *QUICK_PLAN, "--serial", "1=0388A1F2", "--config", str(station)]
    result = runner.invoke(app, [*arguments, "--db", str(tmp_path / "db.sqlite")])
    assert result.exit_code == 2
    assert str(station) in one_error_line(result) and "colour" in result.stderr


def test_an_unknown_part_is_refused_before_anything_moves(tmp_path: Path) -> None:
    db = tmp_path / "db.sqlite"
    arguments = ["run", "--profile", "accel-24", "--serial", "1=0388A1F2", "--part", "NO-SUCH"]
    result = runner.invoke(app, [*arguments, "--sim", "--db", str(db)])
    assert result.exit_code == 2
    assert "unknown part 'NO-SUCH'" in one_error_line(result)
    with Store.open(db) as store:
        assert store.runs() == []


def test_plan_beyond_the_table_limits_is_refused_before_anything_moves(tmp_path: Path) -> None:
    station = station_file(tmp_path, STATION + MIDDLE_LIMITS)
    db = tmp_path / "db.sqlite"
    arguments = ["run", "--profile", "paper-accel-72", "--profile", "gyro-quick"]
    arguments += ["--serial", "1=0388A1F2", "--config", str(station), "--db", str(db)]
    refused = runner.invoke(app, arguments)
    assert refused.exit_code == 2 and "plan refused" in one_error_line(refused)
    listed = runner.invoke(app, ["units", "--db", str(db)])
    assert "0388A1F2" not in listed.stdout


def test_a_table_that_does_not_answer_is_a_runtime_fault(tmp_path: Path) -> None:
    port = closed_port()
    hardware = STATION.replace(
        'driver = "sim"', f'driver = "acl"\nurl = "socket://127.0.0.1:{port}"'
    )
    hardware = hardware.replace(
        'format = "sim"', f'format = "xsens"\nurl = "socket://127.0.0.1:{port}"'
    )
    arguments = [
        "run",
        *QUICK_PLAN,
        "--serial",
        "1=0388A1F2",
        "--config",
        str(station_file(tmp_path, hardware)),
    ]
    arguments += ["--turntable", f"acl+socket://127.0.0.1:{port}"]
    db = tmp_path / "db.sqlite"
    result = runner.invoke(app, [*arguments, "--db", str(db), "--json", "-"])
    assert result.exit_code == 3, result.output
    assert result.stdout == ""
    assert f"127.0.0.1:{port}" in result.stderr.strip().splitlines()[-1]
    with Store.open(db) as store:
        (run,) = store.runs()
    assert run.status == "failed"


@pytest.mark.system
def test_a_run_failed_on_an_absent_table_resumes_once_it_answers(tmp_path: Path) -> None:
    """``turncal run`` with no table there fails (exit 3); once ``turncal sim`` serves the
    station's ports, ``turncal run --resume`` completes it within 4 sigma. A completed run
    cannot be resumed."""
    table_port, imu_port = closed_port(), closed_port()
    wired = STATION.replace(
        'driver = "sim"', f'driver = "acl"\nurl = "socket://127.0.0.1:{table_port}"'
    ).replace(
        'format = "sim"',
        f'format = "xsens"\nurl = "socket://127.0.0.1:{imu_port}"\nsim_serial = "0388A1F2"',
    )
    station = station_file(tmp_path, wired)
    db = str(tmp_path / "db.sqlite")
    common = ["--config", str(station), "--db", db]
    failed = runner.invoke(app, ["run", *QUICK_PLAN, "--serial", "1=0388A1F2", *common])
    assert failed.exit_code == 3, failed.output
    simulator = SimulatorProcess(station, tmp_path / "truth.json")
    try:
        resumed = runner.invoke(app, ["run", "--resume", "1", *common, "--json", "-"])
    finally:
        truth = simulator.stop()
    assert resumed.exit_code == 0, resumed.output
    assert json.loads(resumed.stdout)["run_id"] == 1
    with Store.open(db) as store:
        run = store.run(1)
        assert run.status == "completed"
        truths = file_truths(truth, store, 1)
        record = store.calibration("0388A1F2")
    errors = [(v.estimate - truths[1][name]) / v.sigma for name, v in record.params.items()]
    assert len(errors) == 24 and np.max(np.abs(errors)) < 4.0, np.round(errors, 1)
    again = runner.invoke(app, ["run", "--resume", "1", *common])
    assert again.exit_code == 2
    assert "only a failed or interrupted run can be resumed" in one_error_line(again)


@pytest.mark.system
def test_serve_on_a_port_in_use_is_a_runtime_fault(tmp_path: Path) -> None:
    command = [sys.executable, "-m", "turncal.service.cli", "serve"]
    command += ["--config", str(station_file(tmp_path)), "--db", str(tmp_path / "db.sqlite")]
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        finished = subprocess.run(
            [*command, "--port", str(port)], capture_output=True, text=True, timeout=120
        )
    assert finished.returncode == 3, finished.stderr
    assert finished.stdout == ""
    last = finished.stderr.strip().splitlines()[-1]
    assert last == f"error: the service could not start on 127.0.0.1:{port}"


# -- the database ------------------------------------------------------------------


def test_turncal_db_and_the_default_database(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    created = runner.invoke(app, ["keys", "create", "--role", "admin", "--name", "by-default"])
    assert created.exit_code == 0, created.output
    assert (tmp_path / "data" / "turncal" / "turncal.sqlite").is_file()
    monkeypatch.setenv("TURNCAL_DB", str(tmp_path / "chosen.sqlite"))
    created = runner.invoke(app, ["keys", "create", "--role", "admin", "--name", "by-variable"])
    assert created.exit_code == 0, created.output
    listed = runner.invoke(app, ["keys", "list"])
    assert "by-variable" in listed.stdout and "by-default" not in listed.stdout
    with Store.open(tmp_path / "chosen.sqlite") as store:
        assert [key["name"] for key in store.api_keys()] == ["by-variable"]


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
        assert f"no database at {target}" in one_error_line(result)
        assert list(tmp_path.iterdir()) == []


def test_unknown_serial_and_unwritable_store(tmp_path: Path) -> None:
    db = tmp_path / "db.sqlite"
    Store.open(db).close()
    result = runner.invoke(app, ["show", "FFFFFFFF", "--db", str(db)])
    assert result.exit_code == 2 and "unknown unit serial FFFFFFFF" in one_error_line(result)
    blocker = tmp_path / "afile"
    blocker.write_text("")
    result = runner.invoke(app, ["keys", "create", "--role", "admin", "--db", str(blocker / "db")])
    assert result.exit_code == 2 and "cannot open store" in one_error_line(result)


def test_units_and_show_list_a_unit_whose_only_version_failed(tmp_path: Path, store: Store) -> None:
    store.add_unit("S-FAIL", "SIM-IMU", "L-1")
    store.add_unit("S-BARE", "SIM-IMU", "L-1")
    run_id = store.create_run(
        "st", PROFILES, "ab12", {}, [SlotRequest(1, "S-FAIL", "L-1", "SIM-IMU")]
    )
    failures = [{"check": "accel.b.x", "message": "accel.b.x outside"}]
    record = calibration("S-FAIL", run_id, [])
    store.add_calibration(dataclasses.replace(record, passed=False, failures=failures))
    assert store.active_version("S-FAIL") is None
    db = str(tmp_path / "turncal.sqlite")  # the store fixture's
    listed = runner.invoke(app, ["units", "--db", db])
    assert listed.exit_code == 0, listed.output
    rows = table_rows(listed.stdout)
    assert ["S-FAIL", "SIM-IMU", "L-1", "-", "v1", "failed"] in rows
    assert ["S-BARE", "SIM-IMU", "L-1", "-", "-", "-"] in rows
    shown = runner.invoke(app, ["show", "S-FAIL", "--db", db])
    assert shown.exit_code == 0, shown.output
    assert "no active version" in shown.stdout and "failed" in shown.stdout
    assert "*" not in shown.stdout


# -- the --json document ------------------------------------------------------------


def test_a_failed_slot_is_in_the_json_result_and_fails_the_run() -> None:
    judged = dataclasses.replace(calibration("0388A1F2", 7, []), version=1, passed=None)
    result = RunResult(
        run_id=7,
        calibrations={2: judged},
        failed_slots={1: "slot 1: IMU reports serial 0000BEEF, expected 0000A001"},
        lots={1: "L-7", 2: "L-7"},
    )
    payload = result_json(result, {1: "0000A001", 2: "0388A1F2"})
    first, second = payload["units"]
    assert first == {
        "slot": 1,
        "serial": "0000A001",
        "lot": "L-7",
        "verdict": "failed",
        "failures": [{"check": "slot", "message": result.failed_slots[1]}],
    }
    assert (second["slot"], second["verdict"], second["failures"]) == (2, "none", [])
    assert run_exit_code(result) == 1
    assert run_exit_code(dataclasses.replace(result, failed_slots={})) == 0


# -- search-path listings -----------------------------------------------------------


def test_profile_and_parts_lists_say_where_each_name_comes_from(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    own = tmp_path / "own"
    (own / "parts").mkdir(parents=True)
    shipped_profiles = shipped_folder("turncal.profiles")
    shipped_parts = shipped_folder("turncal.profiles.parts")
    (own / "accel-24.yaml").write_text((shipped_profiles / "accel-24.yaml").read_text())
    (own / "parts" / "SIM-IMU.yaml").write_text((shipped_parts / "SIM-IMU.yaml").read_text())
    variable = tmp_path / "variable"
    variable.mkdir()
    (variable / "TIGHT-1.yaml").write_text(TIGHT_PART)
    monkeypatch.setenv("TURNCAL_PARTS", str(variable))
    folders = '[folders]\nprofiles = ["own"]\nparts = ["own/parts"]\n'
    station = station_file(tmp_path, STATION.replace("[turntable]", folders + "[turntable]"))

    profiles = runner.invoke(app, ["profile", "list", "--config", str(station)])
    assert profiles.exit_code == 0, profiles.output
    lines = profiles.stdout.splitlines()
    assert lines[0].split() == ["name", "origin", "file"]
    accel = lines.index(next(line for line in lines if line.startswith("accel-24 ")))
    assert lines[accel].split() == ["accel-24", "station", "file", str(own / "accel-24.yaml")]
    assert lines[accel + 1].split() == [
        "shadows",
        str(shipped_profiles / "accel-24.yaml"),
        "(shipped)",
    ]
    assert [str(shipped_profiles / "gyro-quick.yaml")] == [
        line.split()[-1] for line in lines if line.startswith("gyro-quick ")
    ]

    monkeypatch.setenv("TURNCAL_CONFIG", str(station))
    parts = runner.invoke(app, ["parts", "list"])
    assert parts.exit_code == 0, parts.output
    rows = [line.split() for line in parts.stdout.splitlines()[1:]]
    assert rows == [
        ["SIM-IMU", "station", "file", str(own / "parts" / "SIM-IMU.yaml")],
        ["shadows", str(shipped_parts / "SIM-IMU.yaml"), "(shipped)"],
        ["SIM-IMU-MEMS", "shipped", str(shipped_parts / "SIM-IMU-MEMS.yaml")],
        ["TIGHT-1", "TURNCAL_PARTS", str(variable / "TIGHT-1.yaml")],
    ]


def test_a_profile_is_found_by_name_in_a_station_folder(tmp_path: Path) -> None:
    own = tmp_path / "own"
    own.mkdir()
    shipped = shipped_folder("turncal.profiles") / "gyro-quick.yaml"
    (own / "my-gyro.yaml").write_text(shipped.read_text().replace("gyro-quick", "my-gyro"))
    station = station_file(
        tmp_path, STATION.replace("[turntable]", '[folders]\nprofiles = ["own"]\n[turntable]')
    )
    result = runner.invoke(
        app, ["profile", "check", "accel-24", "my-gyro", "--config", str(station)]
    )
    assert result.exit_code == 0, result.output
    assert "gyro:" in result.stdout
    unknown = runner.invoke(app, ["profile", "check", "accel-24", "my-gyro"])
    assert unknown.exit_code == 2 and "unknown profile 'my-gyro'" in one_error_line(unknown)


# -- whole calibrations (system tier) ---------------------------------------------------


@pytest.mark.system
def test_run_writes_the_json_contract_to_stdout(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setenv("TURNCAL_CONFIG", str(station_file(tmp_path)))
    monkeypatch.setenv("TURNCAL_DB", str(tmp_path / "db.sqlite"))
    arguments = ["run", *QUICK_PLAN, "--serial", "1=0388A1F2", "--lot", "L-7"]
    result = runner.invoke(app, [*arguments, "--part", "SIM-IMU", "--json", "-"])
    assert result.exit_code == 0, result.output
    payload = json.loads(result.stdout)  # the whole of stdout: progress and tables are on stderr
    assert set(payload) == {"run_id", "units", "wall_s"}
    (unit,) = payload["units"]
    assert (unit["slot"], unit["serial"], unit["lot"], unit["version"]) == (1, "0388A1F2", "L-7", 1)
    assert (unit["verdict"], unit["failures"]) == ("passed", [])
    assert len(unit["params"]) == 24
    assert set(unit["params"]["gyro.K.zz"]) == {"estimate", "sigma", "true"}
    assert set(unit["residual_rms"]) == set(unit["condition"]) == {"accel", "gyro"}
    assert "serial 0388A1F2" in result.stderr and "gyro-quick step" in result.stderr
    shown = runner.invoke(app, ["show", "0388A1F2"])
    assert shown.exit_code == 0, shown.output
    assert "0388A1F2" in shown.stdout
    with Store.open(tmp_path / "db.sqlite") as store:
        (record,) = store.history("0388A1F2")
    # --part judges the unit against the part's limits file (the simulated truths lie
    # some 6 sigma of the truth spread inside SIM-IMU's limits).
    assert (record.part, record.passed, record.failures) == ("SIM-IMU", True, [])
    assert record.limits_version is not None


@pytest.mark.system
def test_a_unit_outside_its_part_limits_fails_the_run(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    parts = tmp_path / "parts"
    parts.mkdir()
    (parts / "TIGHT-1.yaml").write_text(TIGHT_PART)
    monkeypatch.setenv("TURNCAL_PARTS", str(parts))
    db, out = str(tmp_path / "db.sqlite"), tmp_path / "result.json"
    arguments = ["run", *QUICK_PLAN, "--serial", "1=0388A1F2", "--sim", "--speed", "200"]
    result = runner.invoke(app, [*arguments, "--part", "TIGHT-1", "--json", str(out), "--db", db])
    assert result.exit_code == 1, result.output
    (unit,) = json.loads(out.read_text())["units"]
    assert unit["verdict"] == "failed" and len(unit["params"]) == 24
    assert {"accel.b.x", "gyro.b.z"} <= {failure["check"] for failure in unit["failures"]}
    assert "slot 1: failed (part TIGHT-1); accel.b.x" in " ".join(result.stdout.split())
    listed = runner.invoke(app, ["units", "--db", db])
    assert listed.exit_code == 0, listed.output
    assert ["0388A1F2", "TIGHT-1", "-", "v1", "failed"] in table_rows(listed.stdout)
    shown = runner.invoke(app, ["show", "0388A1F2", "--db", db])
    assert shown.exit_code == 0 and "failed" in shown.stdout and "*" not in shown.stdout


@pytest.mark.system
def test_raw_samples_are_kept_with_their_hash(tmp_path: Path) -> None:
    db = tmp_path / "db.sqlite"
    arguments = ["run", *QUICK_PLAN, "--serial", "1=0388A1F2"]
    arguments += ["--config", str(station_file(tmp_path)), "--db", str(db)]
    assert runner.invoke(app, arguments).exit_code == 0
    with Store.open(db) as store:
        (run,) = store.runs()
        windows = store.windows(run.id)
    raw = Path(run.raw_path)
    assert raw.parent == tmp_path / "raw"
    assert hashlib.sha256(raw.read_bytes()).hexdigest() == run.raw_sha256
    contents = read_raw(raw)
    assert not contents.torn
    counter = contents.slots[1]["counter"]
    assert contents.slots[1]["angular_rate"].shape == (len(counter), 3)
    assert np.all(np.diff(counter) >= 1)  # as received: a simulator that fell behind skips
    assert len(counter) > sum(window.sample_count for window in windows)
