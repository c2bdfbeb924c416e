"""The simulated bench's station for the tests, faster than real time."""

from __future__ import annotations

from turncal.service.plans.station_file import StationConfig, default_sim_station

FAST_SPEED = 200.0


def sim_station(slots: int = 2, speed: float = FAST_SPEED, seed: int = 1) -> StationConfig:
    """The default simulated station, faster than real time."""
    station = default_sim_station(slots)
    return station.model_copy(
        update={"sim": station.sim.model_copy(update={"speed": speed, "seed": seed})}
    )
