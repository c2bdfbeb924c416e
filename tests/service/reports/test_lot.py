"""The lot report's content against independent computations over simulated lots.

Limits come from the part's YAML file, values are converted to report units
here, and the statistics are written out with the ``statistics`` module, so
none of the expected numbers goes through the code under test.
"""

import dataclasses
import itertools
import math
import statistics
from collections import Counter
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml

from turncal.drivers.sim.imu_model import ImuTruth, parameter_truth
from turncal.service.calibration.records import CalibrationRecord
from turncal.service.plans.search_path import load_profile, shipped_folder
from turncal.service.reports.lot import (
    MIN_OUTLIER_COUNT,
    LotReport,
    LotReportError,
    build_lot_report,
)
from turncal.service.sim.lot import (
    PART,
    PROFILES,
    SimulatedUnit,
    add_simulated_lot,
    recalibrate,
    simulated_record,
)
from turncal.service.store import Store
from turncal.service.store.runs import SlotRequest

MG = 9.80665e-3  # m/s^2
DEG_PER_HOUR = math.pi / 180 / 3600  # rad/s
AXES = "xyz"
NAMES = [
    *(f"{triad}.b.{axis}" for triad in ("accel", "gyro") for axis in AXES),
    *(f"{triad}.K.{row}{col}" for triad in ("accel", "gyro") for row in AXES for col in AXES),
]
D2 = 1.128  # E[range of two normal samples] / sigma
MAD_TO_SIGMA = 1.4826
OUTLIER = 3.5
# Spread of the simulated truths (ImuTruth.random), report units: mg, deg/h, ppm, mrad.
POPULATION_SD = {"accel.b": 10.0, "gyro.b": 0.2 * 3600, "diag": 3000.0, "off": 2.0}

LOT = "L-MAIN"
COUNT = 60
UNCALIBRATED = 3
# Unit index -> overrides (report units); the limits below are SIM-IMU's (60 mg, 4500 deg/h,
# 12 mrad, gyro residual RMS 1000 deg/h).
OVERRIDES: dict[int, dict[str, float]] = {
    3: {"accel.b.y": 75.0},
    8: {"gyro.K.xy": -20.0},
    12: {"accel.b.y": -70.0, "gyro.b.z": 5000.0},
    15: {"residual_rms.gyro": 2000.0},
    21: {"accel.b.x": 90.0},
}
APPROVERS = ("alice", "bob")


def part_file(part: str = PART) -> dict[str, Any]:
    data: dict[str, Any] = yaml.safe_load(
        (shipped_folder("turncal.profiles.parts") / f"{part}.yaml").read_text("utf-8")
    )
    return data


def group(name: str) -> str:
    triad, kind, axes = name.split(".")
    if kind == "b":
        return f"{triad}.b"
    return f"{triad}.K.diag" if axes[0] == axes[1] else f"{triad}.K.off"


def yaml_limits() -> dict[str, tuple[float, float]]:
    """Each parameter's interval from the part file: an exact name wins over its group."""
    params = part_file()["params"]
    return {name: tuple(params.get(name, params[group(name)])) for name in NAMES}


def unit_of(name: str) -> str:
    triad, kind, _ = name.split(".")
    if kind == "b":
        return "mg" if triad == "accel" else "deg/h"
    return "ppm" if group(name).endswith("diag") else "mrad"


def report_per_si(name: str) -> float:
    """Report units per SI unit, written out: mg, deg/h, ppm (K diagonal), mrad (off it)."""
    if name.startswith("accel.b"):
        return 1 / MG
    if name.startswith("gyro.b"):
        return 1 / DEG_PER_HOUR
    return 1e6 if group(name).endswith("diag") else 1e3


def to_report(name: str, si: float) -> float:
    """An SI estimate in report units; the K diagonal as its deviation from 1."""
    return (si - 1.0 if group(name).endswith("diag") else si) * report_per_si(name)


def predicted_sd(name: str) -> float:
    kind = name.split(".")[1]
    return POPULATION_SD[group(name) if kind == "b" else group(name).rsplit(".", 1)[1]]


