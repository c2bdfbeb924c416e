"""The compensation steps on a unit held in memory: identity before a run, the found values
back after it (also when the run is resumed), a read-back that differs undone."""

import asyncio

import numpy as np
import pytest

from turncal.drivers.imu import ImuError
from turncal.drivers.imu.compensation import TRIADS, CompensatedImu, Compensation, Triad
from turncal.service.calibration.records import CalibrationRecord, ParameterEstimate
from turncal.service.plans.parts import PARAMETER_NAMES
from turncal.service.station.unit_compensation import (
    compensation_of,
    found_in_journal,
    found_json,
    neutralise,
    restore,
    write_calibration,
)

FACTORY = Compensation.of_values([1.01, 0, 0, 0, 0.99, 0, 0, 0, 1.0, 0.1, -0.2, 0.0])


class MemoryUnit:
    """A unit's registers in memory; ``skew`` scales what a write stores (a bad write)."""

    def __init__(self, held: dict[Triad, Compensation], skew: float = 1.0) -> None:
        self.held, self.saved, self.skew = dict(held), dict(held), skew
        self.writes: list[Triad] = []

    async def read_compensation(self, triad: Triad) -> Compensation:
        return self.held[triad]

    async def write_compensation(self, triad: Triad, compensation: Compensation) -> None:
        self.writes.append(triad)
        self.held[triad] = Compensation.of_values(compensation.values * self.skew)
        self.skew = 1.0  # only the first write goes wrong

    async def save_compensation(self) -> None:
        self.saved = dict(self.held)

    # the rest of the Imu contract, unused here
    async def connect(self) -> None: ...
    async def close(self) -> None: ...


class Audit:
    def __init__(self) -> None:
        self.calls: list[tuple[Triad, str]] = []

    def __call__(self, triad: Triad, compensation: Compensation, purpose: str) -> None:
        self.calls.append((triad, purpose))


def record(scale: float, bias: float) -> CalibrationRecord:
    params = {}
    for name in PARAMETER_NAMES:
        _, kind, element = name.split(".")
        diagonal = kind == "K" and element[0] == element[1]
        value = scale if diagonal else bias if kind == "b" else 0.001
        params[name] = ParameterEstimate(value, 1e-5)
    return CalibrationRecord("U1", 3, 1, "test", "0" * 64, params, {}, {})


def test_identity_before_a_run_and_what_was_found_back_after_it() -> None:
    unit = MemoryUnit({"accel": FACTORY, "gyro": Compensation.identity()})
    assert isinstance(unit, CompensatedImu)
    audit = Audit()
    done = asyncio.run(neutralise(unit, None, audit))
    assert done is not None
    found, wrote = done
    assert wrote and found["accel"] == FACTORY and unit.writes == ["accel"]
    assert all(unit.held[t].is_identity() for t in TRIADS) and unit.saved["accel"] == FACTORY
    journal = [{"kind": "compensation", "data": found_json(2, "U1", found)}]
    again = found_in_journal(journal, 2)  # a resumed run: the unit holds identity now
    assert again is not None and again["accel"].largest_difference(FACTORY) == 0
    resumed = asyncio.run(neutralise(unit, again, audit))
    assert resumed is not None and resumed[0]["accel"] == again["accel"] and not resumed[1]
    asyncio.run(restore(unit, resumed[0], audit))
    assert unit.held["accel"].largest_difference(FACTORY) == 0 and unit.held["gyro"].is_identity()
    assert audit.calls == [
        ("accel", "identity while calibrating"),
        ("accel", "restored after calibrating"),
    ]
    assert found_in_journal(journal, 1) is None


def test_the_written_registers_undo_the_calibration() -> None:
    calibration = record(1.002, 0.05)
    unit = MemoryUnit({t: Compensation.identity() for t in TRIADS})
    report = asyncio.run(write_calibration(unit, calibration, Audit()))
    for triad, compensation in compensation_of(calibration).items():
        scale = np.full((3, 3), 0.001) + np.eye(3) * (1.002 - 0.001)
        raw = np.array([[1.0, 2.0, 3.0]]) @ scale.T + 0.05  # raw = K truth + b
        np.testing.assert_allclose(compensation.apply(raw), [[1.0, 2.0, 3.0]], atol=1e-12)
        assert unit.saved[triad] == compensation
    assert report.readback_difference == 0 and report.version == 3


def test_a_read_back_that_differs_puts_the_previous_values_back() -> None:
    unit = MemoryUnit({"accel": FACTORY, "gyro": Compensation.identity()}, skew=1.001)
    audit = Audit()
    with pytest.raises(ImuError, match=r"v3 read back 0\.000998 away .*; the previous values"):
        asyncio.run(write_calibration(unit, record(1.002, 0.05), audit))
    assert unit.held["accel"] == FACTORY and unit.saved["accel"] == FACTORY
    assert unit.held["gyro"].is_identity() and unit.saved["gyro"].is_identity()
    assert [purpose for _, purpose in audit.calls] == ["calibration v3"] * 2 + [
        "put back: v3 read back wrong"
    ] * 2
