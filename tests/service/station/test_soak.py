"""The soak at a profile's chamber temperature, judged on each unit's own temperature."""

from __future__ import annotations

import asyncio

import numpy as np
import pytest

from turncal.drivers.chamber import ChamberInfo, ChamberState
from turncal.drivers.imu import SampleBlock
from turncal.service.plans.profiles import Soak, Temperature
from turncal.service.station.soak import Soaker, SoakTimeout, unit_soak
from turncal.service.station.streams import SlotStream

RATE_HZ = 20.0


def test_the_slope_of_a_units_temperature_is_in_degrees_per_minute() -> None:
    rng = np.random.default_rng(4)
    times = np.arange(0.0, 300.0, 1.0 / RATE_HZ)
    temperature = 40.0 + 0.12 / 60.0 * times + rng.normal(0.0, 0.05, len(times))
    unit = unit_soak(times, temperature)
    assert unit is not None
    assert unit.rate_c_per_min == pytest.approx(0.12, abs=0.002)
    assert unit.span_s == pytest.approx(300.0, abs=0.1)
    soak = Soak(max_rate_c_per_min=0.05, hold_s=300.0, timeout_s=3600.0)
    assert not unit.soaked(soak)
    assert unit.soaked(Soak(0.2, 300.0, 3600.0))
    assert not unit.soaked(Soak(0.2, 600.0, 3600.0))  # the samples do not cover the hold
    assert unit_soak(np.array([1.0]), np.array([20.0])) is None


class RecordingChamber:
    """A chamber that records its set points (the soak only sets it)."""

    def __init__(self) -> None:
        self.set_points: list[tuple[float, float | None]] = []

    async def connect(self) -> None: ...

    async def identify(self) -> ChamberInfo:
        raise NotImplementedError

    async def state(self) -> ChamberState:
        raise NotImplementedError

    async def set_temperature(self, setpoint_c: float, ramp_c_per_min: float | None) -> None:
        self.set_points.append((setpoint_c, ramp_c_per_min))

    async def safe_state(self) -> None: ...

    async def close(self) -> None: ...


def block(start_s: float, temperature: np.ndarray) -> SampleBlock:
    n = len(temperature)
    times = start_s + np.arange(n) / RATE_HZ
    return SampleBlock(
        counter=np.arange(n, dtype=np.int64),
        sample_time_s=times,
        host_time_s=times,
        specific_force=np.zeros((n, 3)),
        angular_rate=np.zeros((n, 3)),
        temperature_c=temperature,
    )


async def feed(
    streams: dict[int, SlotStream], tau_s: dict[int, float], until_s: float, speed: float
) -> None:
    """Each slot's unit approaches 60 degC from 25 with its own time constant (IMU s),
    a block of one IMU second every 1 / speed host s."""
    for second in range(int(until_s)):
        for slot, stream in streams.items():
            t = second + np.arange(RATE_HZ) / RATE_HZ
            stream.add(block(second, 60.0 - 35.0 * np.exp(-t / tau_s[slot])))
        await asyncio.sleep(1.0 / speed)


def soak_with(tau_s: dict[int, float], temperature: Temperature) -> tuple[object, list[float]]:
    streams = {slot: SlotStream() for slot in tau_s}
    chamber = RecordingChamber()
    fractions: list[float] = []

    async def go() -> object:
        feeding = asyncio.create_task(feed(streams, tau_s, 4000.0, 200.0))
        soaker = Soaker(chamber, streams, lambda: None, fractions.append, 0.01, 1.0)
        try:
            return await soaker.soak(temperature)
        except SoakTimeout as error:
            return error
        finally:
            feeding.cancel()

    outcome = asyncio.run(go())
    assert chamber.set_points == [(temperature.set_point_c, temperature.ramp_c_per_min)]
    return outcome, fractions


def test_the_run_goes_on_once_every_unit_has_soaked() -> None:
    """Two units of 20 and 60 IMU s lags: soaked when the slower one's slope over the hold
    is below 0.5 degC/min, that is 35 exp(-t / 60) / 60 * 60 < 0.5 about t = 255 s, plus the
    hold's own lag (the line through the last 60 s reads the slope about 30 s earlier)."""
    temperature = Temperature(60.0, 1.5, Soak(max_rate_c_per_min=0.5, hold_s=60.0, timeout_s=2000))
    outcome, fractions = soak_with({1: 20.0, 2: 60.0}, temperature)
    assert isinstance(outcome, dict)
    assert outcome["set_point_c"] == 60.0
    waited = outcome["waited_s"]
    assert isinstance(waited, float) and 255.0 < waited < 340.0, waited
    units = outcome["units"]
    assert isinstance(units, dict) and set(units) == {"1", "2"}
    assert abs(units["2"]["rate_c_per_min"]) < 0.5 < 35.0 * np.exp(-(waited - 60.0) / 60.0)
    assert fractions and all(0.0 <= f <= 1.0 for f in fractions)


def test_a_soak_that_does_not_settle_in_time_names_the_unit() -> None:
    temperature = Temperature(60.0, None, Soak(max_rate_c_per_min=0.5, hold_s=60.0, timeout_s=150))
    outcome, _ = soak_with({1: 20.0, 2: 600.0}, temperature)
    assert isinstance(outcome, SoakTimeout)
    message = str(outcome)
    assert "not soaked at 60 degC within 150 s" in message
    assert "slot 2 at" in message and "slot 1" not in message
