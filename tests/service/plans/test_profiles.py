"""Motion profiles: shipped plans, validation messages, limits, hash, timing."""

from __future__ import annotations

import math
from collections import Counter
from pathlib import Path

import numpy as np
import pytest

from turncal.service.plans.profiles import (
    ProfileError,
    RateStep,
    Soak,
    StaticStep,
    Temperature,
    check_limits,
    parse_profile,
    predict_step_durations,
    profile_summary,
)
from turncal.service.plans.search_path import SearchPath, load_profile, shipped_folder
from turncal.service.plans.station_file import AxisLimits, TableLimits


def _rot(axis: str, deg: float) -> np.ndarray:
    c, s = math.cos(math.radians(deg)), math.sin(math.radians(deg))
    if axis == "x":
        return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])
    if axis == "y":
        return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


def _one_static(**fields: object) -> dict[str, object]:
    return {"name": "t", "steps": [{"static": {"angles_deg": [0, 0, 0], **fields}}]}


def _error(data: dict[str, object]) -> str:
    with pytest.raises(ProfileError) as caught:
        parse_profile(data, "test.yaml")
    message = str(caught.value)
    assert "\n" not in message
    assert message.startswith("test.yaml: ")
    return message


@pytest.mark.parametrize(
    ("name", "static", "rate", "dwell"),
    [
        ("paper-accel-72", 72, 0, 30.0),
        ("paper-gyro-21", 0, 21, 60.0),
        ("accel-24", 24, 0, 30.0),
        ("gyro-quick", 0, 6, 20.0),
    ],
)
def test_shipped_profiles_load(name: str, static: int, rate: int, dwell: float) -> None:
    profile = load_profile(name)
    assert profile.name == name
    assert profile.description
    summary = profile_summary(profile)
    assert (summary["static_steps"], summary["rate_steps"]) == (static, rate)
    assert summary["total_dwell_s"] == pytest.approx(dwell * (static + rate))
    assert all(step.dwell_s == dwell for step in profile.steps)
    assert check_limits(profile, TableLimits()) == []
    assert load_profile(shipped_folder("turncal.profiles") / f"{name}.yaml").hash == profile.hash


def test_paper_accel_72_steps_all_axes_by_5_deg() -> None:
    steps = load_profile("paper-accel-72").steps
    assert all(isinstance(step, StaticStep) for step in steps)
    assert steps[0] == StaticStep((0.0, 0.0, 0.0), 2.0, 30.0)
    assert steps[1] == StaticStep((5.0, 5.0, 5.0), 2.0, 30.0)
    assert steps[-1] == StaticStep((355.0, 355.0, 355.0), 2.0, 30.0)


def test_paper_gyro_21_ladder_laws() -> None:
    steps = load_profile("paper-gyro-21").steps
    assert all(isinstance(step, RateStep) for step in steps)
    rates = [step.rates_deg_s for step in steps if isinstance(step, RateStep)]
    assert [r[0] for r in rates] == [10.0 * k for k in range(21)]
    assert rates[0] == (0.0, 0.0, 0.0)
    assert rates[-1] == pytest.approx((200.0, 14.142135623730951, 5.848035476425731))
    assert all(step.start_deg == (0.0, 0.0, 0.0) for step in steps if isinstance(step, RateStep))


def test_gyro_quick_ladder() -> None:
    steps = load_profile("gyro-quick").steps
    assert [s.rates_deg_s[0] for s in steps if isinstance(s, RateStep)] == [
        0,
        40,
        80,
        120,
        160,
        200,
    ]


def test_accel_24_is_balanced_cube_group() -> None:
    steps = load_profile("accel-24").steps
    matrices: set[tuple[int, ...]] = set()
    gravity: Counter[tuple[int, ...]] = Counter()
    for step in steps:
        assert isinstance(step, StaticStep)
        outer, middle, inner = step.angles_deg
        C_nb = _rot("z", outer) @ _rot("y", middle) @ _rot("x", inner)
        matrices.add(tuple(np.rint(C_nb).astype(int).ravel()))
        gravity[tuple(np.rint(C_nb.T @ [0.0, 0.0, 1.0]).astype(int))] += 1
    assert len(matrices) == 24
    axes = [tuple(int(v) for v in sign * row) for row in np.eye(3) for sign in (1, -1)]
    assert gravity == dict.fromkeys(axes, 4)


def test_unknown_keys_rejected_naming_them() -> None:
    assert "steps.0.static.dwel_s" in _error(_one_static(dwel_s=30))
    assert "colour" in _error({**_one_static(), "colour": "red"})
    message = _error({"name": "t", "steps": [{"statik": {"angles_deg": [0, 0, 0]}}]})
    assert "steps.0.statik" in message


