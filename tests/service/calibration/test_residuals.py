"""Residuals before/after a calibration, from windows made with a known K, b and references."""

from __future__ import annotations

import math

import numpy as np
import pytest

from turncal.service.calibration.records import CalibrationRecord, ParameterEstimate, WindowRecord
from turncal.service.calibration.residuals import calibration_residuals
from turncal.service.calibration.units import report_scale

AXES = "xyz"
G = 9.80665
MG = 9.80665e-3  # m/s^2 per mg, by definition of the unit
DEG_PER_HOUR = math.pi / 180.0 / 3600.0  # rad/s per deg/h
SPECIFIC_FORCE_ERROR = 2e-4  # m/s^2, 1-sigma of each window mean
RATE_ERROR = 1e-5  # rad/s
REFERENCE_RATE_SIGMA = 2e-5  # rad/s
STATIC_WINDOWS = 18
RATE_WINDOWS = 12


def truth(rng: np.random.Generator) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """K = I + M and b per triad: a few thousand ppm, ~10 mg and ~100 deg/h."""
    return {
        "accel": (np.eye(3) + rng.normal(0, 3e-3, (3, 3)), rng.normal(0, 10 * MG, 3)),
        "gyro": (np.eye(3) + rng.normal(0, 3e-3, (3, 3)), rng.normal(0, 100 * DEG_PER_HOUR, 3)),
    }


def record_of(params: dict[str, tuple[np.ndarray, np.ndarray]]) -> CalibrationRecord:
    estimates: dict[str, ParameterEstimate] = {}
    for triad, (scale, bias) in params.items():
        for row, row_axis in enumerate(AXES):
            estimates[f"{triad}.b.{row_axis}"] = ParameterEstimate(float(bias[row]), 0.0)
            for column, column_axis in enumerate(AXES):
                name = f"{triad}.K.{row_axis}{column_axis}"
                estimates[name] = ParameterEstimate(float(scale[row, column]), 0.0)
    return CalibrationRecord("U-1", 3, 7, "test", "hash", estimates, {}, {})


def vector(values: np.ndarray) -> tuple[float, float, float]:
    return (float(values[0]), float(values[1]), float(values[2]))


def windows_of(
    params: dict[str, tuple[np.ndarray, np.ndarray]], rng: np.random.Generator, noise: bool
) -> list[WindowRecord]:
    """Static windows (gravity in random directions) then rate windows (random rates)."""
    made = []
    for index in range(STATIC_WINDOWS + RATE_WINDOWS):
        static = index < STATIC_WINDOWS
        direction = rng.normal(size=3)
        force = G * direction / np.linalg.norm(direction) if static else rng.normal(0, 1.0, 3)
        rate = rng.normal(0, 1e-4, 3) if static else rng.normal(0, 1.0, 3)
        measured = {}
        for triad, reference, error in (
            ("accel", force, SPECIFIC_FORCE_ERROR),
            ("gyro", rate, RATE_ERROR),
        ):
            scale, bias = params[triad]
            measured[triad] = scale @ reference + bias + (rng.normal(0, error, 3) if noise else 0)
        made.append(
            WindowRecord(
                run_id=7,
                slot=1,
                sequence=index,
                profile="static" if static else "rates",
                step_index=index,
                kind="static" if static else "rate",
                sample_count=100,
                duration_s=1.0,
                measured_specific_force=vector(measured["accel"]),
                measured_angular_rate=vector(measured["gyro"]),
                specific_force_std=(0.01, 0.01, 0.01),
                angular_rate_std=(0.001, 0.001, 0.001),
                specific_force_standard_error=(SPECIFIC_FORCE_ERROR,) * 3,
                angular_rate_standard_error=(RATE_ERROR,) * 3,
                reference_specific_force=vector(force),
                reference_angular_rate=vector(rate),
                reference_rate_sigma=(0.0,) * 3 if static else (REFERENCE_RATE_SIGMA,) * 3,
                start_position_deg=(float(index), 0.0, 90.0),
                mean_rate_deg_s=(0.0, 0.0, 0.0) if static else vector(np.degrees(rate)),
                temperature_c=25.0,
                id=100 + index,
            )
        )
    return made


