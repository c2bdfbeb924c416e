"""What the service answers, typed: runs, slots, verdicts, calibrations, units, events.

Each result keeps the whole JSON object it came from as ``raw``, so that a
field this client does not name yet is still at hand.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

TERMINAL = ("aborted", "completed", "failed", "interrupted")


@dataclass(frozen=True)
class Verdict:
    """The calibration a slot produced: its version and whether it passed the part's limits."""

    version: int
    passed: bool | None
    failures: list[dict[str, Any]]


@dataclass(frozen=True)
class Slot:
    slot: int
    serial: str
    status: str
    reason: str | None
    windows: int
    calibration: Verdict | None


@dataclass(frozen=True)
class Run:
    """A run: its state, progress (0..1) and slots."""

    id: int
    status: str
    reason: str | None
    lot: str
    part: str
    step: int
    steps: int
    fraction: float
    slots: list[Slot]
    raw: dict[str, Any] = field(repr=False)

    @property
    def ended(self) -> bool:
        return self.status in TERMINAL

    @classmethod
    def from_json(cls, data: dict[str, Any]) -> Run:
        progress = data["progress"]
        slots = [
            Slot(
                slot=int(s["slot"]),
                serial=str(s["serial"]),
                status=str(s["status"]),
                reason=s["reason"],
                windows=int(s["windows"]),
                calibration=None
                if s["calibration"] is None
                else Verdict(
                    int(s["calibration"]["version"]),
                    s["calibration"]["passed"],
                    list(s["calibration"]["failures"]),
                ),
            )
            for s in data["slots"]
        ]
        return cls(
            id=int(data["id"]),
            status=str(data["status"]),
            reason=data["reason"],
            lot=str(data["lot"]),
            part=str(data["part"]),
            step=int(progress["step"]),
            steps=int(progress["steps"]),
            fraction=float(progress["fraction"]),
            slots=slots,
            raw=data,
        )


@dataclass(frozen=True)
class Parameter:
    """One calibration parameter in SI (``unit``) and in report units."""

    estimate: float
    sigma: float
    unit: str
    report_estimate: float
    report_sigma: float
    report_unit: str


@dataclass(frozen=True)
class Calibration:
    """One calibration version of a unit, with its review state and verdict."""

    serial: str
    version: int
    run_id: int
    active: bool
    approval: str
    passed: bool | None
    params: dict[str, Parameter]
    raw: dict[str, Any] = field(repr=False)

    @classmethod
    def from_json(cls, data: dict[str, Any]) -> Calibration:
        return cls(
            serial=str(data["serial"]),
            version=int(data["version"]),
            run_id=int(data["run_id"]),
            active=bool(data["active"]),
            approval=str(data["approval"]),
            passed=data["passed"],
            params={name: Parameter(**value) for name, value in data["params"].items()},
            raw=data,
        )


@dataclass(frozen=True)
class Unit:
    """A unit with its calibration state, as ``GET /units`` lists it."""

    serial: str
    part: str
    lot: str
    active_version: int | None
    latest_version: int | None
    passed: bool | None
    approval: str | None

    @classmethod
    def from_json(cls, data: dict[str, Any]) -> Unit:
        return cls(**{name: data[name] for name in cls.__dataclass_fields__})


@dataclass(frozen=True)
class WriteReport:
    """A calibration written into a unit: the version, the 12 register values written per
    triad ("accel", "gyro"; C00..C22, B0..B2), those replaced, and the read-back's largest
    relative difference."""

    serial: str
    version: int
    written: dict[str, list[float]]
    previous: dict[str, list[float]]
    readback_difference: float

    @classmethod
    def from_json(cls, data: dict[str, Any]) -> WriteReport:
        return cls(
            serial=data["serial"],
            version=data["version"],
            written=data["written"],
            previous=data["previous"],
            readback_difference=data["readback_difference"],
        )


@dataclass(frozen=True)
class Event:
    """One Server-Sent Event: its name (state, slot, window, progress, calibration), its
    data and, for journaled events, its id."""

    name: str
    data: dict[str, Any]
    id: int | None
