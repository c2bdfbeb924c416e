"""Part limits: loading and validating part files, pass/fail of calibration records."""

import dataclasses
import math
from pathlib import Path
from typing import Any

import pytest
import yaml

from turncal.drivers.sim.imu_model import ImuTruth, parameter_truth
from turncal.service.calibration.records import CalibrationRecord, ParameterEstimate
from turncal.service.calibration.units import report_value
from turncal.service.plans.parts import PARAMETER_NAMES, PartError, PartLimits
from turncal.service.plans.search_path import Folder, SearchPath, shipped_folder

MG = 9.80665e-3  # m/s^2


def search(folder: Path | None) -> SearchPath:
    """The part limits of ``folder`` alone, or the shipped ones."""
    return (
        SearchPath.of(environ={}) if folder is None else SearchPath((), (Folder(folder, "test"),))
    )


def load_part(part: str, folder: Path | None = None) -> PartLimits:
    return search(folder).part(part)


def known_parts(folder: Path | None = None) -> list[str]:
    return [found.name for found in search(folder).parts()]


DEG_PER_HOUR = math.radians(1.0) / 3600.0  # rad/s

LIMITS: dict[str, Any] = {
    "part": "TEST-1",
    "limits_version": 2,
    "description": "test part",
    "params": {
        "accel.b": [-50, 40],
        "gyro.b": [-400, 400],
        "accel.K.diag": [-20000, 20000],
        "accel.K.off": [-10, 10],
        "gyro.K.diag": [-20000, 20000],
        "gyro.K.off": [-10, 10],
        "gyro.b.z": [-300, 300],
    },
    "sigma_max": {"accel.b": 0.5, "gyro.K.diag": 2000, "gyro.K.xy": 1.5},
    "residual_rms_max": {"accel": 5.0, "gyro": 50.0},
    "condition_max": {"accel": 10, "gyro": 50},
}


def write_part(folder: Path, data: dict[str, Any], stem: str = "TEST-1") -> Path:
    path = folder / f"{stem}.yaml"
    path.write_text(yaml.safe_dump(data), encoding="utf-8")
    return path


def si_per_report(name: str) -> float:
    """SI per report unit, written out here rather than taken from service/units.py."""
    if name.startswith("accel.b"):
        return MG
    if name.startswith("gyro.b"):
        return DEG_PER_HOUR
    row, column = name[-2:]
    return 1e-6 if row == column else 1e-3


def to_si(name: str, report: float) -> float:
    """A report-unit value (mg, deg/h, ppm, mrad; K diagonal relative to 1) in SI."""
    diagonal = name.split(".")[-1] in ("xx", "yy", "zz")
    return report * si_per_report(name) + (1.0 if diagonal else 0.0)


def record_at(limits: PartLimits, **report_values: float) -> CalibrationRecord:
    """A record at the centre of every interval with half the allowed sigma,
    residual and condition; ``report_values`` (``gyro_b_z=...``) override estimates."""
    params = {}
    for name in PARAMETER_NAMES:
        low, high = limits.params[name]
        report = report_values.get(name.replace(".", "_"), (low + high) / 2)
        sigma = limits.sigma_max.get(name, 1.0) / 2
        params[name] = ParameterEstimate(to_si(name, report), sigma * si_per_report(name))
    return CalibrationRecord(
        serial="S-1",
        version=1,
        run_id=1,
        solver_version="test",
        profile_hash="0" * 64,
        params=params,
        residual_rms={
            "accel": limits.residual_rms_max["accel"] / 2 * MG,
            "gyro": limits.residual_rms_max["gyro"] / 2 * DEG_PER_HOUR,
        },
        condition={triad: limit / 2 for triad, limit in limits.condition_max.items()},
        part=limits.part,
    )


def with_params(record: CalibrationRecord, **changes: ParameterEstimate) -> CalibrationRecord:
    params = dict(record.params)
    params.update({key.replace("_", "."): value for key, value in changes.items()})
    return dataclasses.replace(record, params=params)


@pytest.fixture
def limits(tmp_path: Path) -> PartLimits:
    write_part(tmp_path, LIMITS)
    return load_part("TEST-1", tmp_path)


# --- the shipped part ------------------------------------------------------------------------


def test_shipped_sim_imu_loads_and_covers_every_parameter() -> None:
    assert "SIM-IMU" in known_parts()
    part = load_part("SIM-IMU")
    assert part.part == "SIM-IMU"
    assert part.limits_version >= 1
    assert list(part.params) == list(PARAMETER_NAMES)
    assert all(low < 0 < high for low, high in part.params.values())
    assert shipped_folder("turncal.profiles.parts").name == "parts"


