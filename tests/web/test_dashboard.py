"""The dashboard in headless Chromium against the service on the simulated bench.

Each test asserts on what a technician sees (visible text), and saves a screenshot.
"""

from __future__ import annotations

import json
import re

import httpx
import pytest
from playwright.sync_api import Page, ViewportSize, expect

from tests.support.dashboard import Dashboard, screenshot
from tests.support.service import run_to_end, start_body
from turncal.service.serve import SIM_SERIALS

pytestmark = pytest.mark.system  # whole calibrations, processes or the browser
TABLET = ViewportSize(width=768, height=1024)
RUN_TIMEOUT_MS = 90_000  # a whole run at the test speed, paused once, with margin
STEP = re.compile(r"Step (\d+) of (\d+)")


def sign_in(page: Page, url: str, key: str) -> None:
    page.goto(f"{url}/#/station")
    page.fill("#api-key", key)
    page.click("button[type=submit]")
    expect(page.locator("#role")).to_contain_text("signed in")


def client(dashboard: Dashboard, key: str) -> httpx.Client:
    return httpx.Client(base_url=dashboard.url, headers={"Authorization": f"Bearer {key}"})


def step_number(page: Page) -> int:
    match = STEP.search(page.locator("#run-step").inner_text())
    assert match, page.locator("#run-step").inner_text()
    return int(match.group(1))


def completed_run_id(dashboard: Dashboard) -> int:
    """The newest completed run (one is run to its end through the API when there is none)."""
    with client(dashboard, dashboard.station_key) as api:
        runs = api.get("/api/v1/runs", params={"status": "completed", "limit": 1}).json()
        if runs:
            return int(runs[0]["id"])
        return int(run_to_end(api, start_body(lot="L-WEB"))["id"])


def test_a_wrong_key_is_refused_with_the_reason(page: Page, dashboard: Dashboard) -> None:
    page.goto(dashboard.url)
    page.fill("#api-key", "tc_00000000_not-a-key")
    page.click("button[type=submit]")
    message = page.locator("#signin-message")
    expect(message).to_contain_text("This key was refused (401)")
    expect(message).to_contain_text("not valid")
    expect(page.locator("#role")).to_be_hidden()
    screenshot(page, "signin-refused")


def test_the_station_view_follows_a_run_live_and_pauses_and_resumes(
    page: Page, dashboard: Dashboard
) -> None:
    sign_in(page, dashboard.url, dashboard.technician_key)
    angles = page.locator("#table-numbers table")
    expect(angles).to_contain_text("outer")
    angles_at_rest = angles.inner_text()
    with client(dashboard, dashboard.station_key) as api:
        started = api.post("/api/v1/runs", json=start_body(lot="L-WEB"))
    assert started.status_code == 201, started.text
    run_id = started.json()["id"]
    status = page.locator("#run-status")
    expect(page.locator("#current-run")).to_contain_text(f"Run {run_id}")
    expect(status).to_have_text("running", timeout=RUN_TIMEOUT_MS)
    first_step = step_number(page)
    expect(page.locator("#run-step")).not_to_have_text(
        re.compile(rf"Step {first_step} of"), timeout=RUN_TIMEOUT_MS
    )
    assert step_number(page) > first_step
    # the IMU links show each unit's sample rate on its own clock: the station's 100 Hz
    expect(page.locator("#imu-links")).to_contain_text("100.0", timeout=RUN_TIMEOUT_MS)
    expect(angles).not_to_have_text(angles_at_rest, timeout=RUN_TIMEOUT_MS)

    page.click("button[data-action=pause]")
    expect(status).to_have_text("paused", timeout=RUN_TIMEOUT_MS)
    paused_at = step_number(page)
    screenshot(page, "station", "station-view")
    page.click("button[data-action=resume]")
    expect(status).to_have_text("running", timeout=RUN_TIMEOUT_MS)
    expect(status).to_have_text("completed", timeout=RUN_TIMEOUT_MS)
    assert step_number(page) > paused_at
    expect(page.locator("#current-run")).to_contain_text("pass")


def test_the_run_view_shows_before_and_after_plots_and_the_parameters(
    page: Page, dashboard: Dashboard
) -> None:
    run_id = completed_run_id(dashboard)
    sign_in(page, dashboard.url, dashboard.technician_key)
    page.goto(f"{dashboard.url}/#/runs/{run_id}")
    expect(page.locator("#run-status")).to_have_text("completed")
    slots = page.locator("section.slot")
    expect(slots).to_have_count(len(SIM_SERIALS))
    first = slots.first
    accel = first.locator(".plots[data-triad=accel] svg.plot")
    gyro = first.locator(".plots[data-triad=gyro] svg.plot")
    expect(accel).to_have_count(3)
    expect(gyro).to_have_count(3)
    for axis in "xyz":
        expect(first.locator(".plots[data-triad=accel]")).to_contain_text(f"{axis} error (mg)")
        expect(first.locator(".plots[data-triad=gyro]")).to_contain_text(f"{axis} error (deg/h)")
    for plot in (accel.first, gyro.first):
        expect(plot).to_be_visible()
        expect(plot.locator(".plot-legend")).to_have_text(["before", "after"])
        for series in ("before", "after"):
            assert plot.locator(f"g[data-series={series}] circle").count() > 1
    parameters = first.locator("table.params")
    expect(parameters).to_contain_text("accel.b.x")
    expect(parameters).to_contain_text("gyro.K.zz")
    expect(parameters).to_contain_text("±")
    expect(first).to_contain_text("residual RMS")
    expect(first).to_contain_text("condition number")
    expect(first.locator(".verdict")).to_contain_text("pass")
    expect(page.locator("table.windows")).to_contain_text("accel-24")
    screenshot(page, "run", "run-view")
    page.set_viewport_size(TABLET)
    expect(first.locator(".plots[data-triad=gyro] svg.plot").first).to_be_visible()
    assert page.evaluate("document.documentElement.scrollWidth <= window.innerWidth")


