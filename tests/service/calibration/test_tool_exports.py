"""The tools' formats, each read back and applied as the tool itself corrects a sample.

The correction of each tool is written out here from its own source (imucal's
``FerrarisCalibrationInfo``, imu_tk's ``CalibratedTriad``, ArduPilot's
``_rotate_and_correct_accel``, PX4's ``Accelerometer::Correct``). A sample
``y = K @ x + b`` must come back as ``x``. It comes back exactly where the
format can express K. Elsewhere the error is the misalignment the file
says it left out.
"""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from tests.service.calibration.test_exports import UNIT, make_record, matrices
from turncal.service.calibration.records import CalibrationRecord, ParameterEstimate
from turncal.service.calibration.tool_exports import (
    ardupilot_params,
    imucal_json,
    imutk_triad,
    px4_params,
)

IMUCAL_FIELDS = {
    "acc_unit",
    "gyr_unit",
    "from_acc_unit",
    "from_gyr_unit",
    "comment",
    "K_a",
    "R_a",
    "b_a",
    "K_g",
    "R_g",
    "K_ga",
    "b_g",
    "cal_type",
    "_format_version",
}


def samples(record: CalibrationRecord, triad: str, count: int = 50) -> tuple[np.ndarray, ...]:
    """True inputs x (count, 3) and the outputs y = K x + b the unit gives for them."""
    bias, K = matrices(record, triad)
    x = np.random.default_rng(3).normal(0.0, 10.0, (count, 3))
    return x, x @ K.T + bias


def diagonal_only(record: CalibrationRecord) -> CalibrationRecord:
    """The record with every off-diagonal K term zero (what a per-axis format can hold)."""
    params = {
        name: ParameterEstimate(0.0, value.sigma)
        if ".K." in name and name[-2] != name[-1]
        else value
        for name, value in record.params.items()
    }
    return dataclasses.replace(record, params=params)


def test_imucal_corrects_both_triads_exactly_as_imucal_does() -> None:
    record = make_record()
    document = json.loads(imucal_json(record).text)
    assert set(document) == IMUCAL_FIELDS  # imucal builds its dataclass from exactly these
    assert (document["cal_type"], document["_format_version"]) == ("Turntable", "2.0.0")
    K_a, R_a, b_a = (np.array(document[name]) for name in ("K_a", "R_a", "b_a"))
    K_g, R_g, K_ga, b_g = (np.array(document[name]) for name in ("K_g", "R_g", "K_ga", "b_g"))
    assert (
        np.allclose(np.linalg.norm(R_a, axis=1), 1.0)
        and np.count_nonzero(K_a - np.diag(np.diag(K_a))) == 0
    )
    acc_true, acc = samples(record, "accel")
    gyr_true, gyr = samples(record, "gyro")
    acc_out = (np.linalg.inv(R_a) @ np.linalg.inv(K_a) @ (acc - b_a).T).T
    gyr_out = (np.linalg.inv(R_g) @ np.linalg.inv(K_g) @ (gyr - (K_ga @ acc_out.T).T - b_g).T).T
    assert np.allclose(acc_out, acc_true, rtol=0, atol=1e-12)
    assert np.allclose(gyr_out, gyr_true, rtol=0, atol=1e-12)


@pytest.mark.parametrize("triad", ["accel", "gyro"])
def test_imutk_corrects_exactly_as_calibrated_triad_does(triad: str) -> None:
    numbers = [float(word) for word in imutk_triad(make_record(), triad).text.split()]
    assert len(numbers) == 21  # CalibratedTriad::load reads 9 + 9 + 3 numbers, nothing else
    T = np.array(numbers[:9]).reshape(3, 3)  # row-major, as Eigen::RowMajor maps them
    S = np.array(numbers[9:18]).reshape(3, 3)
    B = np.array(numbers[18:])
    assert np.allclose(np.diag(T), 1.0) and np.count_nonzero(S - np.diag(np.diag(S))) == 0
    x, y = samples(make_record(), triad)
    assert np.allclose((T @ S @ (y - B).T).T, x, rtol=0, atol=1e-12)  # unbiasNormalize


def ardupilot_values(text: str) -> dict[str, float]:
    """``NAME VALUE`` lines of a parameter file; ``#`` starts a comment."""
    return {
        line.split()[0]: float(line.split()[1])
        for line in text.splitlines()
        if line.strip() and not line.startswith("#")
    }


def px4_values(text: str) -> dict[str, float]:
    """QGC's rows: vehicle, component, name, value, type (9: a float)."""
    values = {}
    for line in text.splitlines():
        if line.startswith("#"):
            continue
        vehicle, component, name, value, kind = line.split("\t")
        assert (vehicle, component, kind) == ("1", "1", "9")
        values[name] = float(value)
    return values


FLIGHT_CONTROLLERS = {
    "ardupilot": (
        lambda record: ardupilot_params(record, UNIT),
        ardupilot_values,
        "INS_ACCOFFS_{}",
        "INS_ACCSCAL_{}",
        "INS_GYROFFS_{}",
    ),
    "px4": (
        lambda record: px4_params(record, UNIT),
        px4_values,
        "CAL_ACC0_{}OFF",
        "CAL_ACC0_{}SCALE",
        "CAL_GYRO0_{}OFF",
    ),
}


@pytest.mark.parametrize("tool", FLIGHT_CONTROLLERS)
def test_a_flight_controller_corrects_exactly_what_it_can_express(tool: str) -> None:
    """(x - offset) * scale per axis: exact on a unit without misalignment, and gyro offsets
    exact whatever it is."""
    export, parse, offset, scale, gyro_offset = FLIGHT_CONTROLLERS[tool]
    record = diagonal_only(make_record())
    values = parse(export(record).text)
    x, y = samples(record, "accel")
    offsets = np.array([values[offset.format(axis)] for axis in "XYZ"])
    scales = np.array([values[scale.format(axis)] for axis in "XYZ"])
    assert np.allclose((y - offsets) * scales, x, rtol=0, atol=1e-12)
    gyro_bias = matrices(record, "gyro")[0]
    assert np.array([values[gyro_offset.format(axis)] for axis in "XYZ"]) == pytest.approx(
        gyro_bias, abs=0
    )


@pytest.mark.parametrize("tool", FLIGHT_CONTROLLERS)
def test_a_flight_controller_file_says_what_it_left_out(tool: str) -> None:
    export = FLIGHT_CONTROLLERS[tool][0]
    record = make_record()
    written = export(record)
    _, K_accel = matrices(record, "accel")
    _, K_gyro = matrices(record, "gyro")
    name = {"ardupilot": "ArduPilot", "px4": "PX4"}[tool]
    notes = "\n".join(written.notes)
    assert f"{name}: accel misalignment not expressible" in notes
    assert f"K.xy {K_accel[0, 1] * 1e3:+.3f} mrad" in notes
    assert f"{(K_gyro[2, 2] - 1) * 1e6:+.0f} ppm" in notes
    for note in written.notes:
        assert f"# NOTE {note}" in written.text


def test_imucal_says_the_g_sensitivity_is_not_estimated() -> None:
    assert any("K_ga" in note for note in imucal_json(make_record()).notes)
    assert imutk_triad(make_record(), "gyro").notes == ()