def test_shipped_sim_imu_passes_simulated_truths() -> None:
    """The true parameters of 500 simulated units lie inside the SIM-IMU intervals."""
    part = load_part("SIM-IMU")
    template = record_at(part)
    for seed in range(500):
        truth = parameter_truth(ImuTruth.random(seed, f"U{seed}"))
        params = {name: ParameterEstimate(truth[name], 0.0) for name in PARAMETER_NAMES}
        verdict = part.evaluate(dataclasses.replace(template, params=params))
        assert verdict.passed, (seed, [failure.message for failure in verdict.failures])


# --- expansion -------------------------------------------------------------------------------


def test_groups_expand_and_exact_names_override(limits: PartLimits) -> None:
    assert limits.params["accel.b.y"] == (-50.0, 40.0)
    assert limits.params["gyro.b.x"] == (-400.0, 400.0)
    assert limits.params["gyro.b.z"] == (-300.0, 300.0)
    assert limits.params["accel.K.zz"] == (-20000.0, 20000.0)
    assert limits.params["accel.K.zx"] == (-10.0, 10.0)
    assert limits.sigma_max["gyro.K.xy"] == 1.5
    assert limits.sigma_max["gyro.K.yy"] == 2000.0
    assert "gyro.K.yx" not in limits.sigma_max
    expected = {"accel.b.x", "accel.b.y", "accel.b.z", "gyro.K.xx", "gyro.K.yy", "gyro.K.zz"}
    assert set(limits.sigma_max) == expected | {"gyro.K.xy"}


def test_known_parts_lists_only_part_files(tmp_path: Path) -> None:
    write_part(tmp_path, LIMITS)
    write_part(tmp_path, {**LIMITS, "part": "B.2"}, "B.2")
    (tmp_path / "README.md").write_text("not a part", encoding="utf-8")
    assert known_parts(tmp_path) == ["B.2", "TEST-1"]
    assert known_parts(tmp_path / "missing") == []


# --- pass / fail -----------------------------------------------------------------------------


def test_a_record_inside_every_limit_passes(limits: PartLimits) -> None:
    verdict = limits.evaluate(record_at(limits))
    assert verdict.passed
    assert verdict.failures == ()
    assert (verdict.part, verdict.limits_version) == ("TEST-1", 2)


def test_limits_are_inclusive(limits: PartLimits, tmp_path: Path) -> None:
    """Limits equal to the record's own report values pass; a hair beyond fails."""
    record = record_at(limits, accel_b_x=33.3, gyro_K_xy=-4.321)
    x_value = report_value("accel.b.x", record.params["accel.b.x"].estimate)
    xy_value = report_value("gyro.K.xy", record.params["gyro.K.xy"].estimate)
    data = params_with(accel_b_x=[-50, x_value], gyro_K_xy=[xy_value, 10])
    tight = load_part("TEST-1", write_part(tmp_path, data).parent)
    assert tight.evaluate(record).passed
    x = record.params["accel.b.x"]
    beyond = with_params(record, accel_b_x=ParameterEstimate(x.estimate * (1 + 1e-12), x.sigma))
    assert [failure.check for failure in tight.evaluate(beyond).failures] == ["accel.b.x"]


def test_values_just_outside_fail_with_their_names(limits: PartLimits) -> None:
    record = record_at(limits, accel_b_y=40.01, gyro_K_zz=-20000.5, accel_K_yx=10.0002)
    verdict = limits.evaluate(record)
    assert not verdict.passed
    checks = {failure.check: failure for failure in verdict.failures}
    assert list(checks) == ["accel.b.y", "accel.K.yx", "gyro.K.zz"]
    assert checks["accel.b.y"].unit == "mg"
    assert checks["accel.b.y"].value == pytest.approx(40.01, rel=1e-12)
    assert (checks["accel.b.y"].low, checks["accel.b.y"].high) == (-50.0, 40.0)
    assert checks["accel.b.y"].message == "accel.b.y = 40.01 mg outside [-50, 40] mg"
    assert checks["gyro.K.zz"].message == "gyro.K.zz = -20000.5 ppm outside [-20000, 20000] ppm"
    assert checks["accel.K.yx"].unit == "mrad"


