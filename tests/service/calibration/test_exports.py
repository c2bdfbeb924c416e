"""Calibration exports: JSON and CSV round-trip exactly, the C header compiles and corrects."""

import csv
import dataclasses
import io
import json
import shutil
import subprocess
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from turncal.service.calibration.exports import (
    EXPORT_FORMAT,
    EXPORT_FORMAT_VERSION,
    calibration_c_header,
    calibration_csv,
    calibration_json,
)
from turncal.service.calibration.records import CalibrationRecord, ParameterEstimate
from turncal.service.calibration.solver import parameter_names
from turncal.service.calibration.units import report_scale, report_value

AXES = "xyz"
TRIADS = ("accel", "gyro")
UNIT = {"serial": "0388A1F2", "part": "SIM-IMU", "lot": "LOT-7", "created_at": "2025-01-02"}


def make_record(seed: int = 7, serial: str = "0388A1F2") -> CalibrationRecord:
    """A record with irregular estimates and sigmas (no value is short in decimal)."""
    rng = np.random.default_rng(seed)
    params = {}
    for triad in TRIADS:
        bias_scale = 0.1 if triad == "accel" else 1e-3
        bias = rng.normal(0.0, bias_scale, 3)
        K = np.eye(3) + rng.normal(0.0, 3e-3, (3, 3))
        for k, axis in enumerate(AXES):
            sigma = abs(rng.normal(0.0, bias_scale * 1e-3))
            params[f"{triad}.b.{axis}"] = ParameterEstimate(float(bias[k]), sigma)
        for i, row in enumerate(AXES):
            for j, column in enumerate(AXES):
                sigma = abs(rng.normal(0.0, 1e-5))
                params[f"{triad}.K.{row}{column}"] = ParameterEstimate(float(K[i, j]), sigma)
    drift = {
        f"{triad}.drift.{axis}": ParameterEstimate(float(rng.normal(0.0, 1e-7)), 1e-9 * (k + 1))
        for triad in TRIADS
        for k, axis in enumerate(AXES)
    }
    return CalibrationRecord(
        serial=serial,
        version=3,
        run_id=41,
        solver_version="solver-9",
        profile_hash="ab" * 32,
        params=params,
        residual_rms={
            "accel": float(rng.uniform(1e-4, 1e-3)),
            "gyro": float(rng.uniform(1e-5, 1e-4)),
        },
        condition={"accel": float(rng.uniform(1, 3)), "gyro": float(rng.uniform(5, 30))},
        bias_drift=drift,
        created_at="2025-03-04T05:06:07Z",
        part="SIM-IMU",
        limits_version=2,
        passed=False,
        failures=[{"check": "gyro.b.z", "value": 312.4, "message": "gyro.b.z = 312.4 deg/h"}],
    )


def matrices(record: CalibrationRecord, triad: str) -> tuple[np.ndarray, np.ndarray]:
    """(bias (3,), K (3, 3)) read from the record by name."""
    bias = np.array([record.params[f"{triad}.b.{axis}"].estimate for axis in AXES])
    K = np.array(
        [[record.params[f"{triad}.K.{row}{column}"].estimate for column in AXES] for row in AXES]
    )
    return bias, K


# --- JSON ------------------------------------------------------------------------------------


def test_json_carries_every_number_exactly() -> None:
    record = make_record()
    document = json.loads(json.dumps(calibration_json(record, UNIT), allow_nan=False))
    assert document["format"] == EXPORT_FORMAT
    assert document["format_version"] == EXPORT_FORMAT_VERSION
    assert [document[key] for key in ("serial", "part", "lot", "version", "run_id")] == [
        "0388A1F2",
        "SIM-IMU",
        "LOT-7",
        3,
        41,
    ]
    assert document["created_at"] == record.created_at
    assert document["solver_version"] == record.solver_version
    assert document["profile_hash"] == record.profile_hash
    assert document["units"]["accel.b"] == "m/s^2"
    assert document["units"]["gyro.b"] == "rad/s"
    assert document["units"]["K"] == "1"
    for triad in TRIADS:
        block = document[triad]
        for k, axis in enumerate(AXES):
            value = record.params[f"{triad}.b.{axis}"]
            assert (block["b"][k], block["b_sigma"][k]) == (value.estimate, value.sigma)
            for j, column in enumerate(AXES):
                value = record.params[f"{triad}.K.{axis}{column}"]
                assert block["K"][k][j] == value.estimate
                assert block["K_sigma"][k][j] == value.sigma
    assert document["bias_drift"] == {
        name: {"estimate": value.estimate, "sigma": value.sigma}
        for name, value in record.bias_drift.items()
    }
    assert document["residual_rms"] == record.residual_rms
    assert document["condition"] == record.condition
    assert document["verdict"] == {
        "part": "SIM-IMU",
        "limits_version": 2,
        "passed": False,
        "failures": record.failures,
    }