def expected_failures(overrides: dict[str, float]) -> list[str]:
    """The checks an override breaks against the part file's limits."""
    spec, limits = part_file(), yaml_limits()
    broken = []
    for key, value in overrides.items():
        if key.startswith("residual_rms."):
            if value > spec["residual_rms_max"][key.split(".")[1]]:
                broken.append(key)
        elif not limits[key][0] <= value <= limits[key][1]:
            broken.append(key)
    return broken


def reason_mentions(reason: str, check: str) -> bool:
    """A Pareto reason names its check: the parameter, or "<triad> residual RMS"."""
    if check.startswith("residual_rms."):
        return reason.startswith(f"{check.split('.')[1]} residual RMS")
    return reason.startswith(f"{check} ")


def stored_versions(store: Store, serials: list[str]) -> list[CalibrationRecord]:
    """Every stored version of these units, in calibration (production) order."""
    records = [record for serial in serials for record in store.history(serial)]
    return sorted(records, key=lambda record: record.id or 0)


def hand_capability(
    values: list[float], limits: tuple[float, float]
) -> tuple[float, float, float, float, float, float]:
    """mean, stdev, min, max, Cpk (moving range / d2) and Ppk, with the statistics module."""
    mean, stdev = statistics.mean(values), statistics.stdev(values)
    within = statistics.mean(abs(b - a) for a, b in itertools.pairwise(values)) / D2
    margin = min(limits[1] - mean, mean - limits[0])
    return mean, stdev, min(values), max(values), margin / (3 * within), margin / (3 * stdev)


def assert_parameters_match(report: LotReport, records: list[CalibrationRecord]) -> None:
    limits = yaml_limits()
    summaries = {summary.name: summary for summary in report.parameters}
    assert set(summaries) == set(NAMES)
    for name in NAMES:
        values = [to_report(name, record.params[name].estimate) for record in records]
        mean, stdev, low, high, cpk, ppk = hand_capability(values, limits[name])
        summary = summaries[name]
        assert summary.unit == unit_of(name)
        assert summary.limits == limits[name]
        result = summary.capability
        assert result.count == len(records)
        assert summary.values.tolist() == pytest.approx(values, rel=1e-12, abs=1e-9)
        assert result.mean == pytest.approx(mean, rel=1e-9), name
        assert result.std == pytest.approx(stdev, rel=1e-9), name
        assert (result.minimum, result.maximum) == pytest.approx((low, high), rel=1e-12)
        assert result.cpk == pytest.approx(cpk, rel=1e-9), name
        assert result.ppk == pytest.approx(ppk, rel=1e-9), name


@pytest.fixture(scope="module")
def main_lot(
    tmp_path_factory: pytest.TempPathFactory,
) -> Iterator[tuple[Store, list[SimulatedUnit]]]:
    """COUNT units with OVERRIDES, the last UNCALIBRATED left out; passed units approved by
    alice and bob in turn."""
    with Store.open(tmp_path_factory.mktemp("main") / "lot.sqlite") as store:
        units = add_simulated_lot(
            store,
            LOT,
            COUNT,
            seed=11,
            out_of_limits=OVERRIDES,
            uncalibrated=UNCALIBRATED,
            approver=None,
        )
        passed = [unit for unit in units if unit.record is not None and unit.record.passed]
        for index, unit in enumerate(passed):
            assert unit.record is not None
            store.review_calibration(
                unit.serial, unit.record.version, "approve", APPROVERS[index % 2]
            )
        yield store, units


@pytest.fixture(scope="module")
def main_report(main_lot: tuple[Store, list[SimulatedUnit]]) -> LotReport:
    return build_lot_report(main_lot[0], LOT)


@pytest.fixture
def store(tmp_path: Path) -> Iterator[Store]:
    with Store.open(tmp_path / "lot.sqlite") as opened:
        yield opened


def test_yield_counts_what_the_lot_was_built_with(main_report: LotReport) -> None:
    failing = {index for index, overrides in OVERRIDES.items() if expected_failures(overrides)}
    calibrated = COUNT - UNCALIBRATED
    assert main_report.counts == {
        "passed": calibrated - len(failing),
        "failed": len(failing),
        "no verdict": 0,
        "revoked": 0,
        "not calibrated": UNCALIBRATED,
    }
    assert len(main_report.units) == COUNT
    statuses = {line.serial: line.status for line in main_report.units}
    for index in failing:
        assert statuses[f"{LOT}-{index:04d}"] == "failed"


