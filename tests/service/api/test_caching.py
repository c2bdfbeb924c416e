"""Strong ETags, cache headers and conditional GET on calibration versions and their exports."""

from __future__ import annotations

import dataclasses
from collections.abc import Iterator

import pytest
from typer.testing import CliRunner

from tests.support.service import SPEED, LiveService, running_service
from tests.support.store import PROFILES, calibration, window
from turncal.service.api.caching import IMMUTABLE, REVALIDATE, none_match, strong_etag
from turncal.service.calibration.export_formats import EXPORT_FORMATS
from turncal.service.calibration.records import ParameterEstimate
from turncal.service.cli import app
from turncal.service.plans.parts import PARAMETER_NAMES
from turncal.service.serve import simulated_bench
from turncal.service.store.runs import SlotRequest

SERIAL = "C0001"
VERSION_PATH = f"/api/v1/units/{SERIAL}/calibrations/1"


@pytest.fixture(scope="module")
def calibrated(tmp_path_factory: pytest.TempPathFactory) -> Iterator[LiveService]:
    """A service whose store holds one unit with one calibration version, made in lot L-C1."""
    folder = tmp_path_factory.mktemp("caching")
    with simulated_bench(SPEED) as station, running_service(station, folder) as service:
        store = service.store
        store.add_unit(SERIAL, "PART-C", "L-C1")
        run_id = store.create_run(
            station.name, PROFILES, "ab12", {}, [SlotRequest(1, SERIAL, "L-C1", "PART-C")]
        )
        ids = store.add_windows([window(run_id, 1, sequence) for sequence in range(3)])
        store.set_run_status(run_id, "running")
        record = calibration(SERIAL, run_id, ids)
        every = {
            name: ParameterEstimate(float(name.endswith(("xx", "yy", "zz"))), 1e-5)
            for name in PARAMETER_NAMES
        }
        store.add_calibration(dataclasses.replace(record, params=every))
        store.set_run_status(run_id, "completed")
        yield service


@pytest.mark.parametrize("export_format", ["json", "csv", "c"])
def test_an_export_is_immutable_and_answered_304_when_the_client_has_it(
    calibrated: LiveService, export_format: str
) -> None:
    path = f"{VERSION_PATH}/export"
    with calibrated.client("station") as client:
        first = client.get(path, params={"format": export_format})
        etag = first.headers["etag"]
        again = client.get(path, params={"format": export_format}, headers={"If-None-Match": etag})
        weak = client.get(
            path, params={"format": export_format}, headers={"If-None-Match": f'"x", W/{etag}'}
        )
        other = client.get(path, params={"format": export_format}, headers={"If-None-Match": '"x"'})
    assert first.status_code == 200
    assert first.headers["cache-control"] == IMMUTABLE
    assert etag == strong_etag(first.content)
    assert (again.status_code, again.content, again.headers["etag"]) == (304, b"", etag)
    assert again.headers["cache-control"] == IMMUTABLE
    assert "content-length" not in again.headers or again.headers["content-length"] == "0"
    assert weak.status_code == 304
    assert (other.status_code, other.content) == (200, first.content)


def test_formats_have_their_own_tags(calibrated: LiveService) -> None:
    path = f"{VERSION_PATH}/export"
    with calibrated.client("station") as client:
        tags = {
            client.get(path, params={"format": f}).headers["etag"] for f in ("json", "csv", "c")
        }
    assert len(tags) == 3


def test_an_export_keeps_the_lot_the_version_was_made_in(calibrated: LiveService) -> None:
    """A unit registered in another lot since: its version's export, and tag, do not change."""
    path = f"{VERSION_PATH}/export"
    with calibrated.client("station") as client:
        before = client.get(path)
        calibrated.store.add_unit(SERIAL, "PART-C", "L-C2")
        try:
            after = client.get(path, headers={"If-None-Match": before.headers["etag"]})
        finally:
            calibrated.store.add_unit(SERIAL, "PART-C", "L-C1")
    assert before.json()["lot"] == "L-C1"
    assert after.status_code == 304


def test_a_version_view_is_revalidated_and_its_tag_follows_its_approval(
    calibrated: LiveService,
) -> None:
    with calibrated.client("technician") as client:
        first = client.get(VERSION_PATH)
        etag = first.headers["etag"]
        unchanged = client.get(VERSION_PATH, headers={"If-None-Match": etag})
        approved = client.post(f"{VERSION_PATH}/approve", json={"reason": "checked"})
        changed = client.get(VERSION_PATH, headers={"If-None-Match": etag})
        history = client.get(f"/api/v1/units/{SERIAL}/calibrations")
    assert first.headers["cache-control"] == REVALIDATE
    assert unchanged.status_code == 304
    assert approved.status_code == 200, approved.text
    assert "etag" not in approved.headers  # a POST's answer is not a cacheable representation
    assert changed.status_code == 200
    assert changed.json()["approval"] == "approved"
    assert changed.headers["etag"] not in (etag, None)
    assert history.headers["cache-control"] == REVALIDATE


def test_lists_and_problems_carry_no_tag(calibrated: LiveService) -> None:
    with calibrated.client("station") as client:
        runs = client.get("/api/v1/runs")
        missing = client.get(f"/api/v1/units/{SERIAL}/calibrations/7/export")
    assert runs.status_code == 200 and "etag" not in runs.headers
    assert missing.status_code == 404 and "etag" not in missing.headers


@pytest.mark.parametrize(
    ("header", "matches"),
    [
        ('"abc"', True),
        ('W/"abc"', True),
        ('"x", "abc"', True),
        ("*", True),
        ('"abcd"', False),
        ("abc", False),
        ("", False),
    ],
)
def test_if_none_match_is_compared_as_rfc_9110_asks(header: str, matches: bool) -> None:
    assert none_match(header, '"abc"') is matches


@pytest.mark.parametrize("export_format", EXPORT_FORMATS)
def test_the_cli_exports_the_bytes_the_api_serves(
    calibrated: LiveService, export_format: str
) -> None:
    db = str(calibrated.store._engine.url.database)  # the file the service has open
    with calibrated.client("station") as client:
        served = client.get(f"{VERSION_PATH}/export", params={"format": export_format})
    exported = CliRunner().invoke(
        app, ["export", SERIAL, "--format", export_format, "--out", "-", "--db", db]
    )
    assert exported.exit_code == 0, exported.output
    assert exported.stdout_bytes == served.content
    notes = [line.removeprefix("note: ") for line in exported.stderr.splitlines()]
    assert served.headers.get("turncal-export-notes", "") == "; ".join(
        line for line in notes if line
    )