def test_json_inverse_undoes_k() -> None:
    record = make_record()
    document = calibration_json(record, UNIT)
    for triad in TRIADS:
        K = np.array(document[triad]["K"])
        K_inv = np.array(document[triad]["K_inv"])
        assert np.allclose(K_inv @ K, np.eye(3), rtol=0.0, atol=1e-14)
        assert not np.allclose(K_inv, np.eye(3), rtol=0.0, atol=1e-4)


def test_json_part_falls_back_to_the_unit_row() -> None:
    record = dataclasses.replace(make_record(), part="", limits_version=None, passed=None)
    document = calibration_json(record, {**UNIT, "part": "P-9"})
    assert document["part"] == "P-9"
    assert document["verdict"]["passed"] is None


# --- CSV -------------------------------------------------------------------------------------


def test_csv_parses_back_to_the_record_exactly() -> None:
    record = make_record()
    text = calibration_csv(record, UNIT)
    reader = csv.DictReader(io.StringIO(text))
    assert reader.fieldnames == [
        "parameter",
        "estimate",
        "sigma",
        "unit",
        "report_estimate",
        "report_sigma",
        "report_unit",
    ]
    rows = list(reader)
    assert [row["parameter"] for row in rows] == list(record.params)
    assert len(rows) == 24
    si_units = {"accel.b": "m/s^2", "gyro.b": "rad/s", "accel.K": "1", "gyro.K": "1"}
    for row in rows:
        name = row["parameter"]
        value = record.params[name]
        factor, report_unit = report_scale(name)
        assert float(row["estimate"]) == value.estimate
        assert float(row["sigma"]) == value.sigma
        assert row["unit"] == si_units[name.rsplit(".", 1)[0]]
        assert float(row["report_estimate"]) == report_value(name, value.estimate)
        assert float(row["report_sigma"]) == value.sigma * factor
        assert row["report_unit"] == report_unit


def test_csv_follows_the_record_order() -> None:
    record = make_record()
    reordered = dict(reversed(list(record.params.items())))
    text = calibration_csv(dataclasses.replace(record, params=reordered), UNIT)
    names = [row["parameter"] for row in csv.DictReader(io.StringIO(text))]
    assert names == list(reversed(parameter_names("accel") + parameter_names("gyro")))


# --- C header --------------------------------------------------------------------------------

PRINTER = r"""
#include <stdio.h>
#include "calibration.h"

static void show(const char *name, const float *values, int count) {
    printf("%s", name);
    for (int k = 0; k < count; k++) printf(" %.9g", (double)values[k]);
    printf("\n");
}

int main(void) {
    printf("version %d\n", TURNCAL_CALIBRATION_VERSION);
    show("accel.b", TURNCAL_ACCEL_BIAS, 3);
    show("accel.K_inv", &TURNCAL_ACCEL_K_INV[0][0], 9);
    show("gyro.b", TURNCAL_GYRO_BIAS, 3);
    show("gyro.K_inv", &TURNCAL_GYRO_K_INV[0][0], 9);
    return 0;
}
"""

CORRECTOR = r"""
#include <stdio.h>
#include "calibration.h"

int main(void) {
    const float output[3] = {OUTPUT};
    for (int i = 0; i < 3; i++) {
        float input = 0.0f;
        for (int j = 0; j < 3; j++)
            input += TURNCAL_ACCEL_K_INV[i][j] * (output[j] - TURNCAL_ACCEL_BIAS[j]);
        printf("%.9g\n", (double)input);
    }
    return 0;
}
"""


def compiler() -> str:
    found = shutil.which("cc") or shutil.which("gcc")
    if found is None:
        pytest.skip("no C compiler (cc or gcc) on PATH to compile the exported header")
    return found


