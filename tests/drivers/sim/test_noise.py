"""Coloured noise of the simulated IMU: its Allan deviation is what the terms state."""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from turncal.drivers.sim.imu_model import ImuSimulator, ImuTruth, SimGeometry, Site
from turncal.drivers.sim.noise import NOISE_PRESETS, GaussMarkov, GaussMarkovState
from turncal.service.calibration.allan import allan_deviation

SITE = Site(44.82, 9.806)
RATE_HZ = 2.0
HOURS = 24.0
BLOCK_S = 3600.0


def static_outputs(
    truth: ImuTruth, seed: int, hours: float = HOURS
) -> tuple[np.ndarray, np.ndarray]:
    """``hours`` of the unit at rest (angles zero), in blocks of an hour: accel, gyro (n, 3)."""
    unit = ImuSimulator(truth, SITE, SimGeometry(), np.random.default_rng(seed))
    at_rest = lambda t: np.zeros((len(t), 3))  # noqa: E731
    accel, gyro = [], []
    for start in np.arange(0.0, hours * 3600.0, BLOCK_S):
        t = start + np.arange(1, int(BLOCK_S * RATE_HZ) + 1) / RATE_HZ
        out = unit.outputs(t, at_rest, RATE_HZ)
        accel.append(out.specific_force)
        gyro.append(out.angular_rate)
    return np.vstack(accel), np.vstack(gyro)


def expected_adev(
    density: float, walk: float, terms: tuple[GaussMarkov, ...], tau: np.ndarray
) -> np.ndarray:
    variance = density**2 / tau + walk**2 * tau / 3.0
    for term in terms:
        variance = variance + term.allan_variance(tau)
    result: np.ndarray = np.sqrt(variance)
    return result


def test_the_mems_preset_has_the_stated_allan_deviation() -> None:
    truth = dataclasses.replace(
        ImuTruth.random(7, "N7"), temperature_drift_c=0.0, **NOISE_PRESETS["mems"]
    )
    accel, gyro = static_outputs(truth, seed=8)
    taus = np.array([1.0, 10.0, 100.0, 300.0, 1000.0])
    record_s = HOURS * 3600.0
    bound = 4.0 / np.sqrt(2.0 * (record_s / taus - 1.0))  # 4 x the ADEV's relative error
    for samples, density, walk, terms in (
        (accel, truth.accel_noise_density, truth.accel_bias_walk, truth.accel_bias_instability),
        (gyro, truth.gyro_noise_density, truth.gyro_bias_walk, truth.gyro_bias_instability),
    ):
        measured = allan_deviation(samples - samples.mean(axis=0), RATE_HZ, taus)
        expected = expected_adev(density, walk, terms, taus)
        white_only = expected_adev(density, walk, (), taus)
        relative = np.abs(measured / expected[:, None] - 1.0)
        assert np.all(relative < bound[:, None]), (relative, bound)
        assert np.all(measured[2] > 2.0 * white_only[2])  # the bias instability is visible


def test_a_gauss_markov_term_is_stationary_across_blocks() -> None:
    term = GaussMarkov(sigma=3.0, tau_s=20.0)
    state = GaussMarkovState((term,), np.random.default_rng(9))
    blocks = [state.sample(np.full(5000, 0.1)) for _ in range(20)]
    values = np.vstack(blocks)
    assert abs(values.std() / term.sigma - 1.0) < 0.1
    lag = int(term.tau_s / 0.1)  # the correlation at one correlation time is 1/e
    correlation = np.mean(values[lag:] * values[:-lag]) / values.var()
    assert abs(correlation - math.exp(-1.0)) < 0.1


def test_outputs_are_rounded_to_the_quantum() -> None:
    truth = dataclasses.replace(ImuTruth.random(3, "Q3"), accel_quantum=1e-3, gyro_quantum=1e-4)
    accel, gyro = static_outputs(truth, seed=1, hours=1.0)
    np.testing.assert_allclose(accel / 1e-3, np.round(accel / 1e-3), atol=1e-6)
    np.testing.assert_allclose(gyro / 1e-4, np.round(gyro / 1e-4), atol=1e-6)
