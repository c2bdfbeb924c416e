"""SimAxis: trapezoids, rate ramps, settle oscillation, history, readout."""

from __future__ import annotations

import math

import numpy as np
import pytest

from turncal.drivers.sim.axis import AxisLimits, AxisMotion, SettleModel, SimAxis, quantise

LIMITS = AxisLimits(rate_max_deg_s=50.0, accel_max_deg_s2=100.0)
NO_SETTLE = SettleModel(amplitude_deg=0.0)
TOL = 1e-9


def sample(axis: SimAxis, t0: float, t1: float, n: int = 100_001) -> tuple[np.ndarray, AxisMotion]:
    t = np.linspace(t0, t1, n)
    return t, axis.evaluate(t)


def assert_within_limits(motion: AxisMotion, limits: AxisLimits) -> None:
    assert np.abs(motion.rate_deg_s).max() <= limits.rate_max_deg_s + TOL
    assert np.abs(motion.accel_deg_s2).max() <= limits.accel_max_deg_s2 + TOL


def test_trapezoid_reaches_target_within_limits() -> None:
    axis = SimAxis(LIMITS, settle=NO_SETTLE)
    axis.command_position(1.0, 100.0)
    # 0.5 s ramp to 50 deg/s, 1.5 s cruise, 0.5 s ramp down: ends at 3.5 s.
    assert not axis.profile_complete(3.49)
    assert axis.profile_complete(3.5)
    assert axis.mode == "position"
    _, motion = sample(axis, 0.0, 5.0)
    assert_within_limits(motion, LIMITS)
    assert np.abs(motion.rate_deg_s).max() == pytest.approx(50.0)
    end = axis.evaluate(np.array([3.5, 4.0, 10.0]))
    np.testing.assert_allclose(end.position_deg, 100.0, atol=1e-12)
    np.testing.assert_allclose(end.rate_deg_s, 0.0, atol=1e-12)


def test_short_move_is_a_triangle() -> None:
    axis = SimAxis(LIMITS, settle=NO_SETTLE)
    axis.command_position(0.0, -10.0)
    peak = math.sqrt(10.0 * LIMITS.accel_max_deg_s2)
    assert axis.profile_complete(2.0 * peak / LIMITS.accel_max_deg_s2)
    _, motion = sample(axis, 0.0, 1.0)
    assert_within_limits(motion, LIMITS)
    assert motion.rate_deg_s.min() == pytest.approx(-peak, rel=1e-4)
    assert float(axis.evaluate(1.0).position_deg) == pytest.approx(-10.0, abs=1e-12)


def test_position_command_while_moving_decelerates_then_goes_to_target() -> None:
    axis = SimAxis(LIMITS, settle=NO_SETTLE)
    axis.command_rate(0.0, 40.0)
    axis.command_position(2.0, 0.0)
    _, motion = sample(axis, 0.0, 10.0)
    assert_within_limits(motion, LIMITS)
    assert motion.position_deg.max() == pytest.approx(80.0)  # 72 deg at 2 s, +8 to stop
    assert float(axis.evaluate(10.0).position_deg) == pytest.approx(0.0, abs=1e-12)


def test_continuous_axis_takes_the_demand_literally() -> None:
    axis = SimAxis(LIMITS, settle=NO_SETTLE, initial_deg=350.0)
    axis.command_position(0.0, 0.0)
    _, motion = sample(axis, 0.0, 20.0)
    assert np.all(np.diff(motion.position_deg) <= 1e-12)  # back through 350 deg
    assert float(axis.evaluate(20.0).position_deg) == pytest.approx(0.0, abs=1e-12)


def test_vectorised_evaluation_matches_point_evaluation() -> None:
    axis = SimAxis(LIMITS)
    axis.command_position(0.5, 30.0)
    axis.command_rate(1.2, -20.0)
    axis.command_position(3.0, 12.0)
    t = np.random.default_rng(3).uniform(-1.0, 8.0, 200)
    vector = axis.evaluate(t)
    for k, tk in enumerate(t):
        point = axis.evaluate(float(tk))
        assert float(point.position_deg) == vector.position_deg[k]
        assert float(point.rate_deg_s) == vector.rate_deg_s[k]
        assert float(point.accel_deg_s2) == vector.accel_deg_s2[k]


