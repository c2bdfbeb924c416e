"""The plan check in both solver modes, targets, and the refusals before anything moves."""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np
import pytest

from turncal.service.calibration import kinematics
from turncal.service.calibration.timing import PRIOR_SCALE_SIGMA, estimate_time_base
from turncal.service.plans.acceptance import PlanRefused, accept_plan
from turncal.service.plans.design import (
    NoiseSpec,
    PlanCheck,
    PlannedTable,
    PlannedWindow,
    check_plan,
)
from turncal.service.plans.parts import PartLimits
from turncal.service.plans.profiles import Profile, RateStep, parse_profile
from turncal.service.plans.search_path import SearchPath
from turncal.service.plans.station_file import default_sim_station
from turncal.service.plans.targets import BIAS_FACTOR, PAPER_PLANS, compare

SEARCH = SearchPath.of(environ={})
STATION = default_sim_station()


def check(*names: str) -> PlanCheck:
    return check_plan([SEARCH.profile(name) for name in names], STATION)


def test_the_samples_mode_predicts_far_smaller_gyro_K_sigmas_on_the_paper_plans() -> None:
    """The paper's 21 rates: a regression on every sample against one on 21 means (the
    design document's 10 to 17 times, from the same kinematics)."""
    gyro = check(*PAPER_PLANS).triads["gyro"]
    assert gyro is not None
    for axis in "xyz":
        name = f"gyro.K.{axis}{axis}"
        assert 5.0 < gyro.sigma[name] / gyro.samples_sigma[name] < 25.0


def test_the_accelerometer_samples_of_rate_windows_add_to_its_static_windows() -> None:
    """The samples mode's accelerometer has its static windows and every rate window's
    samples (the lever-arm error free): never less precise than the windows mode, and on
    the paper's 21 minutes of rate windows beside 36 of static ones clearly more."""
    for plan, least in ((PAPER_PLANS, 1.1), (("accel-24", "gyro-quick"), 1.0)):
        accel = check(*plan).triads["accel"]
        assert accel is not None
        gains = [accel.sigma[name] / accel.samples_sigma[name] for name in accel.sigma]
        assert min(gains) >= 1.0 and np.median(gains) > least, (plan, np.round(gains, 3))


def test_the_rapid_plan_reaches_the_paper_in_a_quarter_of_its_dwell() -> None:
    paper, rapid = check(*PAPER_PLANS), check("rapid")
    assert rapid.total_time_s <= paper.dwell_s / 4.0  # 855 s of the paper's 3,420 s
    for mode in ("windows", "samples"):
        verdict = compare(rapid, paper, mode)
        assert verdict.reached, verdict
        assert verdict.worst_matrix[1] <= 1.0 and verdict.worst_bias[1] <= BIAS_FACTOR


def test_the_quick_plan_misses_the_paper_in_the_windows_mode() -> None:
    verdict = compare(check("accel-24", "gyro-quick"), check(*PAPER_PLANS), "windows")
    assert not verdict.reached and verdict.worst_matrix[0].startswith("gyro.K.")


def middle_spin_plan() -> list[Profile]:
    """Static positions for the accelerometer, and two spins of the middle axis while the
    inner one turns slowly: its rate turns through the body during each window, which
    its samples see and its mean averages away."""
    statics = [
        {"static": {"angles_deg": angles, "dwell_s": 10.0}}
        for angles in ([0, 0, 0], [0, 0, 90], [0, 0, 180], [0, 0, 270], [0, 90, 0], [0, -90, 0])
    ]
    rates = [
        {"rate": {"rates_deg_s": [0, -140, -18], "start_deg": [0, -15, 15], "dwell_s": 10.0}},
        {"rate": {"rates_deg_s": [4, -40, -16], "start_deg": [300, 60, 150], "dwell_s": 10.0}},
    ]
    profile = parse_profile({"name": "middle-spin", "description": "x", "steps": statics + rates})
    return [profile]


def test_a_plan_whose_samples_the_solver_would_set_aside_is_refused_in_both_modes() -> None:
    """The middle axis spins fast: each window's own time base is then nearly degenerate
    with K (a time shift of a vector turning about the middle axis is a turn of the
    frame), so the solver sets its samples aside, and the plan check predicts that:
    the gyro K is determined in neither mode (a check of the linearisation against the
    joint solution instead would keep them; not built)."""
    plan = middle_spin_plan()
    for station in (STATION, STATION.with_solver_mode("samples")):
        with pytest.raises(PlanRefused, match=r"gyro.K.* not determined"):
            accept_plan(plan, station)