def test_an_exact_name_overrides_its_group(limits: PartLimits) -> None:
    record = record_at(limits, gyro_b_x=312.4, gyro_b_z=312.4)
    (failure,) = limits.evaluate(record).failures
    assert failure.check == "gyro.b.z"
    assert failure.message == "gyro.b.z = 312.4 deg/h outside [-300, 300] deg/h"
    assert failure.as_dict() == {
        "check": "gyro.b.z",
        "value": failure.value,
        "low": -300.0,
        "high": 300.0,
        "unit": "deg/h",
        "message": failure.message,
    }


def test_a_non_finite_estimate_fails(limits: PartLimits) -> None:
    record = record_at(limits)
    nan = ParameterEstimate(math.nan, record.params["accel.b.z"].sigma)
    record = with_params(record, accel_b_z=nan)
    (failure,) = limits.evaluate(record).failures
    assert failure.check == "accel.b.z"
    assert math.isnan(failure.value)


def test_sigma_above_its_maximum_fails(limits: PartLimits) -> None:
    record = record_at(limits)
    wide = ParameterEstimate(record.params["gyro.K.xy"].estimate, 1600e-6)
    nan_sigma = ParameterEstimate(record.params["accel.b.y"].estimate, math.nan)
    verdict = limits.evaluate(with_params(record, gyro_K_xy=wide, accel_b_y=nan_sigma))
    checks = {failure.check: failure for failure in verdict.failures}
    assert list(checks) == ["sigma:accel.b.y", "sigma:gyro.K.xy"]
    failure = checks["sigma:gyro.K.xy"]
    assert (failure.low, failure.high, failure.unit) == (None, 1.5, "mrad")
    assert failure.value == pytest.approx(1.6, rel=1e-12)
    assert failure.message == "sigma of gyro.K.xy = 1.6 mrad above 1.5 mrad"


def test_residual_rms_is_converted_from_si(limits: PartLimits) -> None:
    record = record_at(limits)
    high = {"accel": 5.5 * MG, "gyro": 49.0 * DEG_PER_HOUR}
    verdict = limits.evaluate(dataclasses.replace(record, residual_rms=high))
    (failure,) = verdict.failures
    assert (failure.check, failure.unit, failure.high) == ("residual_rms:accel", "mg", 5.0)
    assert failure.value == pytest.approx(5.5, rel=1e-12)
    assert failure.message == "accel residual RMS = 5.5 mg above 5 mg"
    gyro = {"accel": 1.0 * MG, "gyro": 51.0 * DEG_PER_HOUR}
    verdict = limits.evaluate(dataclasses.replace(record, residual_rms=gyro))
    assert [(f.check, f.unit) for f in verdict.failures] == [("residual_rms:gyro", "deg/h")]


def test_condition_above_its_maximum_fails(limits: PartLimits) -> None:
    record = record_at(limits)
    poor = dataclasses.replace(record, condition={"accel": 12.5, "gyro": 3.0})
    (failure,) = limits.evaluate(poor).failures
    assert (failure.check, failure.value, failure.high, failure.unit) == (
        "condition:accel",
        12.5,
        10.0,
        "",
    )
    assert failure.message == "accel condition number = 12.5 above 10"


def test_optional_checks_may_be_left_out(limits: PartLimits, tmp_path: Path) -> None:
    bare_dir = tmp_path / "bare"
    bare_dir.mkdir()
    write_part(bare_dir, {key: LIMITS[key] for key in ("part", "limits_version", "params")})
    bare = load_part("TEST-1", bare_dir)
    assert (bare.sigma_max, bare.residual_rms_max, bare.condition_max) == ({}, {}, {})
    assert bare.description == ""
    poor = dataclasses.replace(record_at(limits), condition={"accel": 1e6, "gyro": 1e6})
    assert not limits.evaluate(poor).passed
    assert bare.evaluate(poor).passed


# --- validation ------------------------------------------------------------------------------


def params_with(**changes: Any) -> dict[str, Any]:
    params = {**LIMITS["params"], **{k.replace("_", "."): v for k, v in changes.items()}}
    return {**LIMITS, "params": {k: v for k, v in params.items() if v is not None}}


