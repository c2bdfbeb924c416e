"""Motion profiles: YAML plans of static positions and constant-rate steps.

Generators (``static_sweep``, ``static_product``, ``rate_ladder``) are expanded in
file order. Axis lists are (outer, middle, inner); degrees, deg/s, seconds. A
profile may name the chamber temperature it runs at (``temperature``): the
chamber is set and the units soaked before its first step.
Unknown keys are rejected; errors are one line naming the file, field and value.
"""

from __future__ import annotations

import hashlib
import json
import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Annotated, Any, Literal

import yaml
from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from turncal.drivers.turntable.base import AXES
from turncal.service.plans.station_file import AxisLimits, TableLimits

MAX_GENERATED = 10_000  # most steps one generator may produce (guards against typos)

Vector3 = tuple[float, float, float]


class ProfileError(ValueError):
    """A profile is missing, malformed or violates its constraints."""


@dataclass(frozen=True)
class StaticStep:
    """Hold ``angles_deg`` (deg), wait ``settle_s``, then average for ``dwell_s`` (s)."""

    angles_deg: Vector3
    settle_s: float
    dwell_s: float


@dataclass(frozen=True)
class RateStep:
    """From ``start_deg`` (deg) spin at ``rates_deg_s`` (deg/s), wait ``spin_up_s``, dwell (s)."""

    rates_deg_s: Vector3
    start_deg: Vector3
    spin_up_s: float
    dwell_s: float


Step = StaticStep | RateStep


@dataclass(frozen=True)
class Soak:
    """When the units are soaked: each one's own temperature (its IMU's channel) moves
    by less than ``max_rate_c_per_min`` (the slope of a line through its last
    ``hold_s``), at most ``timeout_s`` after the set point is given (IMU-clock s)."""

    max_rate_c_per_min: float
    hold_s: float
    timeout_s: float


@dataclass(frozen=True)
class Temperature:
    """The chamber set point (degC) a profile runs at, reached at ``ramp_c_per_min``
    (None: at once), and when the units count as soaked there."""

    set_point_c: float
    ramp_c_per_min: float | None
    soak: Soak


@dataclass(frozen=True)
class Profile:
    """An expanded profile: its steps in execution order, and its chamber temperature
    (None: the chamber, if any, is left as it is)."""

    name: str
    description: str
    steps: tuple[Step, ...]
    temperature: Temperature | None = None

    @property
    def hash(self) -> str:
        """sha256 hex of a canonical JSON of the expanded steps and the temperature
        (independent of YAML layout; a profile without temperature hashes its steps)."""
        rows: object = [
            {"kind": "static" if isinstance(s, StaticStep) else "rate", **asdict(s)}
            for s in self.steps
        ]
        if self.temperature is not None:
            rows = {"steps": rows, "temperature": asdict(self.temperature)}
        text = json.dumps(rows, sort_keys=True, separators=(",", ":"), allow_nan=False)
        return hashlib.sha256(text.encode("utf-8")).hexdigest()


def combined_hash(profiles: Sequence[Profile]) -> str:
    """One SHA-256 over a run's profiles, in order (the ``profile_hash`` of its calibrations)."""
    return hashlib.sha256("".join(p.hash for p in profiles).encode()).hexdigest()


# --- file schema ---------------------------------------------------------------------------

Finite = Annotated[float, Field(allow_inf_nan=False)]
Dwell = Annotated[float, Field(gt=0.0, allow_inf_nan=False)]
NonNegative = Annotated[float, Field(ge=0.0, allow_inf_nan=False)]
Triple = Annotated[list[Finite], Field(min_length=3, max_length=3)]
Pair = Annotated[list[Finite], Field(min_length=2, max_length=2)]
Law = Literal["linear", "sqrt", "cbrt", "zero"]
_ZERO: list[float] = [0.0, 0.0, 0.0]

_LAWS: dict[str, Callable[[float], float]] = {
    "linear": lambda w: w,
    "sqrt": lambda w: math.copysign(math.sqrt(abs(w)), w),
    "cbrt": math.cbrt,
    "zero": lambda w: 0.0,
}


