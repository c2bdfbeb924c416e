"""The simulated Watlow F4T through the production driver over TCP: the air follows the
set point at the bench's speed, the units' temperature channel lags behind it, and its
faults show as the driver reports them."""

import asyncio
import math

import pytest

from turncal.drivers.chamber import ChamberError
from turncal.drivers.chamber.watlow_f4t import WatlowF4t
from turncal.drivers.sim.bench import SimBench
from turncal.drivers.sim.faults import Faults
from turncal.drivers.sim.imu_model import ImuTruth, Site
from turncal.drivers.sim.servers import SimServers
from turncal.drivers.sim.thermal import ThermalConstants

SITE = Site(latitude_deg=44.82, gravity_m_s2=9.80605)
CONSTANTS = ThermalConstants(ambient_c=23.0, air_tau_s=60.0, unit_tau_s=300.0, self_heating_c=3.0)


def test_the_chamber_conditions_the_air_and_the_units_follow() -> None:
    async def main() -> None:
        bench = SimBench(
            SITE, imus={1: ImuTruth.random(7, "0388A1F2")}, speed=500.0, chamber=CONSTANTS
        )
        faults = Faults()
        servers = SimServers(bench, faults, formats={1: "xsens"})
        urls = await servers.start()
        chamber = WatlowF4t(urls["chamber"], timeout_s=1.0)
        imu = bench.imu(1)
        try:
            await chamber.connect()
            assert (await chamber.identify()).model == "Watlow Electric F4T"
            idle = await chamber.state()
            assert idle.temperature_c == pytest.approx(23.0) and not idle.conditioning
            started = bench.now()
            await chamber.set_temperature(63.0, None)
            await asyncio.sleep(600.0 / 500.0)  # 600 sim s: ten air time constants
            air = await chamber.state()
            assert air.temperature_c == pytest.approx(63.0, abs=0.1) and air.conditioning
            await imu.connect()
            await imu.start(100.0)
            block = await imu.read_block(1.0)
            elapsed = bench.now() - started
            unit = float(block.temperature_c[-1])
            # behind the air: two lags in series (a = 300 s, b = 60 s) from 26 toward 66
            a, b = 300.0, 60.0
            lag = (a * math.exp(-elapsed / a) - b * math.exp(-elapsed / b)) / (a - b)
            expected = 26.0 + 40.0 * (1.0 - lag)
            assert unit == pytest.approx(expected, abs=1.0), (unit, expected, elapsed)
            assert unit < 60.0  # still well short of the air's 63 + 3
            await imu.stop()
            faults.chamber_input_error = True
            broken = await chamber.state()
            assert broken.input_error and broken.temperature_c == -999.9
            faults.chamber_input_error = False
            faults.drop_chamber_link = True
            await asyncio.sleep(0.3)
            with pytest.raises(ChamberError):
                await chamber.state()
        finally:
            await chamber.close()
            await imu.close()
            await servers.stop()

    asyncio.run(asyncio.wait_for(main(), 30.0))
