"""The dashboard under test: the service, its keys, and where screenshots go."""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

from playwright.sync_api import Page

from tests.support.service import LiveService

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


def screenshot(page: Page, name: str, docs_name: str | None = None) -> None:
    """Save a full-page screenshot as tests/artifacts/NAME.png (and docs/DOCS_NAME.png on demand).

    The docs copy is written only when TURNCAL_SCREENSHOTS=docs (the README's pictures).
    """
    ARTIFACTS.mkdir(parents=True, exist_ok=True)
    page.screenshot(path=str(ARTIFACTS / f"{name}.png"), full_page=True)
    if docs_name and os.environ.get("TURNCAL_SCREENSHOTS") == "docs":
        DOCS.mkdir(exist_ok=True)
        page.screenshot(path=str(DOCS / f"{docs_name}.png"), full_page=True)
