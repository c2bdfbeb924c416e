"""Calibrations of simulated units on the simulated bench, through the sequencer and store."""

import dataclasses

import numpy as np
import pytest

from tests.support.calibration import calibrate, normalised_errors, resolved
from tests.support.stations import sim_station
from turncal.service.calibration.calibrate import solve_windows
from turncal.service.calibration.units import report_scale
from turncal.service.plans.acceptance import PlanRefused
from turncal.service.plans.design import check_plan
from turncal.service.plans.search_path import load_profile
from turncal.service.station.runner import RunError, RunResult, solve_run
from turncal.service.store import Store
from turncal.service.store.runs import SlotRequest

pytestmark = pytest.mark.system  # whole calibrations, processes or the browser

QUICK = ("accel-24", "gyro-quick")
# At 200x a loaded host's scheduling hiccups become 200 times longer in simulated time:
# under two busy loops one unit's gyro.b.z came out at 5.1 sigma (windows mode, REML only).
# A station runs at 1x; at 100x the same load left every error within 3.4 sigma.
MEMS_SPEED = 100.0


def test_two_slots_recover_truth_within_4_sigma(store: Store) -> None:
    result, truths = calibrate(sim_station(2), store, ["0388A1F2", "0388A1F3"], QUICK)
    errors = normalised_errors(result, truths)
    assert len(errors) == 48
    assert np.max(np.abs(errors)) < 4.0
    windows = store.windows(result.run_id)
    assert len(windows) == 2 * (24 + 6)
    assert store.run(result.run_id).status == "completed"


def assert_honest(errors: dict[str, list[np.ndarray]]) -> None:
    """Per mode: normalised errors with spread 0.7..1.4 and none beyond 5 (printed:
    ``pytest -rP`` shows validation.md's figures)."""
    for mode, per_run in errors.items():
        values = np.concatenate(per_run)
        summary = f"{mode} mode: std {values.std():.2f}, worst {np.max(np.abs(values)):.2f}"
        print(summary)
        assert 0.7 < values.std() < 1.4, summary
        assert np.max(np.abs(values)) < 5.0, summary


def print_K_sigmas(results: dict[str, list[RunResult]]) -> None:
    """Per mode and triad, the median K diagonal sigma over the units (ppm, x / y / z)."""
    for mode, solved in results.items():
        for triad in ("accel", "gyro"):
            medians = [
                np.median(
                    [
                        result.calibrations[slot].params[f"{triad}.K.{axis}{axis}"].sigma * 1e6
                        for result in solved
                        for slot in result.calibrations
                    ]
                )
                for axis in "xyz"
            ]
            print(f"{mode} mode {triad} K sigma ppm: " + " / ".join(f"{m:.1f}" for m in medians))


def gyro_K_sigma(result: RunResult) -> np.ndarray:
    """Every unit's gyro K sigmas (rad/s per rad/s)."""
    return np.array(
        [
            value.sigma
            for record in result.calibrations.values()
            for name, value in record.params.items()
            if name.startswith("gyro.K.")
        ]
    )


def test_reported_sigmas_are_honest_over_20_units(store: Store) -> None:
    """20 units, different truths, solved in both modes from the same windows: honest in
    each, and the samples mode's gyro K sigmas several times smaller (the median ratio:
    on a loaded host some windows' samples are set aside and keep only their means)."""
    errors: dict[str, list[np.ndarray]] = {"windows": [], "samples": []}
    results: dict[str, list[RunResult]] = {"windows": [], "samples": []}
    ratios = []
    for run in range(10):
        serials = [f"{0xA0000000 + 16 * run + slot:08X}" for slot in range(2)]
        result, truths = calibrate(sim_station(2, seed=run + 1), store, serials, QUICK)
        samples = resolved(store, result, "samples")
        errors["windows"].append(normalised_errors(result, truths))
        errors["samples"].append(normalised_errors(samples, truths))
        results["windows"].append(result)
        results["samples"].append(samples)
        assert {r.solver_mode for r in samples.calibrations.values()} == {"samples"}
        ratios.append(gyro_K_sigma(result) / gyro_K_sigma(samples))
    assert np.median(ratios) > 3.0, np.round(np.percentile(ratios, [0, 50, 100]), 1)
    assert len(np.concatenate(errors["samples"])) == 20 * 24
    print_K_sigmas(results)
    assert_honest(errors)


