"""The dashboard's static files at ``/``, behind the API: public, and the API unchanged."""

from __future__ import annotations

import logging
from collections.abc import Iterator
from pathlib import Path

import pytest
from fastapi.testclient import TestClient

from tests.support.service import assert_problem
from tests.support.stations import sim_station
from turncal.service.api.app import create_app
from turncal.service.serve import build_engine
from turncal.service.store import Store
from turncal.service.store.keys import issue_key

pytestmark = pytest.mark.system  # whole calibrations, processes or the browser

INDEX = "<!doctype html><title>turncal dashboard</title>"
SCRIPT = "console.log('station view');"


@pytest.fixture
def store(tmp_path: Path) -> Iterator[Store]:
    with Store.open(tmp_path / "turncal.sqlite") as opened:
        yield opened


def client_for(store: Store, folder: Path, web_dir: Path) -> TestClient:
    """An in-process client of the app (no lifespan: nothing here drives the table)."""
    return TestClient(create_app(build_engine(sim_station(), store, folder / "raw"), web_dir))


@pytest.fixture
def web_dir(tmp_path: Path) -> Path:
    folder = tmp_path / "web"
    (folder / "js").mkdir(parents=True)
    (folder / "index.html").write_text(INDEX, encoding="utf-8")
    (folder / "js" / "app.js").write_text(SCRIPT, encoding="utf-8")
    return folder


def test_the_dashboard_is_served_without_a_key(store: Store, tmp_path: Path, web_dir: Path) -> None:
    client = client_for(store, tmp_path, web_dir)
    index = client.get("/")
    assert index.status_code == 200 and index.text == INDEX
    assert index.headers["content-type"].startswith("text/html")
    script = client.get("/js/app.js")
    assert script.status_code == 200 and script.text == SCRIPT
    assert client.head("/").status_code == 200
    assert client.get("/index.html").text == INDEX


def test_the_api_keeps_its_routes_keys_and_problems(
    store: Store, tmp_path: Path, web_dir: Path
) -> None:
    client = client_for(store, tmp_path, web_dir)
    assert_problem(client.get("/api/v1/runs"), 401)
    key = issue_key(store, "station", "mount-test")[1]
    runs = client.get("/api/v1/runs", headers={"Authorization": f"Bearer {key}"})
    assert runs.status_code == 200 and runs.json() == []
    assert client.get("/api/v1/health").status_code == 200
    assert (
        "turncal_http_requests"
        in client.get("/metrics", headers={"Authorization": f"Bearer {key}"}).text
    )
    assert client.get("/docs").status_code == 200
    assert "/api/v1/lots" in client.get("/openapi.json").json()["paths"]
    assert_problem(client.get("/api/v1/no-such-route"), 401)  # the key first
    assert_problem(
        client.get("/api/v1/no-such-route", headers={"Authorization": f"Bearer {key}"}), 404
    )
    assert_problem(client.get("/no-such-page.html"), 404)


def test_a_post_to_a_page_is_refused_and_audited(
    store: Store, tmp_path: Path, web_dir: Path
) -> None:
    client = client_for(store, tmp_path, web_dir)
    refused = client.post("/index.html")
    assert refused.status_code == 405
    entry = store.audit(limit=1)[0]
    assert (entry["actor"], entry["method"], entry["path"], entry["status"]) == (
        "anonymous",
        "POST",
        "/index.html",
        405,
    )


def test_a_missing_dashboard_is_skipped_with_a_warning(
    store: Store, tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    missing = tmp_path / "no-web"
    with caplog.at_level(logging.WARNING, logger="turncal.service.api.app"):
        client = client_for(store, tmp_path, missing)
    assert any(str(missing) in record.getMessage() for record in caplog.records)
    assert_problem(client.get("/"), 404)
    assert client.get("/api/v1/health").status_code == 200
    assert not missing.exists()