def _vec(values: Sequence[float]) -> Vector3:
    x, y, z = (float(v) + 0.0 for v in values)  # + 0.0 maps -0.0 to 0.0: stable hash
    return (x, y, z)


def _or(value: float | None, default: float) -> float:
    return default if value is None else value


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, strict=True)


class _Defaults(_Strict):
    dwell_s: Dwell = 30.0
    settle_s: NonNegative = 2.0
    spin_up_s: NonNegative = 3.0


class _StaticTiming(_Strict):
    dwell_s: Dwell | None = None
    settle_s: NonNegative | None = None

    def _at(self, angles: Sequence[float], d: _Defaults) -> StaticStep:
        return StaticStep(
            _vec(angles), _or(self.settle_s, d.settle_s), _or(self.dwell_s, d.dwell_s)
        )


class _RateTiming(_Strict):
    dwell_s: Dwell | None = None
    spin_up_s: NonNegative | None = None

    def _at(self, rates: Sequence[float], start: Sequence[float], d: _Defaults) -> RateStep:
        spin_up, dwell = _or(self.spin_up_s, d.spin_up_s), _or(self.dwell_s, d.dwell_s)
        return RateStep(_vec(rates), _vec(start), spin_up, dwell)


class _Static(_StaticTiming):
    angles_deg: Triple

    def expand(self, d: _Defaults) -> list[Step]:
        return [self._at(self.angles_deg, d)]


class _Rate(_RateTiming):
    rates_deg_s: Triple
    start_deg: Triple = _ZERO

    def expand(self, d: _Defaults) -> list[Step]:
        return [self._at(self.rates_deg_s, self.start_deg, d)]


class _StaticSweep(_StaticTiming):
    """Angles ``start_deg + k * step_deg`` for k = 0 .. count - 1."""

    start_deg: Triple = _ZERO
    step_deg: Triple
    count: int = Field(ge=1, le=MAX_GENERATED)

    def expand(self, d: _Defaults) -> list[Step]:
        pairs = list(zip(self.start_deg, self.step_deg, strict=True))
        return [self._at([s + k * h for s, h in pairs], d) for k in range(self.count)]


class _StaticProduct(_StaticTiming):
    """Each outer angle (slow loop) with each (middle, inner) pair (fast loop)."""

    outer_deg: Annotated[list[Finite], Field(min_length=1)]
    middle_inner_deg: Annotated[list[Pair], Field(min_length=1)]

    def expand(self, d: _Defaults) -> list[Step]:
        return [self._at([o, *mi], d) for o in self.outer_deg for mi in self.middle_inner_deg]


class _RateLadder(_RateTiming):
    """Ladder w = start, start + step, ..., stop (inclusive); axis rates = laws(w)."""

    start_deg_s: Finite
    stop_deg_s: Finite
    step_deg_s: Finite
    laws: Annotated[list[Law], Field(min_length=3, max_length=3)]
    start_deg: Triple = _ZERO

    def _count(self) -> int:
        return round((self.stop_deg_s - self.start_deg_s) / self.step_deg_s) + 1

    @model_validator(mode="after")
    def _reachable(self) -> _RateLadder:
        if self.step_deg_s == 0.0:
            raise ValueError("step_deg_s must not be 0")
        span, n = self.stop_deg_s - self.start_deg_s, self._count() - 1
        if not 0 <= n < MAX_GENERATED or abs(n * self.step_deg_s - span) > 1e-9 * abs(span):
            raise ValueError(
                f"stop_deg_s {self.stop_deg_s:g} is not reachable from start_deg_s "
                f"{self.start_deg_s:g} in at most {MAX_GENERATED} steps of {self.step_deg_s:g}"
            )
        return self

    def expand(self, d: _Defaults) -> list[Step]:
        ladder = [self.start_deg_s + k * self.step_deg_s for k in range(self._count())]
        return [self._at([_LAWS[law](w) for law in self.laws], self.start_deg, d) for w in ladder]


