"""``turncal report``: the report written to a file, to stdout or under its default name;
an unknown or uncalibrated lot is a one-line error that writes nothing."""

import csv
import io
from pathlib import Path

import pytest
from typer.testing import CliRunner

from turncal.service.cli import app
from turncal.service.sim.lot import PART, add_simulated_lot
from turncal.service.store import Store

runner = CliRunner()
LOT = "L-CLI"
UNSAFE_LOT = "L/7 a"  # a slash and a space: not usable as such in a file name
COUNT = 5
SEED = 4242


@pytest.fixture
def db(tmp_path: Path) -> str:
    """A store holding two small simulated lots, and a lot of registered units only."""
    path = tmp_path / "store" / "turncal.sqlite"
    path.parent.mkdir()
    store = Store.open(path)
    try:
        add_simulated_lot(store, LOT, count=COUNT, seed=SEED, uncalibrated=1)
        add_simulated_lot(store, UNSAFE_LOT, count=2, seed=SEED)
        for index in range(3):
            store.add_unit(f"L-BARE-{index}", PART, "L-BARE")
    finally:
        store.close()
    return str(path)


def files_in(folder: Path) -> list[str]:
    return sorted(path.name for path in folder.iterdir() if path.is_file())


def test_pdf_to_a_named_file(db: str, tmp_path: Path) -> None:
    out = tmp_path / "lot.pdf"
    result = runner.invoke(
        app, ["report", "--lot", LOT, "--format", "pdf", "--out", str(out), "--db", db]
    )
    assert result.exit_code == 0, result.output
    document = out.read_bytes()
    assert document.startswith(b"%PDF-") and document.rstrip().endswith(b"%%EOF")
    assert str(out) in result.stderr and result.stdout == ""


def test_csv_to_stdout(db: str, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(tmp_path)
    result = runner.invoke(
        app, ["report", "--lot", LOT, "--format", "csv", "--out", "-", "--db", db]
    )
    assert result.exit_code == 0, result.output
    rows = list(csv.DictReader(io.StringIO(result.stdout)))
    assert sorted(row["serial"] for row in rows) == [f"{LOT}-{i:04d}" for i in range(COUNT)]
    assert [row["status"] for row in rows].count("not calibrated") == 1
    assert files_in(tmp_path) == []


@pytest.mark.parametrize(
    ("lot", "name"), [(LOT, "report-L-CLI.html"), (UNSAFE_LOT, "report-L_7_a.html")]
)
def test_html_under_its_default_name_in_the_working_directory(
    db: str, tmp_path: Path, monkeypatch: pytest.MonkeyPatch, lot: str, name: str
) -> None:
    monkeypatch.chdir(tmp_path)
    result = runner.invoke(app, ["report", "--lot", lot, "--db", db])
    assert result.exit_code == 0, result.output
    assert files_in(tmp_path) == [name]
    page = (tmp_path / name).read_text("utf-8")
    assert page.startswith("<!DOCTYPE html>") and f"Lot {lot}" in page


@pytest.mark.parametrize("lot", ["L-NOWHERE", "L-BARE"])
@pytest.mark.parametrize("report_format", ["html", "pdf", "csv"])
def test_a_lot_with_nothing_to_report_is_an_error_and_writes_nothing(
    db: str,
    tmp_path: Path,
    monkeypatch: pytest.MonkeyPatch,
    lot: str,
    report_format: str,
) -> None:
    monkeypatch.chdir(tmp_path)
    for out in ([], ["--out", "named.out"], ["--out", "-"]):
        arguments = ["report", "--lot", lot, "--format", report_format, *out, "--db", db]
        result = runner.invoke(app, arguments)
        assert result.exit_code == 2, result.output
        assert lot in result.stderr, result.stderr
        assert len(result.stderr.strip().splitlines()) == 1, result.stderr
        assert result.stdout == ""
        assert files_in(tmp_path) == []


def test_an_unknown_format_is_refused(
    db: str, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.chdir(tmp_path)
    result = runner.invoke(app, ["report", "--lot", LOT, "--format", "docx", "--db", db])
    assert result.exit_code == 2
    assert "docx" in result.output
    assert files_in(tmp_path) == []


def test_an_unwritable_out_file_is_a_one_line_error(tmp_path: Path) -> None:
    db = tmp_path / "db.sqlite"
    with Store.open(db) as store:
        add_simulated_lot(store, "L-OUT", 3, seed=5)
    target = tmp_path / "missing" / "report.pdf"
    result = runner.invoke(
        app, ["report", "--lot", "L-OUT", "--format", "pdf", "--out", str(target), "--db", str(db)]
    )
    assert result.exit_code == 2
    assert "cannot write the report to" in result.output and "missing" in result.output
    assert not target.parent.exists()