def test_bad_values_rejected_naming_field_and_value() -> None:
    message = _error(_one_static(dwell_s=-5))
    assert "steps.0.static.dwell_s" in message and "-5" in message
    assert "settle_s" in _error(_one_static(settle_s=-1.0))
    assert "nan" in _error(_one_static(dwell_s=float("nan")))
    assert "steps" in _error({"name": "t", "steps": []})
    assert "'30'" in _error(_one_static(dwell_s="30"))
    sweep = {"start_deg": [0, 0, 0], "step_deg": [5, 5, 5], "count": 0}
    assert "count" in _error({"name": "t", "steps": [{"static_sweep": sweep}]})
    two = {"static": {"angles_deg": [0, 0, 0]}, "rate": {"rates_deg_s": [1, 1, 1]}}
    assert "exactly one of" in _error({"name": "t", "steps": [two]})


@pytest.mark.parametrize(
    ("start", "stop", "step"), [(0, 200, 0), (0, 200, -10), (0, 205, 10), (0, 1e9, 1)]
)
def test_ladder_must_reach_its_stop(start: float, stop: float, step: float) -> None:
    ladder = {"start_deg_s": start, "stop_deg_s": stop, "step_deg_s": step, "laws": ["linear"] * 3}
    assert "steps.0.rate_ladder" in _error({"name": "t", "steps": [{"rate_ladder": ladder}]})


def test_negative_ladder_keeps_sign() -> None:
    ladder = {
        "start_deg_s": -8,
        "stop_deg_s": 8,
        "step_deg_s": 16,
        "laws": ["linear", "sqrt", "cbrt"],
    }
    steps = parse_profile({"name": "t", "steps": [{"rate_ladder": ladder}]}).steps
    rates = [s.rates_deg_s for s in steps if isinstance(s, RateStep)]
    assert rates == [
        pytest.approx((-8.0, -math.sqrt(8.0), -2.0)),
        pytest.approx((8.0, math.sqrt(8.0), 2.0)),
    ]


def test_defaults_and_overrides() -> None:
    data = {
        "name": "t",
        "defaults": {"dwell_s": 10, "settle_s": 1, "spin_up_s": 4},
        "steps": [
            {"static": {"angles_deg": [0, 0, 0]}},
            {"static": {"angles_deg": [0, 0, 0], "dwell_s": 5, "settle_s": 0}},
            {"rate": {"rates_deg_s": [1, 0, 0], "spin_up_s": 0.5}},
        ],
    }
    assert parse_profile(data).steps == (
        StaticStep((0.0, 0.0, 0.0), 1.0, 10.0),
        StaticStep((0.0, 0.0, 0.0), 0.0, 5.0),
        RateStep((1.0, 0.0, 0.0), (0.0, 0.0, 0.0), 0.5, 10.0),
    )


def test_check_limits_names_step_axis_and_values() -> None:
    limits = TableLimits(
        outer=AxisLimits(rate_max_deg_s=100.0),
        middle=AxisLimits(position_min_deg=-90.0, position_max_deg=90.0),
    )
    data = {
        "name": "t",
        "steps": [
            {"static": {"angles_deg": [720, 90, 0]}},
            {"static": {"angles_deg": [0, 120, 0]}},
            {"rate": {"rates_deg_s": [150, 0, 0]}},
            {"rate": {"rates_deg_s": [10, 1, 0], "dwell_s": 100}},
            {"rate": {"rates_deg_s": [0, 0, 0], "start_deg": [0, -95, 0]}},
        ],
    }
    problems = check_limits(parse_profile(data), limits)
    assert len(problems) == 4
    assert problems[0].startswith("step 2 ") and "middle" in problems[0]
    assert "120" in problems[0] and "90" in problems[0]
    assert problems[1].startswith("step 3 ") and "outer" in problems[1]
    assert "150" in problems[1] and "100" in problems[1]
    assert problems[2].startswith("step 4 ") and "middle" in problems[2] and "103" in problems[2]
    assert problems[3].startswith("step 5 ") and "-95" in problems[3]


def test_hash_ignores_layout_and_tracks_values(tmp_path: Path) -> None:
    block = (
        "name: a\n"
        "steps:\n"
        "  - static_sweep:\n"
        "      step_deg: [5, 5, 5]\n"
        "      count: 3\n"
        "  - rate: {rates_deg_s: [1, -0.0, 0]}\n"
    )
    flow = (
        "# same plan, other layout\n"
        "{name: b, description: other, defaults: {dwell_s: 30.0, settle_s: 2}, steps: [\n"
        "  {static: {angles_deg: [0, 0, 0]}}, {static: {angles_deg: [5.0, 5, 5]}},\n"
        "  {static: {angles_deg: [10, 10, 10], dwell_s: 30}},\n"
        "  {rate: {start_deg: [0, 0, 0], rates_deg_s: [1.0, 0, 0]}}]}\n"
    )
    changed = block.replace("count: 3", "count: 4")
    hashes = []
    for i, text in enumerate((block, flow, changed)):
        (tmp_path / f"p{i}.yaml").write_text(text, encoding="utf-8")
        hashes.append(load_profile(tmp_path / f"p{i}.yaml").hash)
    assert hashes[0] == hashes[1] != hashes[2]
    assert len(hashes[0]) == 64