def test_failure_reasons_are_the_broken_checks_most_frequent_first(main_report: LotReport) -> None:
    checks = Counter(
        check for overrides in OVERRIDES.values() for check in expected_failures(overrides)
    )
    assert checks["accel.b.y"] == 2  # the one reason with two units: it must come first
    bars = main_report.failure_reasons
    assert len(bars) == len(checks)
    expected_order = sorted(checks.items(), key=lambda item: -item[1])
    assert bars[0].count == 2 and reason_mentions(bars[0].reason, "accel.b.y")
    running = 0
    for bar in bars:
        matched = [check for check in checks if reason_mentions(bar.reason, check)]
        assert len(matched) == 1, bar.reason
        assert bar.count == checks[matched[0]]
        running += bar.count
        assert bar.cumulative_percent == pytest.approx(100 * running / checks.total())
    assert [bar.count for bar in bars] == [count for _, count in expected_order]
    assert [bar.reason for bar in bars[1:]] == sorted(bar.reason for bar in bars[1:])  # ties


def test_notes_say_why_a_unit_failed_or_was_not_calibrated(
    main_lot: tuple[Store, list[SimulatedUnit]], main_report: LotReport
) -> None:
    store, _ = main_lot
    lines = {line.serial: line for line in main_report.units}
    for index, overrides in OVERRIDES.items():
        note = lines[f"{LOT}-{index:04d}"].note
        for check in expected_failures(overrides):
            subject = check.split(".")[1] if check.startswith("residual_rms.") else check
            assert subject in note
    slot_reasons = {slot.serial: slot.reason for run in store.runs(lot=LOT) for slot in run.slots}
    for index in range(COUNT - UNCALIBRATED, COUNT):
        line = lines[f"{LOT}-{index:04d}"]
        assert line.status == "not calibrated" and line.calibration is None
        assert slot_reasons[line.serial]
        assert slot_reasons[line.serial] in line.note


def test_a_requeued_unit_keeps_the_reason_of_its_failed_slot(store: Store) -> None:
    units = add_simulated_lot(store, "L-AGAIN", 4, seed=2, uncalibrated=1)
    waiting = units[-1].serial
    (failed_run,) = store.runs(lot="L-AGAIN")
    reason = next(slot.reason for slot in failed_run.slots if slot.serial == waiting)
    store.create_run(
        "SIM-A", [], "", {}, [SlotRequest(1, waiting, "L-AGAIN", PART)]
    )  # queued again
    line = next(line for line in build_lot_report(store, "L-AGAIN").units if line.serial == waiting)
    assert line.status == "not calibrated"
    assert reason in line.note


def test_a_unit_whose_only_calibration_was_revoked_is_not_counted_as_passed(
    store: Store,
) -> None:
    """The issue's lot is the units whose active calibration belongs to it; a revoked
    version is no unit's active one: the unit counts as revoked, out of the statistics."""
    units = add_simulated_lot(store, "L-REV", 5, seed=6)
    revoked = units[0].serial
    store.review_calibration(revoked, 1, "revoke", "carol", "fixture was loose")
    assert store.active_version(revoked) is None
    report = build_lot_report(store, "L-REV")
    line = next(line for line in report.units if line.serial == revoked)
    assert line.status == "revoked"
    assert report.counts["passed"] == len(units) - 1
    assert report.counts["revoked"] == 1
    assert revoked not in {entry.record.serial for entry in report.calibrations}
    assert all(summary.capability.count == len(units) - 1 for summary in report.parameters)


def test_a_revoked_unit_shows_who_revoked_it_and_is_no_approval(store: Store) -> None:
    units = add_simulated_lot(store, "L-REV2", 4, seed=16, approver="alice")
    store.review_calibration(units[1].serial, 1, "revoke", "carol", "fixture was loose")
    for unit in units[2:]:
        store.review_calibration(unit.serial, 1, "revoke", "carol", "wrong profile")
    report = build_lot_report(store, "L-REV2")
    line = next(line for line in report.units if line.serial == units[1].serial)
    assert line.note == "revoked by carol: fixture was loose"
    assert line.calibration is not None and line.calibration.reviewed_by == "carol"
    assert report.approvers == ["alice"]  # units[0] only: the others were revoked since


