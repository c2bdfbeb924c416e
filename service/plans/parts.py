"""Pass/fail limits of a part number, read from a ``<PART>.yaml`` limits file.

Every limit is in report units (accel bias mg, gyro bias deg/h, K ppm on the
diagonal and mrad off it; see calibration/units.py) and is inclusive. A group key
(``accel.b``, ``gyro.K.diag``, ``gyro.K.off``, ...) applies to the parameters it
names; an exact parameter name overrides its group. Errors are one line naming
the file, the field and the value.
"""

from __future__ import annotations

import dataclasses
import math
import re
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Annotated, Literal, TypeVar

from pydantic import AfterValidator, BaseModel, ConfigDict, Field, ValidationError, field_validator

from turncal.service.calibration.noise_model import BiasInstability, TriadNoise
from turncal.service.calibration.records import CalibrationRecord
from turncal.service.calibration.solver import AXIS_NAMES, parameter_names
from turncal.service.calibration.units import G_STANDARD, report_scale, report_value
from turncal.service.plans.profiles import read_yaml_mapping

PART_PATTERN = r"^[A-Za-z0-9._-]{1,64}$"
TRIADS = ("accel", "gyro")
PARAMETER_NAMES = tuple(name for triad in TRIADS for name in parameter_names(triad))

Triad = Literal["accel", "gyro"]
Value = TypeVar("Value")


class PartError(ValueError):
    """A part file is missing, malformed or leaves a parameter unchecked."""


def _group_members() -> dict[str, tuple[str, ...]]:
    """Group key -> the exact parameter names it covers (groups do not overlap)."""
    groups: dict[str, tuple[str, ...]] = {}
    for triad in TRIADS:
        groups[f"{triad}.b"] = tuple(f"{triad}.b.{axis}" for axis in AXIS_NAMES)
        groups[f"{triad}.K.diag"] = tuple(f"{triad}.K.{axis}{axis}" for axis in AXIS_NAMES)
        groups[f"{triad}.K.off"] = tuple(
            f"{triad}.K.{row}{column}"
            for row in AXIS_NAMES
            for column in AXIS_NAMES
            if row != column
        )
    return groups


GROUPS = _group_members()


def _known_key(key: str) -> str:
    if key not in GROUPS and key not in PARAMETER_NAMES:
        raise ValueError(
            f"unknown parameter or group: use a group ({', '.join(GROUPS)}) "
            "or an exact name such as gyro.b.z"
        )
    return key


def _ordered(interval: list[float]) -> list[float]:
    low, high = interval
    if low > high:
        raise ValueError(f"min {low:g} is above max {high:g}")
    return interval


def _expand(values: dict[str, Value]) -> dict[str, Value]:
    """Group and exact keys -> exact names in PARAMETER_NAMES order (exact names win)."""
    exact: dict[str, Value] = {}
    for key, value in values.items():
        for name in GROUPS.get(key, ()):
            exact.setdefault(name, value)
    exact.update({key: value for key, value in values.items() if key in PARAMETER_NAMES})
    return {name: exact[name] for name in PARAMETER_NAMES if name in exact}


Finite = Annotated[float, Field(allow_inf_nan=False)]
Positive = Annotated[float, Field(gt=0.0, allow_inf_nan=False)]
Key = Annotated[str, AfterValidator(_known_key)]
Interval = Annotated[list[Finite], Field(min_length=2, max_length=2), AfterValidator(_ordered)]


class _TriadNoiseFile(BaseModel):
    """A triad's noise as its datasheet states it, per axis: white noise density
    (accel ug/sqrt(Hz), gyro deg/s/sqrt(Hz)) and bias instability terms
    [std (accel ug, gyro deg/h), correlation time s]."""

    model_config = ConfigDict(extra="forbid", frozen=True, strict=True)

    white: Positive | None = None
    bias_instability: list[Annotated[list[Positive], Field(min_length=2, max_length=2)]] = []

    def in_si(self, triad: str) -> TriadNoise:
        if triad == "accel":  # ug/sqrt(Hz) and ug
            white_unit = bias_unit = 1e-6 * G_STANDARD
        else:  # deg/s/sqrt(Hz) and deg/h
            white_unit, bias_unit = math.radians(1.0), math.radians(1.0) / 3600.0
        return TriadNoise(
            None if self.white is None else self.white * white_unit,
            tuple(BiasInstability(std * bias_unit, tau) for std, tau in self.bias_instability),
        )


class _PartFile(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, strict=True)

    part: str = Field(pattern=PART_PATTERN)
    limits_version: int = Field(ge=1)
    description: str = ""
    params: dict[Key, Interval]
    sigma_max: dict[Key, Positive] = {}
    residual_rms_max: dict[Triad, Positive] = {}
    condition_max: dict[Triad, Annotated[float, Field(ge=1.0, allow_inf_nan=False)]] = {}
    noise: dict[Triad, _TriadNoiseFile] = {}

    @field_validator("params")
    @classmethod
    def _covers_all(cls, params: dict[str, list[float]]) -> dict[str, list[float]]:
        uncovered = [name for name in PARAMETER_NAMES if name not in _expand(params)]
        if uncovered:
            raise ValueError(
                f"no limit for {', '.join(uncovered)}: every one of the "
                f"{len(PARAMETER_NAMES)} parameters needs a group or an exact name"
            )
        return params


