"""Shared fixtures: a fresh store and the simulated bench's station."""

from collections.abc import Iterator
from pathlib import Path

import pytest

from tests.support.stations import sim_station
from turncal.service.plans.station_file import StationConfig
from turncal.service.store import Store


@pytest.fixture
def store(tmp_path: Path) -> Iterator[Store]:
    opened = Store.open(tmp_path / "turncal.sqlite")
    yield opened
    opened.close()


@pytest.fixture
def station() -> StationConfig:
    return sim_station()