def compile_and_run(folder: Path, header: str, source: str = PRINTER) -> str:
    """Build ``source`` against ``header`` (as calibration.h), strictly; its stdout."""
    (folder / "calibration.h").write_text(header, encoding="utf-8")
    (folder / "main.c").write_text(source, encoding="utf-8")
    program = folder / "program"
    flags = ["-std=c99", "-Wall", "-Wextra", "-Werror", "-pedantic"]
    built = subprocess.run(
        [compiler(), *flags, "-o", str(program), str(folder / "main.c")],
        capture_output=True,
        text=True,
    )
    assert built.returncode == 0, built.stderr
    return subprocess.run([str(program)], check=True, capture_output=True, text=True).stdout


def test_c_header_compiles_and_holds_the_bias_and_inverse_k(tmp_path: Path) -> None:
    record = make_record()
    output = compile_and_run(tmp_path, calibration_c_header(record, UNIT))
    lines = dict(line.split(" ", 1) for line in output.splitlines())
    assert int(lines["version"]) == record.version
    for triad in TRIADS:
        bias, K = matrices(record, triad)
        printed_bias = np.array(lines[f"{triad}.b"].split(), dtype=float)
        printed_inverse = np.array(lines[f"{triad}.K_inv"].split(), dtype=float).reshape(3, 3)
        assert np.allclose(printed_bias, bias, rtol=1e-7, atol=0.0)
        assert np.allclose(printed_inverse, np.linalg.inv(K), rtol=1e-7, atol=0.0)


def test_c_header_corrects_a_measurement_in_float32(tmp_path: Path) -> None:
    """input = K_inv (output - b) in float32 recovers the input the model produced."""
    record = make_record()
    bias, K = matrices(record, "accel")
    true_input = np.array([0.3, -9.7, 1.1])
    output = K @ true_input + bias
    source = CORRECTOR.replace("OUTPUT", ", ".join(f"{value!r}f" for value in output.tolist()))
    text = compile_and_run(tmp_path, calibration_c_header(record, UNIT), source)
    recovered = np.array(text.split(), dtype=float)
    float32_step = np.finfo(np.float32).eps * np.abs(output).max()
    assert np.allclose(recovered, true_input, rtol=0.0, atol=8 * float32_step)
    assert not np.allclose(output, true_input, rtol=0.0, atol=100 * float32_step)


def test_c_header_names_the_calibration_in_its_comment() -> None:
    header = calibration_c_header(make_record(), UNIT)
    comment = header.split("*/", 1)[0]
    for fragment in ("0388A1F2", "version:", "3", "run:", "41", "solver-9", "ab" * 32):
        assert fragment in comment
    assert "2025-03-04T05:06:07Z" in comment
    assert "output = K @ input + b" in comment
    assert "m/s^2" in comment and "rad/s" in comment
    assert "do not edit" in comment
    assert "#define TURNCAL_CALIBRATION_VERSION 3" in header


@pytest.mark.parametrize(
    ("serial", "guard"),
    [
        ("0388A1F2", "TURNCAL_CALIBRATION_0388A1F2_H"),
        ("ab-12/x.y", "TURNCAL_CALIBRATION_AB_12_X_Y_H"),
        ("séri*/al", "TURNCAL_CALIBRATION_S_RI__AL_H"),
    ],
)
def test_c_header_guard_is_sanitised_from_the_serial(serial: str, guard: str) -> None:
    header = calibration_c_header(make_record(serial=serial), {**UNIT, "serial": serial})
    assert f"#ifndef {guard}\n#define {guard}\n" in header
    assert header.count("*/") == 2  # the comment block's end and the #endif remark


def test_c_header_with_a_hostile_serial_still_compiles(tmp_path: Path) -> None:
    serial = 'X*/ int broken = "'
    output = compile_and_run(
        tmp_path, calibration_c_header(make_record(serial=serial), {**UNIT, "serial": serial})
    )
    assert output.startswith("version 3\n")


def test_c_header_refuses_a_non_finite_value() -> None:
    record = make_record()
    params: dict[str, Any] = dict(record.params)
    params["gyro.b.y"] = ParameterEstimate(float("nan"), 1.0)
    with pytest.raises(ValueError, match=r"TURNCAL_GYRO_BIAS\[1\].*nan"):
        calibration_c_header(dataclasses.replace(record, params=params), UNIT)
