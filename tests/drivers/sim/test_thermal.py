"""The simulated chamber's thermal model: lags, ramps and self-heating, against their
closed-form solutions."""

import math

import numpy as np
import pytest

from turncal.drivers.sim.thermal import ThermalChamber, ThermalConstants

CONSTANTS = ThermalConstants(ambient_c=23.0, air_tau_s=100.0, unit_tau_s=400.0, self_heating_c=2.0)


def test_a_step_is_a_first_order_lag_of_the_air_and_a_slower_one_of_the_units() -> None:
    chamber = ThermalChamber(CONSTANTS, (1, 2), start_s=10.0)
    chamber.command(10.0, 63.0, None, True)
    times = np.array([10.0, 110.0, 410.0, 4010.0])
    air = [chamber.air_c(t) for t in (110.0, 410.0)]
    # the air: 23 + 40 (1 - exp(-t / 100))
    assert air[0] == pytest.approx(23.0 + 40.0 * (1 - math.exp(-1.0)), abs=1e-9)
    assert air[1] == pytest.approx(23.0 + 40.0 * (1 - math.exp(-4.0)), abs=1e-9)
    unit = chamber.unit_temperature(1, times)

    # two lags in series: 25 + 40 (1 - (a e^{-t/a} - b e^{-t/b}) / (a - b)), a = 400, b = 100
    def series(t: float) -> float:
        return 25.0 + 40.0 * (1 - (400 * math.exp(-t / 400) - 100 * math.exp(-t / 100)) / 300)

    expected = [series(t - 10.0) for t in times]
    np.testing.assert_allclose(unit, expected, atol=0.02)  # 0.5 s steps, sampled air
    assert unit[-1] == pytest.approx(65.0, abs=0.01)  # air + self-heating, settled
    np.testing.assert_allclose(chamber.unit_temperature(2, times), unit)


def test_a_ramp_moves_the_working_set_point_at_its_rate_and_idle_air_goes_back() -> None:
    chamber = ThermalChamber(CONSTANTS, (1,), start_s=0.0)
    chamber.command(0.0, -37.0, 6.0, True)  # 6 degC/min: -37 reached after 600 s
    chamber.advance(3000.0)
    assert chamber.air_c(3000.0) == pytest.approx(-37.0, abs=0.01)
    # while ramping, the air trails the ramp by rate x tau: 0.1 degC/s x 100 s
    chamber = ThermalChamber(CONSTANTS, (1,), start_s=0.0)
    chamber.command(0.0, -37.0, 6.0, True)
    assert chamber.air_c(500.0) == pytest.approx(23.0 - 0.1 * 500.0 + 10.0, abs=0.1)
    chamber.command(500.0, -37.0, 6.0, False)  # conditioning off: back toward ambient
    assert chamber.air_c(5000.0) == pytest.approx(23.0, abs=0.01)