def test_a_lot_whose_every_calibration_was_revoked_has_nothing_to_report(store: Store) -> None:
    units = add_simulated_lot(store, "L-ALLREV", 2, seed=17)
    for unit in units:
        store.review_calibration(unit.serial, 1, "revoke", "carol", "fixture was loose")
    with pytest.raises(LotReportError, match="revoked"):
        build_lot_report(store, "L-ALLREV")


def test_a_unit_belongs_to_the_lot_of_its_home_version(store: Store) -> None:
    """Recalibrated in another lot, a unit counts there (the lot of its active version)
    and is listed as moved here; moved without a new calibration, it still counts in
    the lot its active version was made in."""
    first = add_simulated_lot(store, "L-A", 3, seed=21)
    second = add_simulated_lot(store, "L-C", 3, seed=22)
    mover, stayer = first[0], second[0]
    store.add_unit(mover.serial, PART, "L-B")
    recalibrate(store, mover, "L-B", seed=23)
    store.add_unit(stayer.serial, PART, "L-D")
    report_a, report_b = build_lot_report(store, "L-A"), build_lot_report(store, "L-B")
    assert [line.serial for line in report_a.units] == [unit.serial for unit in first[1:]]
    assert report_a.moved == [(mover.serial, "L-B")]
    assert all(entry.record.serial != mover.serial for entry in report_a.calibrations)
    (line,) = report_b.units
    assert line.serial == mover.serial and line.calibration is not None
    assert line.calibration.record.version == 2
    assert len(build_lot_report(store, "L-C").units) == 3
    with pytest.raises(LotReportError, match="no unit belongs to it"):
        build_lot_report(store, "L-D")


def test_the_part_is_the_one_the_run_slot_recorded(store: Store) -> None:
    """Re-registering a unit under another part does not make its old lot mixed."""
    units = add_simulated_lot(store, "L-E", 3, seed=24)
    store.add_unit(units[0].serial, "OTHER-IMU", "L-E")
    report = build_lot_report(store, "L-E")
    assert report.part == PART and {line.part for line in report.units} == {PART}


def test_a_tiny_lot_flags_no_outliers(store: Store) -> None:
    """Below MIN_OUTLIER_COUNT values the MAD is one of a couple of gaps: nothing is
    scored, even for a value far out."""
    add_simulated_lot(store, "L-TINY", 5, seed=25, out_of_limits={0: {"accel.b.y": 75.0}})
    report = build_lot_report(store, "L-TINY")
    assert len(report.calibrations) < MIN_OUTLIER_COUNT
    assert report.outliers == []


def test_parameter_statistics_match_the_stored_records(
    main_lot: tuple[Store, list[SimulatedUnit]], main_report: LotReport
) -> None:
    store, units = main_lot
    records = stored_versions(store, [unit.serial for unit in units])
    assert len(records) == COUNT - UNCALIBRATED
    assert_parameters_match(main_report, records)


def test_reported_values_are_the_stored_ones_near_the_truths(
    main_lot: tuple[Store, list[SimulatedUnit]], main_report: LotReport
) -> None:
    """Each estimate is its truth plus noise of about its own 1-sigma (at most 1.25 x)."""
    lines = {line.serial: line for line in main_report.units}
    for unit in main_lot[1]:
        if unit.record is None:
            continue
        reported = lines[unit.serial].calibration
        assert reported is not None
        for name in NAMES:
            value = reported.values[name]
            if name in unit.overrides:
                assert value == pytest.approx(unit.overrides[name], rel=1e-12)
                continue
            sigma = unit.record.params[name].sigma * report_per_si(name)
            assert abs(value - to_report(name, unit.truth[name])) < 6 * 1.25 * sigma, name


