"""A lot's report over HTTP: the three formats, how each is offered, and the refusals."""

from __future__ import annotations

import csv
import io
from typing import Any

import pytest

from tests.support.service import LiveService, assert_problem
from turncal.service.reports import MEDIA_TYPES, ReportFormat, report_filename
from turncal.service.sim.lot import add_simulated_lot

pytestmark = pytest.mark.system  # whole calibrations, processes or the browser

FORMATS: tuple[ReportFormat, ...] = ("html", "pdf", "csv")


def lot_of(run: dict[str, Any]) -> str:
    lots = {slot["lot"] for slot in run["slots"]}
    assert len(lots) == 1, lots
    lot: str = lots.pop()
    return lot


def disposition(header: str) -> tuple[str, dict[str, str]]:
    """A Content-Disposition header as its kind and its parameters (quotes removed)."""
    kind, *parameters = (part.strip() for part in header.split(";"))
    pairs = (parameter.partition("=") for parameter in parameters)
    return kind, {name.strip(): value.strip().strip('"') for name, _, value in pairs}


@pytest.mark.parametrize("report_format", FORMATS)
def test_each_format_is_served_with_its_media_type_and_disposition(
    live: LiveService, completed_run: dict[str, Any], report_format: ReportFormat
) -> None:
    lot = lot_of(completed_run)
    with live.client("station") as client:
        response = client.get(f"/api/v1/lots/{lot}/report", params={"format": report_format})
    assert response.status_code == 200, response.text
    assert response.headers["content-type"] == MEDIA_TYPES[report_format]
    kind, parameters = disposition(response.headers["content-disposition"])
    assert kind == ("inline" if report_format == "html" else "attachment")
    assert parameters.get("filename") == report_filename(lot, report_format)
    if report_format == "pdf":
        assert response.content.startswith(b"%PDF-")
    if report_format == "html":
        assert response.text.startswith("<!DOCTYPE html>") and f"Lot {lot}" in response.text


def test_html_is_the_default_format(live: LiveService, completed_run: dict[str, Any]) -> None:
    with live.client("station") as client:
        response = client.get(f"/api/v1/lots/{lot_of(completed_run)}/report")
    assert response.status_code == 200, response.text
    assert response.headers["content-type"] == MEDIA_TYPES["html"]


def test_the_csv_has_a_row_per_unit_of_the_run(
    live: LiveService, completed_run: dict[str, Any]
) -> None:
    lot = lot_of(completed_run)
    with live.client("station") as client:
        response = client.get(f"/api/v1/lots/{lot}/report", params={"format": "csv"})
    assert response.status_code == 200, response.text
    rows = list(csv.DictReader(io.StringIO(response.text)))
    versions = {slot["serial"]: slot["calibration"]["version"] for slot in completed_run["slots"]}
    assert sorted(row["serial"] for row in rows) == sorted(versions)
    for row in rows:
        assert (row["lot"], row["version_role"]) == (lot, "reported")
        assert int(row["version"]) == versions[row["serial"]]


def test_an_unknown_lot_is_a_404_naming_it(live: LiveService) -> None:
    with live.client("station") as client:
        for report_format in FORMATS:
            response = client.get(
                "/api/v1/lots/L-NO-SUCH-LOT/report", params={"format": report_format}
            )
            assert "L-NO-SUCH-LOT" in str(assert_problem(response, 404)["detail"])


def test_an_unknown_format_is_a_422(live: LiveService, completed_run: dict[str, Any]) -> None:
    with live.client("station") as client:
        response = client.get(
            f"/api/v1/lots/{lot_of(completed_run)}/report", params={"format": "docx"}
        )
    assert_problem(response, 422)


def test_a_report_needs_a_key(live: LiveService, completed_run: dict[str, Any]) -> None:
    with live.client() as client:
        response = client.get(f"/api/v1/lots/{lot_of(completed_run)}/report")
    assert_problem(response, 401)


def test_a_lot_without_calibrations_is_a_404_and_one_mixing_parts_a_409(
    live: LiveService,
) -> None:
    live.store.add_unit("RPT-EMPTY-1", "SIM-IMU", "L-RPT-EMPTY")
    live.store.add_unit("RPT-MIXED-1", "SIM-IMU", "L-RPT-MIXED")
    live.store.add_unit("RPT-MIXED-2", "OTHER-IMU", "L-RPT-MIXED")
    with live.client("station") as client:
        empty = client.get("/api/v1/lots/L-RPT-EMPTY/report", params={"format": "pdf"})
        mixed = client.get("/api/v1/lots/L-RPT-MIXED/report", params={"format": "pdf"})
    assert "no calibration" in str(assert_problem(empty, 404)["detail"])
    detail = str(assert_problem(mixed, 409)["detail"])
    assert "OTHER-IMU" in detail and "SIM-IMU" in detail


def test_a_lot_named_with_a_slash_is_reachable(live: LiveService) -> None:
    """A run body may name lot "2026/W50"; its routes take it as %2F."""
    add_simulated_lot(live.store, "2026/W50", 3, seed=3)
    with live.client("station") as client:
        units = client.get("/api/v1/lots/2026%2FW50/units")
        report = client.get("/api/v1/lots/2026%2FW50/report", params={"format": "csv"})
        missing = client.get("/api/v1/lots/2026%2FW51/report")
    assert units.status_code == 200, units.text
    assert sorted(unit["serial"] for unit in units.json()) == sorted(
        unit["serial"] for unit in live.store.units() if unit["lot"] == "2026/W50"
    )
    assert len(units.json()) == 3
    assert report.status_code == 200, report.text
    assert len(list(csv.DictReader(io.StringIO(report.text)))) == 3
    assert "2026/W51" in str(assert_problem(missing, 404)["detail"])