@pytest.mark.parametrize(
    ("data", "expected"),
    [
        ({**LIMITS, "colour": "red"}, ["colour", "Extra inputs are not permitted", "'red'"]),
        (params_with(accel_b_w=[-1, 1]), ["params.accel.b.w", "unknown parameter or group"]),
        (params_with(accel_K=[-1, 1]), ["params.accel.K", "'accel.K'"]),
        (params_with(gyro_b=[400, -400]), ["params.gyro.b", "min 400 is above max -400"]),
        (params_with(gyro_b=[-400, float("inf")]), ["params.gyro.b.1", "finite", "inf"]),
        (params_with(gyro_b=[-400]), ["params.gyro.b", "at least 2"]),
        (params_with(gyro_b=["-400", 400]), ["params.gyro.b.0", "'-400'"]),
        (
            params_with(accel_K_off=None, accel_K_xy=[-1, 1]),
            ["params", "no limit for accel.K.xz, accel.K.yx, accel.K.yz, accel.K.zx, accel.K.zy"],
        ),
        ({**LIMITS, "limits_version": 0}, ["limits_version", "greater than or equal to 1", "0"]),
        ({**LIMITS, "limits_version": True}, ["limits_version", "True"]),
        ({**LIMITS, "sigma_max": {"gyro.b": -1}}, ["sigma_max.gyro.b", "greater than 0", "-1"]),
        ({**LIMITS, "sigma_max": {"gyro.c": 1}}, ["sigma_max.gyro.c", "unknown parameter"]),
        (
            {**LIMITS, "residual_rms_max": {"magnetometer": 1}},
            ["residual_rms_max.magnetometer", "'accel' or 'gyro'"],
        ),
        ({**LIMITS, "condition_max": {"gyro": float("nan")}}, ["condition_max.gyro", "nan"]),
        ({**LIMITS, "part": "OTHER"}, ["part", "file name stem 'TEST-1'", "'OTHER'"]),
        ({k: v for k, v in LIMITS.items() if k != "params"}, ["params", "Field required"]),
    ],
)
def test_invalid_part_files_are_refused_naming_file_field_and_value(
    tmp_path: Path, data: dict[str, Any], expected: list[str]
) -> None:
    path = write_part(tmp_path, data)
    with pytest.raises(PartError) as error:
        load_part("TEST-1", tmp_path)
    message = str(error.value)
    assert message.startswith(f"{path}: ")
    for fragment in expected:
        assert fragment in message


def test_an_unknown_part_names_the_file_and_the_known_parts(tmp_path: Path) -> None:
    write_part(tmp_path, LIMITS)
    with pytest.raises(
        PartError, match=r"unknown part 'NOPE': no NOPE\.yaml in .*known parts: TEST-1"
    ):
        load_part("NOPE", tmp_path)


@pytest.mark.parametrize("name", ["", "../TEST-1", "a b", "x" * 65])
def test_a_part_name_outside_the_pattern_is_refused(tmp_path: Path, name: str) -> None:
    write_part(tmp_path, LIMITS)
    with pytest.raises(PartError, match="must match"):
        load_part(name, tmp_path)


@pytest.mark.parametrize(
    ("text", "expected"),
    [("params: [1, 2", "not valid YAML"), ("- 1\n- 2\n", "top level must be a mapping (got list)")],
)
def test_unreadable_yaml_is_refused(tmp_path: Path, text: str, expected: str) -> None:
    (tmp_path / "TEST-1.yaml").write_text(text, encoding="utf-8")
    with pytest.raises(PartError) as error:
        load_part("TEST-1", tmp_path)
    assert str(error.value).startswith(f"{tmp_path / 'TEST-1.yaml'}: ")
    assert expected in str(error.value)


def test_the_stated_noise_is_read_in_si_units() -> None:
    noise = load_part("SIM-IMU-MEMS").noise
    accel, gyro = noise["accel"], noise["gyro"]
    assert accel.white_density == pytest.approx(100e-6 * 9.80665)
    assert [(term.sigma / MG * 1e3, term.tau_s) for term in accel.instability] == [
        pytest.approx((50.0, 100.0)),
        pytest.approx((30.0, 300.0)),
    ]
    assert gyro.instability[0].sigma == pytest.approx(5.0 * DEG_PER_HOUR)
    assert load_part("SIM-IMU").noise["accel"].instability == ()


@pytest.mark.parametrize(
    ("noise", "expected"),
    [
        ({"accel": {"bias_instability": [[50]]}}, "noise.accel.bias_instability.0"),
        ({"accel": {"bias_instability": [[50, -1]]}}, "greater than 0"),
        ({"magnetometer": {"white": 1.0}}, "noise.magnetometer"),
        ({"gyro": {"white": 1.0, "flicker": 2.0}}, "noise.gyro.flicker"),
    ],
)
def test_a_bad_noise_section_is_refused_naming_the_field(
    tmp_path: Path, noise: dict[str, Any], expected: str
) -> None:
    write_part(tmp_path, {**LIMITS, "noise": noise})
    with pytest.raises(PartError, match=expected.replace(".", r"\.")):
        load_part("TEST-1", tmp_path)
