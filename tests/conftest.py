"""Shared fixtures: a fresh store and the simulated bench's station."""

from collections.abc import Iterator
from pathlib import Path

import pytest

from turncal.service.plans.station_file import StationConfig, default_sim_station
from turncal.service.store import Store

FAST_SPEED = 200.0


@pytest.fixture
def store(tmp_path: Path) -> Iterator[Store]:
    opened = Store.open(tmp_path / "turncal.sqlite")
    yield opened
    opened.close()


def sim_station(slots: int = 2, speed: float = FAST_SPEED, seed: int = 1) -> StationConfig:
    """The default simulated station, faster than real time."""
    station = default_sim_station(slots)
    return station.model_copy(
        update={"sim": station.sim.model_copy(update={"speed": speed, "seed": seed})}
    )


@pytest.fixture
def station() -> StationConfig:
    return sim_station()