def test_outliers_are_the_units_pushed_out_with_their_robust_scores(
    main_lot: tuple[Store, list[SimulatedUnit]], main_report: LotReport
) -> None:
    store, units = main_lot
    records = stored_versions(store, [unit.serial for unit in units])
    expected: dict[tuple[str, str], float] = {}
    for name in NAMES:
        values = [to_report(name, record.params[name].estimate) for record in records]
        median = statistics.median(values)
        mad = statistics.median(abs(value - median) for value in values)
        for record, value in zip(records, values, strict=True):
            score = (value - median) / (MAD_TO_SIGMA * mad)
            if abs(score) > OUTLIER:
                expected[(record.serial, name)] = score
    listed = {(outlier.serial, outlier.parameter): outlier for outlier in main_report.outliers}
    for index, overrides in OVERRIDES.items():
        for name in overrides:
            if name in NAMES:
                assert (f"{LOT}-{index:04d}", name) in listed
    assert set(listed) == set(expected)
    for key, outlier in listed.items():
        assert outlier.score == pytest.approx(expected[key], rel=1e-5)
        assert abs(outlier.score) > OUTLIER
        assert outlier.unit == unit_of(outlier.parameter)
        assert outlier.version == 1
    scores = [abs(outlier.score) for outlier in main_report.outliers]
    assert scores == sorted(scores, reverse=True)


def test_header_names_stations_profiles_approvers_dates_and_limits(
    main_lot: tuple[Store, list[SimulatedUnit]], main_report: LotReport
) -> None:
    store, units = main_lot
    records = stored_versions(store, [unit.serial for unit in units])
    assert main_report.lot == LOT and main_report.part == PART
    assert main_report.stations == sorted({store.run(record.run_id).station for record in records})
    assert len(main_report.stations) == 2
    assert main_report.profiles == sorted((name, load_profile(name).hash) for name in PROFILES)
    assert main_report.approvers == sorted(APPROVERS)
    assert main_report.first_calibration == min(record.created_at for record in records)
    assert main_report.last_calibration == max(record.created_at for record in records)
    assert main_report.first_calibration <= main_report.last_calibration
    version = part_file()["limits_version"]
    assert f"limits version {version}" in main_report.limits_note
    assert PART in main_report.limits_note
    assert main_report.verdict_limits_versions == [version]
    assert main_report.solver_versions == sorted({record.solver_version for record in records})


def test_lot_means_and_spreads_agree_with_the_truth_population(store: Store) -> None:
    """|mean| < 4 sd / sqrt(n) and |s / sd - 1| < 4 / sqrt(2 (n - 1)), sd from ImuTruth.random
    plus the records' own noise (their RMS 1-sigma)."""
    units = add_simulated_lot(store, "L-POP", 200, seed=5)
    report = build_lot_report(store, "L-POP")
    n = len(units)
    assert report.counts["passed"] == n
    records = [unit.record for unit in units if unit.record is not None]
    for summary in report.parameters:
        factor = report_per_si(summary.name)
        noise = math.sqrt(
            statistics.mean((r.params[summary.name].sigma * factor) ** 2 for r in records)
        )
        sd = math.hypot(predicted_sd(summary.name), noise)
        assert summary.capability.count == n
        assert abs(summary.capability.mean) < 4 * sd / math.sqrt(n), summary.name
        assert summary.capability.std is not None
        assert abs(summary.capability.std / sd - 1) < 4 / math.sqrt(2 * (n - 1)), summary.name


def test_a_recalibrated_unit_counts_once_unless_superseded_versions_are_included(
    store: Store,
) -> None:
    units = add_simulated_lot(store, "L-RE", 12, seed=3)
    again = units[4]
    second = recalibrate(store, again, "L-RE", seed=99)
    assert second.version == 2 and second.passed
    report = build_lot_report(store, "L-RE")
    line = next(line for line in report.units if line.serial == again.serial)
    assert line.calibration is not None
    assert (line.calibration.record.version, line.calibration.active) == (2, True)
    assert len(report.calibrations) == 12
    assert all(summary.capability.count == 12 for summary in report.parameters)
    assert report.counts["passed"] == 12
    assert "SIM-C" in report.stations
    chosen = stored_versions(store, [unit.serial for unit in units])
    assert_parameters_match(
        report, [r for r in chosen if (r.serial, r.version) != (again.serial, 1)]
    )

    everything = build_lot_report(store, "L-RE", include_superseded=True)
    versions = [(entry.record.serial, entry.record.version) for entry in everything.calibrations]
    assert (again.serial, 1) in versions and (again.serial, 2) in versions
    assert len(everything.calibrations) == 13
    assert all(summary.capability.count == 13 for summary in everything.parameters)
    assert_parameters_match(everything, stored_versions(store, [unit.serial for unit in units]))
    line = next(line for line in everything.units if line.serial == again.serial)
    assert line.calibration is not None and line.calibration.record.version == 2
    assert everything.counts == report.counts