def test_rate_command_reaches_rate_and_holds() -> None:
    axis = SimAxis(LIMITS)
    axis.command_rate(0.0, 30.0)
    assert axis.mode == "rate"
    assert not axis.profile_complete(0.29)
    assert axis.profile_complete(0.3)
    hold = axis.evaluate(np.linspace(0.3, 5.0, 11))
    np.testing.assert_allclose(hold.rate_deg_s, 30.0, atol=1e-12)
    np.testing.assert_allclose(hold.accel_deg_s2, 0.0, atol=1e-12)


def test_stop_ramps_to_rest() -> None:
    axis = SimAxis(LIMITS)
    axis.command_rate(0.0, 30.0)
    axis.stop(5.0)
    assert axis.mode == "off"
    assert axis.profile_complete(5.3)
    assert float(axis.evaluate(6.0).rate_deg_s) == pytest.approx(0.0, abs=1e-12)


def test_settle_oscillation_is_small_consistent_and_does_not_delay_the_flag() -> None:
    settle = SettleModel()
    axis = SimAxis(LIMITS, settle=settle)
    axis.command_position(0.0, 10.0)
    t_end = 2.0 * math.sqrt(10.0 / LIMITS.accel_max_deg_s2)
    assert axis.profile_complete(t_end)
    t, motion = sample(axis, t_end, t_end + 1.0, 200_001)
    error = motion.position_deg - 10.0
    assert np.abs(error).max() <= settle.amplitude_deg
    assert np.abs(error).max() > 0.5 * settle.amplitude_deg
    assert abs(error[-1]) < 1e-3 * settle.amplitude_deg
    dt = t[1] - t[0]
    rate_fd = np.gradient(motion.position_deg, dt)
    accel_fd = np.gradient(motion.rate_deg_s, dt)
    np.testing.assert_allclose(rate_fd[1:-1], motion.rate_deg_s[1:-1], atol=1e-5)
    np.testing.assert_allclose(accel_fd[1:-1], motion.accel_deg_s2[1:-1], atol=1e-3)


def test_new_command_keeps_the_history() -> None:
    axis = SimAxis(LIMITS)
    axis.command_position(0.0, 40.0)
    past = np.linspace(-1.0, 1.0, 101)
    before = axis.evaluate(past).position_deg
    axis.command_position(1.0, -40.0)
    np.testing.assert_array_equal(axis.evaluate(past).position_deg, before)


def test_limits_refuse_out_of_range_demands() -> None:
    bounded = SimAxis(AxisLimits(50.0, 100.0, position_min_deg=-90.0, position_max_deg=90.0))
    with pytest.raises(ValueError, match="outside"):
        bounded.command_position(0.0, 120.0)
    with pytest.raises(ValueError, match="bounded"):
        bounded.command_rate(0.0, 5.0)
    with pytest.raises(ValueError, match="beyond"):
        SimAxis(LIMITS).command_rate(0.0, 60.0)
    assert bounded.profile_complete(0.0)
    assert float(bounded.evaluate(1.0).position_deg) == 0.0


def test_readout_is_quantised() -> None:
    axis = SimAxis(LIMITS)
    axis.command_rate(0.0, 12.345678)
    for t in (0.05, 1.0, 2.71828):
        true = axis.evaluate(t)
        encoder = axis.encoder_deg(t)
        assert encoder == quantise(encoder, axis.encoder_resolution_deg)
        assert abs(encoder - float(true.position_deg)) <= 0.5 * axis.encoder_resolution_deg
        assert abs(axis.readback_rate_deg_s(t) - float(true.rate_deg_s)) <= 0.5e-5
    assert quantise(254.438391, 1e-5) == 254.43839
