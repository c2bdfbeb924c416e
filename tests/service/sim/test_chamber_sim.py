"""``turncal sim`` serves the station's simulated chamber where its ``[chamber]`` says, and
the production driver conditions it over TCP."""

import asyncio
import socket
import time
from pathlib import Path

import pytest

from tests.service.sim.test_wire import STATION
from tests.support.wire import Simulator
from turncal.drivers.chamber.watlow_f4t import WatlowF4t

pytestmark = pytest.mark.system  # whole calibrations, processes or the browser


def test_turncal_sim_serves_the_chamber_at_its_station_url(tmp_path: Path) -> None:
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]
    chamber = f"""
[chamber]
url = "socket://127.0.0.1:{port}"
[sim.chamber]
air_tau_s = 30.0
"""
    (tmp_path / "station.toml").write_text(STATION.format(speed=200.0) + chamber)
    simulator = Simulator(tmp_path / "station.toml", tmp_path / "truth.json")
    try:
        assert simulator.where["chamber"] == f"socket://127.0.0.1:{port}"

        async def condition() -> float:
            driver = WatlowF4t(simulator.where["chamber"], timeout_s=2.0)
            await driver.connect()
            try:
                await driver.set_temperature(60.0, None)
                started = time.monotonic()
                while (state := await driver.state()).temperature_c < 59.0:
                    assert time.monotonic() - started < 10.0, state  # 30 s lag at 200x
                    await asyncio.sleep(0.05)
                await driver.safe_state()
                off = await driver.state()
                assert not off.conditioning and off.ramp_c_per_min is None
                return state.temperature_c
            finally:
                await driver.close()

        assert asyncio.run(condition()) >= 59.0
    finally:
        simulator.stop()
