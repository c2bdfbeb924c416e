"""Bring the units to a profile's chamber temperature: set the chamber, wait for the soak.

The soak is judged on each unit's own temperature channel, not on the chamber's
air: a unit on the table lags the air by many minutes and runs warmer than it
(its electronics). A unit is soaked once the slope of a least-squares line
through its last ``hold_s`` of temperatures (IMU clock) is below
``max_rate_c_per_min`` and those samples cover the hold; the run goes on when
every unit is. The wait is bounded on the IMU clock by ``timeout_s`` (a soak
that does not settle fails the run, which stops the table and the chamber
safely) and polled on the host clock.
"""

from __future__ import annotations

import asyncio
from collections.abc import Callable, Mapping
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from turncal.drivers.chamber import Chamber, ChamberError
from turncal.service.plans.profiles import Soak, Temperature
from turncal.service.station.streams import SlotStream

FloatArray = NDArray[np.float64]

COVERAGE = 0.95
"""Share of ``hold_s`` the samples of a unit's hold must span."""


class SoakTimeout(ChamberError):
    """The units did not soak at the set point in time; the message names them."""


@dataclass(frozen=True)
class UnitSoak:
    """One unit's last hold: its mean temperature (degC), slope (degC/min), span (s)."""

    temperature_c: float
    rate_c_per_min: float
    span_s: float

    def soaked(self, soak: Soak) -> bool:
        return self.span_s >= COVERAGE * soak.hold_s and abs(self.rate_c_per_min) < (
            soak.max_rate_c_per_min
        )


def unit_soak(sample_time_s: FloatArray, temperature_c: FloatArray) -> UnitSoak | None:
    """The line through one unit's temperatures (degC) at sample times (s); None with fewer
    than two distinct times."""
    if len(sample_time_s) < 2 or np.ptp(sample_time_s) <= 0.0:
        return None
    slope, _ = np.polyfit(sample_time_s - sample_time_s.mean(), temperature_c, 1)
    span = float(np.ptp(sample_time_s))
    return UnitSoak(float(np.mean(temperature_c)), float(slope) * 60.0, span)


class Soaker:
    """Sets ``chamber`` to a temperature and waits until every stream's unit is soaked.

    ``check`` raises when the run must stop (abort, a link or chamber fault) and
    ``progress(fraction)`` is told how much of the timeout has gone.
    """

    def __init__(
        self,
        chamber: Chamber,
        streams: Mapping[int, SlotStream],
        check: Callable[[], None],
        progress: Callable[[float], None],
        poll_interval_s: float,
        command_timeout_s: float,
    ) -> None:
        self.chamber, self.streams = chamber, streams
        self.check, self.progress = check, progress
        self.poll_interval_s, self.command_timeout_s = poll_interval_s, command_timeout_s

    async def soak(self, temperature: Temperature) -> dict[str, object]:
        """Give the set point and wait; what the journal keeps of the soak."""
        await asyncio.wait_for(
            self.chamber.set_temperature(temperature.set_point_c, temperature.ramp_c_per_min),
            self.command_timeout_s * 5,
        )
        soak = temperature.soak
        started = await self._latest_times()
        while True:
            self.check()
            units = self._units(soak)
            waited = self._waited(started)
            if units and all(u is not None and u.soaked(soak) for u in units.values()):
                return self._summary(temperature, units, waited)
            if waited > soak.timeout_s:
                raise SoakTimeout(self._timeout_message(temperature, units))
            self.progress(min(1.0, waited / soak.timeout_s))
            await asyncio.sleep(self.poll_interval_s)

    async def _latest_times(self) -> dict[int, float]:
        """Each stream's latest sample time once it has one (the IMU clock's "now")."""
        times: dict[int, float] = {}
        while len(times) < len(self.streams):
            self.check()
            for slot, stream in self.streams.items():
                latest = stream.latest_sample_time
                if latest is not None:
                    times.setdefault(slot, latest)
            await asyncio.sleep(self.poll_interval_s)
        return times

    def _waited(self, started: Mapping[int, float]) -> float:
        """IMU-clock seconds since the set point, the least of the slots'."""
        waited = [
            (stream.latest_sample_time or started[slot]) - started[slot]
            for slot, stream in self.streams.items()
        ]
        return min(waited)

    def _units(self, soak: Soak) -> dict[int, UnitSoak | None]:
        """Each unit's last hold (older samples are released from its stream)."""
        units: dict[int, UnitSoak | None] = {}
        for slot, stream in self.streams.items():
            latest = stream.latest_sample_time
            if latest is None:
                units[slot] = None
                continue
            samples = stream.window(latest - soak.hold_s, latest + 1e-9).samples
            units[slot] = unit_soak(samples.sample_time_s, samples.temperature_c)
            stream.release_before(latest - soak.hold_s)
        return units

    @staticmethod
    def _summary(
        temperature: Temperature, units: Mapping[int, UnitSoak | None], waited_s: float
    ) -> dict[str, object]:
        return {
            "set_point_c": temperature.set_point_c,
            "waited_s": round(waited_s, 1),
            "units": {
                str(slot): {
                    "temperature_c": round(unit.temperature_c, 3),
                    "rate_c_per_min": round(unit.rate_c_per_min, 4),
                }
                for slot, unit in units.items()
                if unit is not None
            },
        }

    @staticmethod
    def _timeout_message(temperature: Temperature, units: Mapping[int, UnitSoak | None]) -> str:
        soak = temperature.soak
        pending = [
            f"slot {slot} at {unit.temperature_c:.2f} degC moving {unit.rate_c_per_min:+.3f} "
            "degC/min"
            if unit is not None
            else f"slot {slot} without temperatures"
            for slot, unit in units.items()
            if unit is None or not unit.soaked(soak)
        ]
        return (
            f"units not soaked at {temperature.set_point_c:g} degC within {soak.timeout_s:g} s "
            f"(below {soak.max_rate_c_per_min:g} degC/min over {soak.hold_s:g} s): "
            + "; ".join(pending)
        )