def test_a_failed_newer_version_leaves_the_unit_reported_with_its_active_one(
    store: Store,
) -> None:
    units = add_simulated_lot(store, "L-FAIL", 8, seed=4)
    again = units[2]
    failed = recalibrate(store, again, "L-FAIL", seed=98, overrides={"accel.b.y": 75.0})
    assert failed.version == 2 and failed.passed is False
    assert store.active_version(again.serial) == 1
    report = build_lot_report(store, "L-FAIL")
    line = next(line for line in report.units if line.serial == again.serial)
    assert line.status == "passed"
    assert line.calibration is not None
    assert (line.calibration.record.version, line.calibration.active) == (1, True)
    assert report.counts["failed"] == 0 and report.counts["passed"] == 8
    assert report.failure_reasons == []
    everything = build_lot_report(store, "L-FAIL", include_superseded=True)
    assert (again.serial, 2) in [
        (e.record.serial, e.record.version) for e in everything.calibrations
    ]
    assert everything.counts == report.counts


def test_an_unknown_lot_is_an_error_naming_it(store: Store) -> None:
    add_simulated_lot(store, "L-REAL", 2, seed=1)
    with pytest.raises(LotReportError, match="L-NOWHERE"):
        build_lot_report(store, "L-NOWHERE")


def test_a_lot_without_calibrations_is_an_error(store: Store) -> None:
    add_simulated_lot(store, "L-WAIT", 4, seed=1, uncalibrated=4)
    with pytest.raises(LotReportError, match="no calibration"):
        build_lot_report(store, "L-WAIT")


def test_a_lot_of_two_parts_is_an_error_naming_both(store: Store) -> None:
    add_simulated_lot(store, "L-MIX", 3, seed=1)
    store.add_unit("OTHER-1", "OTHER-PART", "L-MIX")
    with pytest.raises(LotReportError) as raised:
        build_lot_report(store, "L-MIX")
    assert PART in str(raised.value) and "OTHER-PART" in str(raised.value)


def test_a_part_without_limits_reports_values_without_verdicts(store: Store) -> None:
    part, lot = "NO-LIMITS", "L-NL"
    assert not (shipped_folder("turncal.profiles.parts") / f"{part}.yaml").exists()
    serials = [f"NL-{index}" for index in range(5)]
    for serial in serials:
        store.add_unit(serial, part, lot)
    run_id = store.create_run(
        "SIM-A",
        [],
        "",
        {},
        [SlotRequest(slot, serial, lot, part) for slot, serial in enumerate(serials, 1)],
    )
    rng = np.random.default_rng(21)
    for serial in serials:
        truth = parameter_truth(ImuTruth.random(int(rng.integers(2**32)), serial))
        record = dataclasses.replace(simulated_record(serial, run_id, truth, rng, {}), part=part)
        assert record.passed is None
        store.add_calibration(record)
    report = build_lot_report(store, lot)
    assert report.limits is None
    assert part in report.limits_note
    assert report.counts["no verdict"] == len(serials)
    assert {line.status for line in report.units} == {"no verdict"}
    assert report.quality_limits == {}
    records = stored_versions(store, serials)
    for summary in report.parameters:
        assert summary.limits is None
        assert (summary.capability.cpk, summary.capability.ppk) == (None, None)
        values = [
            to_report(summary.name, record.params[summary.name].estimate) for record in records
        ]
        assert summary.capability.mean == pytest.approx(statistics.mean(values), rel=1e-9)