def test_a_plan_whose_predicted_sigma_fails_the_part_is_refused() -> None:
    part = SEARCH.part("SIM-IMU")
    tight = dataclasses.replace(part, sigma_max={**part.sigma_max, "gyro.K.zz": 1.0})
    plan = [SEARCH.profile("accel-24"), SEARCH.profile("gyro-quick")]
    accept_plan(plan, STATION, part)
    with pytest.raises(PlanRefused, match=r"predicted sigma of gyro.K.zz .* above part SIM-IMU"):
        accept_plan(plan, STATION, tight)


def test_limits_are_judged_at_the_noise_the_part_states() -> None:
    plan = [SEARCH.profile("accel-24"), SEARCH.profile("gyro-quick")]
    part: PartLimits = SEARCH.part("SIM-IMU-MEMS")
    predicted = accept_plan(plan, STATION, part).check.triads["gyro"]
    default = check("accel-24", "gyro-quick").triads["gyro"]
    assert predicted is not None and default is not None
    stated = part.noise["gyro"].white_density
    assert stated is not None
    ratio = predicted.sigma["gyro.K.xx"] / default.sigma["gyro.K.xx"]
    assert ratio == pytest.approx(stated / (0.005 * 3.141592653589793 / 180.0), rel=1e-6)


@pytest.mark.parametrize("step_index", [1, 4], ids=["40-deg-s", "160-deg-s"])
def test_a_planned_mean_reference_sigma_is_the_spread_of_the_time_base_fit(
    step_index: int,
) -> None:
    """The windows mode's predicted reference sigma of one planned rate window of
    gyro-quick against the real estimator: 200 windows with white noise at the plan's
    density and true offsets and clock scales drawn from the priors, each fitted by
    ``estimate_time_base``; the spread of the mean reference's error agrees with the
    prediction within 20 % per axis (the spread of 200 draws is known to about 5 %)."""
    table = PlannedTable.of(STATION)
    step = SEARCH.profile("gyro-quick").steps[step_index]
    assert isinstance(step, RateStep)
    window = PlannedWindow.of(table, step, NoiseSpec().gyro_dps * np.pi / 180.0)
    rates = np.asarray(step.rates_deg_s, dtype=float)
    tau = window.time - window.time.mean()
    geometry = table.geometry
    gimbal_rates = np.broadcast_to(geometry.gimbal_rates_rad(rates), window.angles_deg.shape)

    def rate_at(angles: np.ndarray) -> np.ndarray:
        gimbal = geometry.gimbal_angles_rad(angles)
        table_rate = kinematics.body_rate(geometry, gimbal, gimbal_rates)
        attitude = kinematics.C_nb(geometry, gimbal)
        return kinematics.angular_rate_reference(attitude, table.earth, table_rate)

    def angles_at(offset_s: float, scale: float, phase_deg: np.ndarray) -> np.ndarray:
        return window.angles_deg + phase_deg + np.outer(offset_s + scale * tau, rates)

    def predict(offset_s: float, scale: float, phase_deg: np.ndarray) -> tuple[Any, Any]:
        angles = angles_at(offset_s, scale, phase_deg)
        rate = rate_at(angles)
        shift = 1e-4  # deg
        partials = np.stack([(rate_at(angles + d) - rate) / shift for d in np.eye(3) * shift])
        return rate, partials

    random = np.random.default_rng(11)
    errors = []
    for _ in range(200):
        offset = random.normal(0.0, table.offset_prior_s)
        scale = random.normal(0.0, PRIOR_SCALE_SIGMA)
        truth = rate_at(angles_at(offset, scale, np.zeros(3)))
        measured = truth + random.normal(0.0, np.sqrt(window.white_variance), truth.shape)
        fit = estimate_time_base(measured, tau, rates, predict, table.offset_prior_s, np.zeros(3))
        estimated = rate_at(angles_at(fit.offset_s, fit.scale, np.zeros(3)))
        errors.append(estimated.mean(axis=0) - truth.mean(axis=0))
    ratio = np.std(errors, axis=0) / np.sqrt(window.reference_variance())
    print(f"measured spread over predicted sigma, x y z: {np.round(ratio, 3)}")
    assert np.all((ratio > 0.8) & (ratio < 1.2)), np.round(ratio, 3)
