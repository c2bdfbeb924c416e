"""Keys and roles over HTTP: nothing but health without a key, roles enforced, POSTs audited."""

from __future__ import annotations

import re
from pathlib import Path

import pytest
from fastapi.routing import APIRoute
from typer.testing import CliRunner

from tests.support.service import LiveService, assert_problem
from turncal.service.api.app import ROUTERS
from turncal.service.cli import app as command_line
from turncal.service.store import Store
from turncal.service.store.keys import KEY_PATTERN, Principal, authenticate, new_key

pytestmark = pytest.mark.system  # whole calibrations, processes or the browser

HEALTH = "/api/v1/health"
ROUTES = sorted(
    (method, route.path_format)  # as published: "{lot}", not the "{lot:path}" it matches with
    for router in ROUTERS
    for route in router.routes
    if isinstance(route, APIRoute)
    for method in route.methods
)


def concrete(path: str) -> str:
    """A route template with every path parameter filled in."""
    return re.sub(r"\{[^}]+\}", "1", path)


def test_the_route_table_is_what_the_service_publishes(live: LiveService) -> None:
    with live.client() as client:
        published = client.get("/openapi.json").json()["paths"]
    listed = {(method.lower(), path) for path, item in published.items() for method in item}
    assert listed == {(method.lower(), path) for method, path in ROUTES}


def test_health_answers_without_a_key(live: LiveService) -> None:
    with live.client() as client:
        response = client.get(HEALTH)
    assert response.status_code == 200
    assert response.json()["status"] in ("ok", "degraded")


GUARDED = [route for route in ROUTES if route[1] != HEALTH]


@pytest.mark.parametrize(("method", "path"), GUARDED, ids=[f"{m} {p}" for m, p in GUARDED])
def test_without_a_key_nothing_else_answers(live: LiveService, method: str, path: str) -> None:
    with live.client() as client:
        response = client.request(method, concrete(path))
    assert_problem(response, 401)
    assert response.headers["www-authenticate"] == "Bearer"


@pytest.mark.parametrize(
    "key",
    ["nonsense", "tc_00000000_" + "A" * 43, "tc_XYZ_short"],
    ids=["malformed", "unknown", "bad-prefix"],
)
def test_an_invalid_key_is_401(live: LiveService, key: str) -> None:
    with live.client(key=key) as client:
        response = client.get("/api/v1/runs")
    assert_problem(response, 401)
    assert response.headers["www-authenticate"].startswith("Bearer")


def test_a_known_prefix_with_a_wrong_secret_is_refused(live: LiveService) -> None:
    station_key = live.keys["station"]
    forged = station_key[:12] + ("B" if station_key[12] != "B" else "C") + station_key[13:]
    assert authenticate(live.store, forged) is None
    with live.client(key=forged) as client:
        assert_problem(client.get("/api/v1/runs"), 401)
    principal = authenticate(live.store, station_key)
    assert isinstance(principal, Principal) and principal.role == "station"


def test_roles_are_ordered() -> None:
    technician = Principal(1, "t", "technician")
    assert technician.allows("station") and technician.allows("technician")
    assert not technician.allows("admin")
    full_key, prefix, _ = new_key("admin", "a")
    match = KEY_PATTERN.match(full_key)
    assert match is not None and match["prefix"] == prefix


REFUSED_TO_STATION = [
    ("POST", "/api/v1/turntable/jog", {"axis": "outer", "delta_deg": 10.0}, "technician"),
    ("POST", "/api/v1/units/0000A001/calibrations/1/approve", {}, "technician"),
    ("POST", "/api/v1/units/0000A001/calibrations/1/revoke", {"reason": "x"}, "technician"),
    ("POST", "/api/v1/runs/1/pause", None, "technician"),
    ("POST", "/api/v1/runs/1/resume", None, "technician"),
    ("POST", "/api/v1/runs/1/abort", None, "technician"),
    ("GET", "/api/v1/keys", None, "admin"),
    ("POST", "/api/v1/keys", {"name": "mine", "role": "admin"}, "admin"),
    ("POST", "/api/v1/keys/1/revoke", None, "admin"),
    ("GET", "/api/v1/audit", None, "admin"),
    ("GET", "/api/v1/webhooks", None, "admin"),
]