@pytest.fixture
def params() -> dict[str, tuple[np.ndarray, np.ndarray]]:
    return truth(np.random.default_rng(5))


def test_before_is_the_error_model_in_report_units(
    params: dict[str, tuple[np.ndarray, np.ndarray]],
) -> None:
    windows = windows_of(params, np.random.default_rng(6), noise=False)
    result = calibration_residuals(record_of(params), windows)
    assert result["units"] == {"accel": "mg", "gyro": "deg/h"}
    assert (result["serial"], result["version"], result["run_id"]) == ("U-1", 3, 7)
    by_id = {window.id: window for window in windows}
    for triad, unit, reference_of in (
        ("accel", MG, lambda w: w.reference_specific_force),
        ("gyro", DEG_PER_HOUR, lambda w: w.reference_angular_rate),
    ):
        assert report_scale(f"{triad}.b.x")[1] == result["units"][triad]
        scale, bias = params[triad]
        for entry in result[triad]:
            expected = (scale - np.eye(3)) @ np.array(reference_of(by_id[entry["window_id"]]))
            np.testing.assert_allclose(entry["before"], (expected + bias) / unit, rtol=1e-9)
            np.testing.assert_allclose(entry["after"], 0.0, atol=1e-9)


def test_after_is_the_noise_and_sigma_the_solver_weight(
    params: dict[str, tuple[np.ndarray, np.ndarray]],
) -> None:
    windows = windows_of(params, np.random.default_rng(7), noise=True)
    result = calibration_residuals(record_of(params), windows)
    accel_sigma = SPECIFIC_FORCE_ERROR / MG
    gyro_static_sigma = RATE_ERROR / DEG_PER_HOUR
    gyro_rate_sigma = math.hypot(RATE_ERROR, REFERENCE_RATE_SIGMA) / DEG_PER_HOUR
    for entry in result["accel"]:
        np.testing.assert_allclose(entry["sigma"], accel_sigma, rtol=1e-12)
    for entry in result["gyro"]:
        sigma = gyro_static_sigma if entry["kind"] == "static" else gyro_rate_sigma
        np.testing.assert_allclose(entry["sigma"], sigma, rtol=1e-12)
    for triad in ("accel", "gyro"):
        after = np.array([entry["after"] for entry in result[triad]])
        sigma = np.array([entry["sigma"] for entry in result[triad]])
        # after = K^-1 noise, K within 1 % of I: a normal draw of the window's sigma
        assert np.all(np.abs(after) < 5 * sigma)
        summary = result["summary"][triad]
        np.testing.assert_allclose(summary["rms_after"], np.sqrt(np.mean(after**2, axis=0)))
        assert np.all(np.array(summary["rms_after"]) * 10 < np.array(summary["rms_before"]))


def test_each_triad_lists_the_windows_the_solver_uses(
    params: dict[str, tuple[np.ndarray, np.ndarray]],
) -> None:
    windows = windows_of(params, np.random.default_rng(8), noise=True)
    result = calibration_residuals(record_of(params), windows)
    static_ids = [window.id for window in windows if window.kind == "static"]
    assert [entry["window_id"] for entry in result["accel"]] == static_ids
    assert [entry["window_id"] for entry in result["gyro"]] == [window.id for window in windows]
    rate_entry = result["gyro"][-1]
    last = windows[-1]
    assert (rate_entry["sequence"], rate_entry["step"], rate_entry["profile"]) == (
        last.sequence,
        last.step_index,
        last.profile,
    )
    assert rate_entry["kind"] == "rate"
    assert rate_entry["start_position_deg"] == list(last.start_position_deg)
    assert rate_entry["mean_rate_deg_s"] == list(last.mean_rate_deg_s)


def test_a_triad_without_windows_has_no_rms(
    params: dict[str, tuple[np.ndarray, np.ndarray]],
) -> None:
    rates_only = windows_of(params, np.random.default_rng(9), noise=True)[STATIC_WINDOWS:]
    result = calibration_residuals(record_of(params), rates_only)
    assert result["accel"] == []
    assert result["summary"]["accel"] == {"rms_before": None, "rms_after": None}
    assert len(result["gyro"]) == RATE_WINDOWS
