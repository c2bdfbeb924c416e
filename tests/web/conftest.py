"""The station service on the simulated bench, a headless Chromium, and where screenshots go."""

from __future__ import annotations

import os
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import pytest
from playwright.sync_api import Browser, Page, ViewportSize, sync_playwright

from tests.service.api.conftest import LiveService, running_service
from turncal.service.serve import simulated_bench
from turncal.service.store.keys import issue_key

SPEED = 100.0  # simulated bench speed-up: a run takes seconds, slow enough to watch it move
CHROMIUM = Path("/usr/bin/chromium")  # Debian's chromium package
CHROMIUM_ARGS = [
    "--no-sandbox",
    "--disable-gpu",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--no-first-run",
    "--disable-quic",
]
DESKTOP = ViewportSize(width=1366, height=768)
ARTIFACTS = Path(__file__).resolve().parents[1] / "artifacts"
DOCS = Path(__file__).resolve().parents[2] / "docs"


@dataclass
class Dashboard:
    """The running service and the keys the browser tests sign in with (by name)."""

    service: LiveService
    technician_key: str
    station_key: str

    @property
    def url(self) -> str:
        return self.service.url


@pytest.fixture(scope="package")
def dashboard(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Dashboard]:
    folder = tmp_path_factory.mktemp("dashboard")
    with simulated_bench(SPEED) as station, running_service(station, folder) as service:
        _, technician_key = issue_key(service.store, "technician", "tina-technician")
        _, station_key = issue_key(service.store, "station", "line-1")
        yield Dashboard(service, technician_key, station_key)


@pytest.fixture(scope="package")
def browser() -> Iterator[Browser]:
    if not CHROMIUM.exists():
        pytest.fail(f"{CHROMIUM} is missing: install Debian's chromium (apt-get install chromium)")
    with sync_playwright() as playwright:
        launched = playwright.chromium.launch(executable_path=str(CHROMIUM), args=CHROMIUM_ARGS)
        yield launched
        launched.close()


@pytest.fixture
def page(browser: Browser) -> Iterator[Page]:
    context = browser.new_context(viewport=DESKTOP)
    opened = context.new_page()
    yield opened
    context.close()


def screenshot(page: Page, name: str, docs_name: str | None = None) -> None:
    """Save a full-page screenshot as tests/artifacts/NAME.png (and docs/DOCS_NAME.png on demand).

    The docs copy is written only when TURNCAL_SCREENSHOTS=docs (the README's pictures).
    """
    ARTIFACTS.mkdir(parents=True, exist_ok=True)
    page.screenshot(path=str(ARTIFACTS / f"{name}.png"), full_page=True)
    if docs_name and os.environ.get("TURNCAL_SCREENSHOTS") == "docs":
        DOCS.mkdir(exist_ok=True)
        page.screenshot(path=str(DOCS / f"{docs_name}.png"), full_page=True)
