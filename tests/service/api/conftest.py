"""The station service on a thread (uvicorn on 127.0.0.1, a free port), keys for each role.

The shared service drives the simulated bench of ``turncal serve`` (``turncal
sim`` as a child process) through the production drivers.
"""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any

import pytest

from tests.support.service import (
    SPEED,
    LiveService,
    run_to_end,
    running_service,
    start_body,
)
from turncal.service.serve import simulated_bench


@pytest.fixture(scope="package")
def live(tmp_path_factory: pytest.TempPathFactory) -> Iterator[LiveService]:
    folder = tmp_path_factory.mktemp("service")
    with simulated_bench(SPEED) as station, running_service(station, folder) as service:
        yield service


@pytest.fixture(scope="package")
def completed_run(live: LiveService) -> dict[str, Any]:
    """A run of both simulated units started by a station key, completed."""
    with live.client("station") as client:
        view = run_to_end(client, start_body(lot="L-COMPLETED"))
    assert view["status"] == "completed", view
    return view
