"""Fuzzing with schemathesis against the service's own OpenAPI document, over real HTTP.

Every operation gets generated requests with an admin key: none may answer
5xx, and every answer must match what the document says (status code,
content type, body schema). Left out, and only this one: ``GET /api/v1/events``,
the station's event stream, which never ends by design, so no answer to it
completes. The run streams (``/runs/{run_id}/events``) are fuzzed: they end.
The engine drives the in-process simulated table; no fuzzed start can name a
real profile, so nothing runs.
"""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import pytest
import schemathesis
from fastapi.routing import APIRoute
from hypothesis import HealthCheck, given, settings
from schemathesis import BaseSchema, GenerationMode
from schemathesis.checks import not_a_server_error
from schemathesis.specs.openapi.checks import (
    content_type_conformance,
    response_schema_conformance,
    status_code_conformance,
)

from tests.support.service import LiveService, running_service
from tests.support.stations import sim_station
from turncal.service.api.app import ROUTERS
from turncal.service.store.keys import authenticate, issue_key

pytestmark = pytest.mark.system  # whole calibrations, processes or the browser

NEVER_ENDING = "GET /api/v1/events"
FUZZED = sorted(
    f"{method} {route.path_format}"
    for router in ROUTERS
    for route in router.routes
    if isinstance(route, APIRoute)
    for method in route.methods
    if f"{method} {route.path_format}" != NEVER_ENDING
)
CHECKS = [
    not_a_server_error,
    status_code_conformance,
    content_type_conformance,
    response_schema_conformance,
]


class AdminKey:
    """The fuzzer's admin key, issued again when a fuzzed revoke has taken it."""

    def __init__(self, live: LiveService) -> None:
        self.live = live
        self.key = live.keys["admin"]

    def header(self) -> dict[str, str]:
        if authenticate(self.live.store, self.key) is None:
            self.key = issue_key(self.live.store, "admin", "fuzz-admin")[1]
        return {"Authorization": f"Bearer {self.key}"}


@pytest.fixture(scope="module")
def fuzzed_service(tmp_path_factory: pytest.TempPathFactory) -> Iterator[LiveService]:
    folder: Path = tmp_path_factory.mktemp("fuzz")
    with running_service(sim_station(), folder) as live:
        yield live


@pytest.fixture(scope="module")
def admin_key(fuzzed_service: LiveService) -> AdminKey:
    return AdminKey(fuzzed_service)


def inputs_of(schema: BaseSchema, label: str) -> list[str]:
    """What a request of the operation carries: its parameters and its body, if any."""
    method, path = label.split(" ", 1)
    operation = schema.raw_schema["paths"][path][method.lower()]
    body = ["body"] if "requestBody" in operation else []
    return [parameter["name"] for parameter in operation.get("parameters", [])] + body


@pytest.fixture(scope="module")
def api_schema(fuzzed_service: LiveService) -> BaseSchema:
    return schemathesis.openapi.from_url(f"{fuzzed_service.url}/openapi.json")


@pytest.mark.parametrize("mode", list(GenerationMode), ids=[mode.value for mode in GenerationMode])
@pytest.mark.parametrize("label", FUZZED)
def test_no_request_breaks_the_service_or_its_schema(
    api_schema: BaseSchema, admin_key: AdminKey, label: str, mode: GenerationMode
) -> None:
    operation = api_schema.find_operation_by_label(label)
    assert operation is not None, f"{label} is not in the published document"
    if mode is GenerationMode.NEGATIVE and not inputs_of(api_schema, label):
        pytest.skip(f"{label} takes no parameters and no body: nothing to make invalid")

    answered: list[int] = []

    @given(case=operation.as_strategy(generation_mode=mode))
    @settings(
        max_examples=25, deadline=None, database=None, suppress_health_check=list(HealthCheck)
    )
    def fuzz(case: schemathesis.Case) -> None:
        answered.append(
            case.call_and_validate(headers=admin_key.header(), checks=CHECKS).status_code
        )

    fuzz()
    assert set(answered) - {401, 403}, f"{label}: the admin key was refused every time"


def test_only_the_never_ending_stream_is_left_out(api_schema: BaseSchema) -> None:
    published = {
        f"{method.upper()} {path}"
        for path, item in api_schema.raw_schema["paths"].items()
        for method in item
    }
    assert published - set(FUZZED) == {NEVER_ENDING}