def test_a_technician_approves_a_calibration_in_the_unit_view(
    page: Page, dashboard: Dashboard
) -> None:
    completed_run_id(dashboard)
    serial = SIM_SERIALS[1]
    sign_in(page, dashboard.url, dashboard.technician_key)
    page.goto(f"{dashboard.url}/#/units/{serial}")
    newest = page.locator("table.history tbody tr").first
    expect(newest.locator(".approval")).to_have_text("pending")
    newest.locator("button[data-action=approve]").click()
    expect(newest.locator(".approval")).to_have_text("approved")
    expect(newest).to_contain_text("tina-technician")
    expect(newest.locator("button[data-action=approve]")).to_have_count(0)
    screenshot(page, "unit")

    page.goto(f"{dashboard.url}/#/lots")
    lots = page.locator("main table")
    expect(lots).to_contain_text("L-WEB")
    screenshot(page, "lots")
    row = lots.locator("tr", has_text="L-WEB")
    with page.context.expect_page() as opened:
        row.get_by_role("button", name="HTML").click()
    report = opened.value
    expect(report.locator("h1")).to_have_text("Lot L-WEB: calibration report")
    expect(report.locator("img[alt^='histogram of']")).to_have_count(24)
    report.close()
    with page.expect_download() as download:
        row.get_by_role("button", name="PDF").click()
    assert download.value.suggested_filename == "report-L-WEB.pdf"
    assert download.value.path().read_bytes().startswith(b"%PDF")


def test_a_station_key_sees_no_technician_buttons_and_is_refused(
    page: Page, dashboard: Dashboard
) -> None:
    run_id = completed_run_id(dashboard)
    serial = SIM_SERIALS[1]
    sign_in(page, dashboard.url, dashboard.station_key)
    expect(page.locator("#role")).to_have_text("signed in: station")
    expect(page.locator("#current-run")).to_contain_text("Step")
    stop = page.locator("#stop")
    expect(stop).to_be_visible()
    expect(stop).to_have_text("STOP")
    for action in ("pause", "resume", "abort"):
        expect(page.locator(f"button[data-action={action}]")).to_have_count(0)
    page.goto(f"{dashboard.url}/#/units/{serial}")
    expect(page.locator("table.history")).to_contain_text("v1")
    expect(page.locator("button[data-action=approve]")).to_have_count(0)
    expect(page.locator("button[data-action=revoke]")).to_have_count(0)
    with client(dashboard, dashboard.station_key) as api:
        for path in (
            f"/api/v1/runs/{run_id}/pause",
            f"/api/v1/runs/{run_id}/resume",
            f"/api/v1/runs/{run_id}/abort",
            f"/api/v1/units/{serial}/calibrations/1/approve",
        ):
            refused = api.post(path)
            assert refused.status_code == 403, (path, refused.text)
    stop.click()
    expect(page.locator("#stop-status")).to_have_text("Stop sent")


def test_two_versions_are_compared_exported_and_the_newer_revoked(
    page: Page, dashboard: Dashboard
) -> None:
    completed_run_id(dashboard)
    serial = SIM_SERIALS[2]
    with client(dashboard, dashboard.station_key) as api:
        run_to_end(api, start_body(lot="L-WEB"))  # a second version of every unit
        versions = api.get(f"/api/v1/units/{serial}/calibrations").json()
        exported = api.get(
            f"/api/v1/units/{serial}/calibrations/2/export", params={"format": "json"}
        ).json()
    by_version = {v["version"]: v["params"] for v in versions}
    assert {1, 2} <= set(by_version)
    sign_in(page, dashboard.url, dashboard.technician_key)
    page.goto(f"{dashboard.url}/#/units/{serial}")
    differences = page.locator("main section").filter(has_text="Differences")
    expect(differences).to_contain_text("v2 − v1")
    name = "accel.b.x"
    change = by_version[2][name]["report_estimate"] - by_version[1][name]["report_estimate"]
    row = differences.locator("tr").filter(has_text=name).first
    expect(row).to_contain_text(f"{change:.3f}")

    newest = page.locator("table.history tbody tr").first
    expect(newest).to_contain_text("v2")
    with page.expect_download() as download:
        newest.get_by_role("button", name="JSON").click()
    saved = download.value.path()
    assert saved is not None
    assert json.loads(saved.read_text(encoding="utf-8")) == exported

    newest.locator("button[data-action=revoke]").click()
    newest.get_by_label("revoke reason").fill("fixture loose")
    newest.get_by_role("button", name="Confirm revoke").click()
    newest = page.locator("table.history tbody tr").first
    expect(newest.locator(".approval")).to_have_text("revoked")
    expect(newest).to_contain_text("revoked by tina-technician: fixture loose")
    expect(page.locator("main")).to_contain_text("active version 1")


def test_every_page_fits_a_tablet(page: Page, dashboard: Dashboard) -> None:
    completed_run_id(dashboard)
    sign_in(page, dashboard.url, dashboard.technician_key)
    page.set_viewport_size(TABLET)
    for route in ("#/station", f"#/units/{SIM_SERIALS[1]}", "#/lots"):
        page.goto(f"{dashboard.url}/{route}")
        expect(page.locator("main")).not_to_contain_text("Loading")
        wide = page.evaluate("document.documentElement.scrollWidth - window.innerWidth")
        assert wide <= 0, (route, wide)