class _StepEntry(_Strict):
    static: _Static | None = None
    rate: _Rate | None = None
    static_sweep: _StaticSweep | None = None
    static_product: _StaticProduct | None = None
    rate_ladder: _RateLadder | None = None

    def _specs(self) -> list[_Static | _Rate | _StaticSweep | _StaticProduct | _RateLadder]:
        specs = (self.static, self.rate, self.static_sweep, self.static_product, self.rate_ladder)
        return [spec for spec in specs if spec is not None]

    @model_validator(mode="after")
    def _exactly_one(self) -> _StepEntry:
        if len(self._specs()) != 1:
            raise ValueError(f"a step needs exactly one of {', '.join(type(self).model_fields)}")
        return self

    def expand(self, d: _Defaults) -> list[Step]:
        return self._specs()[0].expand(d)


class _Soak(_Strict):
    max_rate_c_per_min: Annotated[float, Field(gt=0.0, le=10.0, allow_inf_nan=False)] = 0.05
    hold_s: Annotated[float, Field(ge=10.0, le=86_400.0, allow_inf_nan=False)] = 300.0
    timeout_s: Annotated[float, Field(gt=0.0, le=604_800.0, allow_inf_nan=False)] = 14_400.0

    @model_validator(mode="after")
    def _hold_within_timeout(self) -> _Soak:
        if self.hold_s > self.timeout_s:
            raise ValueError(f"hold_s ({self.hold_s:g}) exceeds timeout_s ({self.timeout_s:g})")
        return self


class _Temperature(_Strict):
    set_point_c: Annotated[float, Field(ge=-100.0, le=200.0, allow_inf_nan=False)]
    ramp_c_per_min: Annotated[float, Field(gt=0.0, le=100.0, allow_inf_nan=False)] | None = None
    soak: _Soak = _Soak()

    def expand(self) -> Temperature:
        soak = Soak(self.soak.max_rate_c_per_min, self.soak.hold_s, self.soak.timeout_s)
        return Temperature(self.set_point_c, self.ramp_c_per_min, soak)


class _ProfileFile(_Strict):
    name: str = Field(min_length=1)
    description: str = ""
    temperature: _Temperature | None = None
    defaults: _Defaults = _Defaults()
    steps: Annotated[list[_StepEntry], Field(min_length=1)]


# --- loading -------------------------------------------------------------------------------


def parse_profile(data: Mapping[str, object], source: str = "profile") -> Profile:
    """Validate a profile mapping and expand its generators."""
    try:
        spec = _ProfileFile.model_validate(data)
    except ValidationError as error:
        first, more = error.errors()[0], error.error_count() - 1
        where = ".".join(str(part) for part in first["loc"]) or "(top level)"
        value = first.get("input")
        shown = "" if isinstance(value, dict) else f" (got {value!r})"
        extra = f" [+{more} more]" if more else ""
        message = first["msg"].removeprefix("Value error, ")
        raise ProfileError(f"{source}: {where}: {message}{shown}{extra}") from None
    steps = tuple(step for entry in spec.steps for step in entry.expand(spec.defaults))
    temperature = None if spec.temperature is None else spec.temperature.expand()
    return Profile(spec.name, spec.description, steps, temperature)


def load_profile_file(path: Path) -> Profile:
    """Read and validate one profile file; ProfileError naming the file if invalid."""
    return parse_profile(read_yaml_mapping(path, ProfileError), str(path))


def read_yaml_mapping(path: Path, error: type[Exception]) -> dict[str, Any]:
    """The YAML mapping in ``path``; ``error`` (naming the file) if unreadable or not a mapping."""
    try:
        data = yaml.safe_load(path.read_text(encoding="utf-8"))
    except OSError as exc:
        raise error(f"{path}: cannot read: {exc.strerror or exc}") from None
    except yaml.YAMLError as exc:
        raise error(f"{path}: not valid YAML: {' '.join(str(exc).split())}") from None
    if not isinstance(data, dict):
        raise error(f"{path}: top level must be a mapping (got {type(data).__name__})")
    return data


# --- checks against the table --------------------------------------------------------------


def _outside(axis: AxisLimits, angle: float) -> str:
    """'' if ``angle`` (deg) is within the axis' position range (or it has none)."""
    low, high = axis.position_min_deg, axis.position_max_deg
    if low is None or high is None or low <= angle <= high:
        return ""
    return f"outside [{low:g}, {high:g}] deg"