@pytest.mark.parametrize("part", ["SIM-IMU-MEMS", ""], ids=["stated", "reml-only"])
def test_sigmas_stay_honest_under_mems_noise_over_20_units(store: Store, part: str) -> None:
    """A wandering bias ([sim] noise = "mems"), stated by the part or found by REML in the
    units' own residuals alone (the three axes of a triad together): spread 0.7..1.4
    in either mode and none beyond 5 (tests/service/calibration/test_gls.py shows
    independent windows are not)."""
    errors: dict[str, list[np.ndarray]] = {"windows": [], "samples": []}
    results: dict[str, list[RunResult]] = {"windows": [], "samples": []}
    for run in range(10):
        station = sim_station(2, speed=MEMS_SPEED, seed=run + 31)
        station = station.model_copy(
            update={"sim": station.sim.model_copy(update={"noise": "mems"})}
        )
        serials = [f"{0xC0000000 + 16 * run + slot:08X}" for slot in range(2)]
        result, truths = calibrate(station, store, serials, QUICK, part=part)
        samples = resolved(store, result, "samples", part=part)
        errors["windows"].append(normalised_errors(result, truths))
        errors["samples"].append(normalised_errors(samples, truths))
        results["windows"].append(result)
        results["samples"].append(samples)
    print_K_sigmas(results)
    assert_honest(errors)


def test_the_rapid_plan_is_honest_and_keeps_its_predicted_sigmas(store: Store) -> None:
    """The 14-minute plan, two units at 50x: within 4 sigma in both modes, and the median
    ratio of measured to predicted K diagonal sigmas within 20 % for each triad (at 100x
    the host's latencies, a hundred times longer in table time, took one run's median
    to 1.28)."""
    station = sim_station(2, speed=50.0, seed=41)
    result, truths = calibrate(station, store, ["0E000001", "0E000002"], ("rapid",))
    predicted = check_plan([load_profile("rapid")], station).triads
    for solved in (result, resolved(store, result, "samples")):
        mode = next(iter(solved.calibrations.values())).solver_mode
        errors = normalised_errors(solved, truths)
        assert np.max(np.abs(errors)) < 4.0, (mode, np.round(errors, 1))
        for triad in ("accel", "gyro"):
            design = predicted[triad]
            assert design is not None
            expected = design.samples_sigma if mode == "samples" else design.sigma
            ratios = [
                record.params[name].sigma * report_scale(name)[0] / expected[name]
                for record in solved.calibrations.values()
                for name in (f"{triad}.K.{axis}{axis}" for axis in "xyz")
            ]
            print(f"{mode} mode {triad} K measured/predicted: {np.round(ratios, 2)}")
            assert 0.8 < float(np.median(ratios)) < 1.2, (mode, triad, np.round(ratios, 2))


def test_nominal_rate_shortcut_is_wrong(store: Store) -> None:
    """paper-gyro-21 with the commanded rates as reference misses the scale factors."""
    result, truths = calibrate(sim_station(1), store, ["0388A1F2"], ("accel-24", "paper-gyro-21"))
    windows = store.windows(result.run_id, slot=1)
    nominal = [
        dataclasses.replace(w, reference_angular_rate=tuple(np.deg2rad(w.mean_rate_deg_s)))
        if w.kind == "rate"
        else w
        for w in windows
    ]
    truth = np.array([truths[1][f"gyro.K.{axis}"] for axis in ("xx", "yy", "zz")])
    kinematic = solve_windows(windows)["gyro"]
    shortcut = solve_windows(nominal)["gyro"]
    sigma = np.diag(kinematic.K_sigma)
    assert np.all(np.abs(np.diag(kinematic.K) - truth) / sigma < 4.0)
    assert np.max(np.abs(np.diag(shortcut.K) - truth) / sigma) > 50.0
    # The kinematic residual is at the windows' own noise; the shortcut's is the gap between
    # nominal and body rates, thousands of times more (4,200 to 4,700 on the development
    # machine, with two CPU hogs too).
    window_sigma = np.sqrt(
        np.mean(
            [
                np.square(w.angular_rate_standard_error) + np.square(w.reference_rate_sigma)
                for w in windows
            ]
        )
    )
    assert kinematic.residual_rms < 3.0 * window_sigma
    assert shortcut.residual_rms > 100 * kinematic.residual_rms


def test_resolving_makes_version_2_and_keeps_version_1(store: Store) -> None:
    result, _ = calibrate(sim_station(1), store, ["0388A1F2"], QUICK)
    first = store.calibration("0388A1F2", 1)
    second = solve_run(store, result.run_id)[1]
    assert second.version == 2
    assert store.calibration("0388A1F2").version == 2
    assert store.calibration("0388A1F2", 1) == first
    assert second.params == first.params  # same windows, same solver: same numbers


def test_busy_table_is_refused(store: Store) -> None:
    station = sim_station(1)
    store.add_unit("0388A1F2", "P-1", "LOT-T")
    busy = store.create_run(station.name, [], "", {}, [SlotRequest(1, "0388A1F2", "LOT-T", "P-1")])
    store.set_run_status(busy, "running")
    with pytest.raises(RunError, match=f"table busy: run {busy} is running"):
        calibrate(station, store, ["0388A1F2"], QUICK)


def test_gyro_only_plan_is_refused_before_anything_moves(store: Store) -> None:
    with pytest.raises(PlanRefused, match="accel: no windows in the plan"):
        calibrate(sim_station(1), store, ["0388A1F2"], ("gyro-quick",))
    assert store.runs() == []