def test_unknown_name_lists_available() -> None:
    with pytest.raises(ProfileError) as caught:
        load_profile("no-such-profile")
    for name in ("paper-accel-72", "paper-gyro-21", "accel-24", "gyro-quick"):
        assert name in [found.name for found in SearchPath.of(environ={}).profiles()]
        assert name in str(caught.value)


def test_file_errors_are_one_line(tmp_path: Path) -> None:
    bad = tmp_path / "bad.yaml"
    bad.write_text("name: [unclosed\nsteps: 1\n", encoding="utf-8")
    for target in (bad, tmp_path / "missing.yaml"):
        with pytest.raises(ProfileError) as caught:
            load_profile(target)
        assert str(caught.value).startswith(str(target)) and "\n" not in str(caught.value)
    bad.write_text("- just a list\n", encoding="utf-8")
    with pytest.raises(ProfileError, match="mapping"):
        load_profile(bad)


def test_predicted_durations() -> None:
    limits = TableLimits()  # 400 deg/s, 200 deg/s^2 on every axis
    data = {
        "name": "t",
        "steps": [
            {"static": {"angles_deg": [90, 0, 0], "settle_s": 1, "dwell_s": 10}},
            {"static": {"angles_deg": [990, 0, 0], "settle_s": 1, "dwell_s": 10}},
            {"rate": {"rates_deg_s": [100, 0, 0], "start_deg": [0, 0, 0], "spin_up_s": 2}},
            {"rate": {"rates_deg_s": [0, 50, 0], "spin_up_s": 2}},
        ],
    }
    durations = predict_step_durations(parse_profile(data), limits)
    triangle_90 = 2.0 * math.sqrt(90.0 / 200.0)  # too short to reach 400 deg/s
    trapezoid_900 = 900.0 / 400.0 + 400.0 / 200.0
    trapezoid_990 = 990.0 / 400.0 + 400.0 / 200.0
    triangle_360 = 2.0 * math.sqrt(360.0 / 200.0)  # outer spun: assumed 360 deg back
    assert durations == pytest.approx(
        [
            triangle_90 + 11.0,
            trapezoid_900 + 11.0,
            trapezoid_990 + 0.5 + 2.0 + 30.0,
            0.5 + triangle_360 + 0.25 + 2.0 + 30.0,
        ]
    )


def test_a_profile_may_name_its_chamber_temperature() -> None:
    plain = parse_profile(_one_static())
    warm = parse_profile({**_one_static(), "temperature": {"set_point_c": 60}})
    assert plain.temperature is None
    assert warm.temperature == Temperature(60.0, None, Soak(0.05, 300.0, 14_400.0))
    assert warm.steps == plain.steps
    hot = parse_profile({**_one_static(), "temperature": {"set_point_c": 85}})
    assert len({plain.hash, warm.hash, hot.hash}) == 3
    assert profile_summary(warm)["set_point_c"] == 60.0
    assert "set_point_c" not in profile_summary(plain)
    ramped = {"set_point_c": -40, "ramp_c_per_min": 2, "soak": {"hold_s": 600, "timeout_s": 9000}}
    cold = parse_profile({**_one_static(), "temperature": ramped})
    assert cold.temperature == Temperature(-40.0, 2.0, Soak(0.05, 600.0, 9000.0))


@pytest.mark.parametrize(
    ("temperature", "named"),
    [
        ({"set_point_c": 500}, "temperature.set_point_c"),
        ({"set_point_c": 20, "ramp_c_per_min": 0}, "temperature.ramp_c_per_min"),
        ({"set_point_c": 20, "soak": {"hold_s": 5}}, "temperature.soak.hold_s"),
        ({"set_point_c": 20, "soak": {"max_rate_c_per_min": -1}}, "soak.max_rate_c_per_min"),
        ({"set_point_c": 20, "soak": {"hold_s": 600, "timeout_s": 60}}, "exceeds timeout_s"),
        ({"set_point": 20}, "temperature.set_point"),
    ],
)
def test_bad_temperatures_are_refused_naming_the_field(
    temperature: dict[str, object], named: str
) -> None:
    assert named in _error({**_one_static(), "temperature": temperature})