def check_limits(profile: Profile, limits: TableLimits) -> list[str]:
    """Every violation of the table's position and rate limits, one message each.

    A rate step on a position-limited axis ends ``r * |r| / a`` (ramps up and down at
    the accel limit) plus ``r * (spin_up_s + dwell_s)`` away from its start angle.
    """
    problems: list[str] = []
    for n, step in enumerate(profile.steps, start=1):
        for k, (name, axis) in enumerate(zip(AXES, limits.axes(), strict=True)):
            if isinstance(step, StaticStep):
                if where := _outside(axis, angle := step.angles_deg[k]):
                    problems.append(f"step {n} (static): {name} angle {angle:g} deg {where}")
                continue
            rate, start = step.rates_deg_s[k], step.start_deg[k]
            end = start + rate * (abs(rate) / axis.accel_max_deg_s2 + step.spin_up_s + step.dwell_s)
            if abs(rate) > axis.rate_max_deg_s:
                problems.append(
                    f"step {n} (rate): {name} rate {rate:g} deg/s exceeds "
                    f"rate_max_deg_s {axis.rate_max_deg_s:g}"
                )
            if where := _outside(axis, start):
                problems.append(f"step {n} (rate): {name} start angle {start:g} deg {where}")
            elif where := _outside(axis, end):
                problems.append(
                    f"step {n} (rate): {name} at {rate:g} deg/s from {start:g} deg "
                    f"would reach {end:g} deg {where}"
                )
    return problems


def _move_time(distance_deg: float, axis: AxisLimits) -> float:
    """Time (s) of a rest-to-rest trapezoidal (or triangular) move at the axis limits."""
    d, v, a = abs(distance_deg), axis.rate_max_deg_s, axis.accel_max_deg_s2
    return d / v + v / a if d >= v * v / a else 2.0 * math.sqrt(d / a)


def _ramp_time(rates: Sequence[float], axes: Sequence[AxisLimits]) -> float:
    """Time (s) for all axes to go between rest and ``rates`` (deg/s) at their accel limits."""
    return max(abs(r) / axis.accel_max_deg_s2 for r, axis in zip(rates, axes, strict=True))


def predict_step_durations(profile: Profile, limits: TableLimits) -> list[float]:
    """Predicted wall time (s) of each step, from the previous step's end state.

    Each step: stop from the previous rates, travel to the step's angles (slowest axis
    governs; continuous axes travel the literal difference, the table being commanded
    in absolute angles), then settle + dwell (static) or ramp to rate at the accel
    limit + spin_up + dwell (rate). Start: at rest at angles 0.
    Approximation: an axis that spun in a rate step ends at an angle not known in
    advance, so its next travel is taken as a full 360 deg (an upper bound).
    """
    axes = limits.axes()
    angles: list[float | None] = [0.0, 0.0, 0.0]  # None: unknown after spinning
    rates: Sequence[float] = (0.0, 0.0, 0.0)
    durations: list[float] = []
    for step in profile.steps:
        target = step.angles_deg if isinstance(step, StaticStep) else step.start_deg
        moves = zip(angles, target, axes, strict=True)
        busy = _ramp_time(rates, axes) + max(
            _move_time(360.0 if now is None else goal - now, axis) for now, goal, axis in moves
        )
        if isinstance(step, StaticStep):
            durations.append(busy + step.settle_s + step.dwell_s)
            angles, rates = list(target), (0.0, 0.0, 0.0)
        else:
            rates = step.rates_deg_s
            durations.append(busy + _ramp_time(rates, axes) + step.spin_up_s + step.dwell_s)
            angles = [goal if r == 0.0 else None for goal, r in zip(target, rates, strict=True)]
    return durations


def profile_summary(profile: Profile) -> dict[str, str | int | float]:
    """Name, hash, step counts and total dwell (s) of a profile, and its set point (degC)."""
    static = sum(isinstance(step, StaticStep) for step in profile.steps)
    summary: dict[str, str | int | float] = {
        "name": profile.name,
        "hash": profile.hash,
        "steps": len(profile.steps),
        "static_steps": static,
        "rate_steps": len(profile.steps) - static,
        "total_dwell_s": sum(step.dwell_s for step in profile.steps),
    }
    if profile.temperature is not None:
        summary["set_point_c"] = profile.temperature.set_point_c
    return summary