@pytest.mark.parametrize(
    ("method", "path", "body", "needed"),
    REFUSED_TO_STATION,
    ids=[f"{method} {path}" for method, path, _, _ in REFUSED_TO_STATION],
)
def test_a_station_key_cannot_go_above_its_role(
    live: LiveService, method: str, path: str, body: dict[str, object] | None, needed: str
) -> None:
    with live.client("station") as client:
        before = client.get("/api/v1/turntable").json()
        response = client.request(method, path, json=body)
        after = client.get("/api/v1/turntable").json()
    problem = assert_problem(response, 403)
    assert problem["required_role"] == needed and needed in str(problem["detail"])
    assert after["position_deg"] == before["position_deg"]


def test_a_technician_cannot_manage_keys(live: LiveService) -> None:
    with live.client("technician") as client:
        response = client.post("/api/v1/keys", json={"name": "mine", "role": "technician"})
    assert assert_problem(response, 403)["required_role"] == "admin"


def test_a_revoked_key_is_401(live: LiveService) -> None:
    with live.client("admin") as admin:
        created = admin.post("/api/v1/keys", json={"name": "line-3", "role": "station"})
        assert created.status_code == 201, created.text
        issued = created.json()
        with live.client(key=issued["key"]) as holder:
            assert holder.get("/api/v1/runs").status_code == 200
            revoked = admin.post(f"/api/v1/keys/{issued['id']}/revoke")
            assert revoked.status_code == 200 and revoked.json()["revoked_at"] is not None
            assert_problem(holder.get("/api/v1/runs"), 401)
        listed = admin.get("/api/v1/keys").json()
    entry = next(key for key in listed if key["id"] == issued["id"])
    assert entry["role"] == "station" and entry["revoked_at"] is not None
    assert all("key" not in key and "key_hash" not in key for key in listed)
    assert issued["key"].startswith(f"tc_{issued['prefix']}_")


def test_unknown_key_revoke_is_404(live: LiveService) -> None:
    with live.client("admin") as admin:
        assert_problem(admin.post("/api/v1/keys/999999/revoke"), 404)


def test_every_post_is_audited_refused_ones_included(live: LiveService) -> None:
    with live.client("station") as station, live.client() as anonymous:
        assert station.post("/api/v1/turntable/stop").status_code == 200
        assert (
            station.post(
                "/api/v1/turntable/jog", json={"axis": "inner", "delta_deg": 5.0}
            ).status_code
            == 403
        )
        assert anonymous.post("/api/v1/turntable/stop").status_code == 401
    with live.client("admin") as admin:
        entries = admin.get("/api/v1/audit", params={"limit": 3}).json()
    station_key = authenticate(live.store, live.keys["station"])
    assert station_key is not None
    anonymous_stop, refused_jog, stop = entries
    assert (stop["actor"], stop["key_id"], stop["role"]) == (
        "test-station",
        station_key.key_id,
        "station",
    )
    assert (stop["method"], stop["path"], stop["status"]) == ("POST", "/api/v1/turntable/stop", 200)
    assert (refused_jog["actor"], refused_jog["path"], refused_jog["status"]) == (
        "test-station",
        "/api/v1/turntable/jog",
        403,
    )
    assert (anonymous_stop["actor"], anonymous_stop["key_id"], anonymous_stop["status"]) == (
        "anonymous",
        None,
        401,
    )


def test_keys_create_prints_the_key_once_and_list_never_shows_it(tmp_path: Path) -> None:
    db = str(tmp_path / "keys.sqlite")
    runner = CliRunner()
    arguments = ["keys", "create", "--role", "technician", "--name", "bench-2", "--db", db]
    created = runner.invoke(command_line, arguments)
    assert created.exit_code == 0, created.output
    key = created.stdout.removesuffix("\n")
    match = KEY_PATTERN.match(key)
    assert match is not None and "\n" not in key
    assert "cannot be shown again" in created.stderr
    with Store.open(db) as store:
        principal = authenticate(store, key)
    assert principal is not None and (principal.name, principal.role) == ("bench-2", "technician")
    listed = runner.invoke(command_line, ["keys", "list", "--db", db])
    assert listed.exit_code == 0 and "bench-2" in listed.stdout
    assert match["secret"] not in listed.stdout
    revoked = runner.invoke(command_line, ["keys", "revoke", str(principal.key_id), "--db", db])
    assert revoked.exit_code == 0, revoked.output
    with Store.open(db) as store:
        assert authenticate(store, key) is None
    unknown = runner.invoke(command_line, ["keys", "revoke", "999", "--db", db])
    assert unknown.exit_code == 2 and "unknown key 999" in unknown.output
    bad_role = runner.invoke(command_line, ["keys", "create", "--role", "root", "--db", db])
    assert bad_role.exit_code == 2 and "root" in bad_role.output