@dataclass(frozen=True)
class Failure:
    """One failed check; ``value`` and the limits in report units (``unit``)."""

    check: str
    value: float
    low: float | None
    high: float | None
    unit: str
    message: str

    def as_dict(self) -> dict[str, object]:
        return asdict(self)


@dataclass(frozen=True)
class Verdict:
    """The outcome of one calibration against one version of a part's limits."""

    part: str
    limits_version: int
    passed: bool
    failures: tuple[Failure, ...]


def _above(check: str, what: str, value: float, high: float, unit: str) -> list[Failure]:
    """One failure if ``value`` exceeds ``high`` (NaN fails too), else none."""
    if value <= high:
        return []
    shown = f" {unit}" if unit else ""
    message = f"{what} = {value:.6g}{shown} above {high:g}{shown}"
    return [Failure(check, value, None, high, unit, message)]


@dataclass(frozen=True)
class PartLimits:
    """The limits of one part, expanded to exact parameter names (report units)."""

    part: str
    limits_version: int
    description: str
    params: dict[str, tuple[float, float]]
    sigma_max: dict[str, float]
    residual_rms_max: dict[str, float]
    condition_max: dict[str, float]
    noise: dict[str, TriadNoise] = dataclasses.field(default_factory=dict)
    """The datasheet's noise per triad (SI), which the solver weighs the windows with."""

    def evaluate(self, record: CalibrationRecord) -> Verdict:
        """Check every parameter, sigma, residual RMS and condition number of ``record``.

        ``record`` holds all 24 parameters and both triads' residual RMS and condition.
        """
        failures = [
            *self._parameter_failures(record),
            *self._sigma_failures(record),
            *self._residual_failures(record),
            *self._condition_failures(record),
        ]
        return Verdict(self.part, self.limits_version, not failures, tuple(failures))

    def judge(self, record: CalibrationRecord) -> CalibrationRecord:
        """``record`` with this part's verdict on it (part, limits version, pass, failures)."""
        verdict = self.evaluate(record)
        return dataclasses.replace(
            record,
            part=self.part,
            limits_version=verdict.limits_version,
            passed=verdict.passed,
            failures=[failure.as_dict() for failure in verdict.failures],
        )

    def _parameter_failures(self, record: CalibrationRecord) -> list[Failure]:
        failures = []
        for name, (low, high) in self.params.items():
            value = report_value(name, record.params[name].estimate)
            if not low <= value <= high:
                unit = report_scale(name)[1]
                message = f"{name} = {value:.6g} {unit} outside [{low:g}, {high:g}] {unit}"
                failures.append(Failure(name, value, low, high, unit, message))
        return failures

    def _sigma_failures(self, record: CalibrationRecord) -> list[Failure]:
        failures = []
        for name, high in self.sigma_max.items():
            factor, unit = report_scale(name)
            sigma = record.params[name].sigma * factor
            failures += _above(f"sigma:{name}", f"sigma of {name}", sigma, high, unit)
        return failures

    def _residual_failures(self, record: CalibrationRecord) -> list[Failure]:
        """Residual RMS is stored in SI; the limits are in mg (accel) and deg/h (gyro)."""
        failures = []
        for triad, high in self.residual_rms_max.items():
            factor, unit = report_scale(f"{triad}.b.x")
            rms = record.residual_rms[triad] * factor
            failures += _above(f"residual_rms:{triad}", f"{triad} residual RMS", rms, high, unit)
        return failures

    def _condition_failures(self, record: CalibrationRecord) -> list[Failure]:
        failures = []
        for triad, high in self.condition_max.items():
            condition = record.condition[triad]
            failures += _above(
                f"condition:{triad}", f"{triad} condition number", condition, high, ""
            )
        return failures


def _first_error(error: ValidationError) -> str:
    first, more = error.errors()[0], error.error_count() - 1
    where = ".".join(str(part) for part in first["loc"] if part != "[key]") or "(top level)"
    value = first.get("input")
    shown = "" if isinstance(value, dict) else f" (got {value!r})"
    extra = f" [+{more} more]" if more else ""
    return f"{where}: {first['msg'].removeprefix('Value error, ')}{shown}{extra}"


def check_part_name(part: str) -> None:
    """PartError unless ``part`` can name a limits file."""
    if not re.fullmatch(PART_PATTERN, part):
        raise PartError(f"part {part!r}: must match {PART_PATTERN}")


def load_part_file(path: Path, part: str) -> PartLimits:
    """Read and validate the limits file of ``part``; PartError naming the file if invalid."""
    data = read_yaml_mapping(path, PartError)
    try:
        spec = _PartFile.model_validate(data)
    except ValidationError as error:
        raise PartError(f"{path}: {_first_error(error)}") from None
    if spec.part != part:
        raise PartError(f"{path}: part: must equal the file name stem {part!r} (got {spec.part!r})")
    intervals = {key: (low, high) for key, (low, high) in spec.params.items()}
    return PartLimits(
        part=spec.part,
        limits_version=spec.limits_version,
        description=spec.description,
        params=_expand(intervals),
        sigma_max=_expand(dict(spec.sigma_max)),
        residual_rms_max={triad: rms for triad, rms in spec.residual_rms_max.items()},
        condition_max={triad: most for triad, most in spec.condition_max.items()},
        noise={triad: stated.in_si(triad) for triad, stated in spec.noise.items()},
    )
