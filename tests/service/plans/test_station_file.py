"""Station files: validated, unknown keys rejected, errors name the field and value."""

from pathlib import Path

import pytest

from turncal.service.plans.station_file import StationConfigError, load_station, parse_station

MINIMAL = {"site": {"latitude_deg": 44.82}}


def test_minimal_station_gets_the_simulated_defaults() -> None:
    station = parse_station(MINIMAL)
    assert station.turntable.driver == "sim" and station.solver.bias_drift
    assert station.turntable.limits.middle.position_min_deg is None


def test_per_axis_drives_take_their_ids_and_scaling() -> None:
    station = parse_station(
        {
            **MINIMAL,
            "turntable": {
                "driver": "modbus-az",
                "url": "tcp://192.0.2.20:502",
                "axes": [11, 12, 200],
                "drive": [{}, {"word_order": "little", "register_base": 1}, {}],
            },
        }
    )
    table = station.turntable
    assert table.axes == [11, 12, 200]
    assert [d.word_order for d in table.drive] == ["big", "little", "big"]
    assert [d.register_base for d in table.drive] == [0, 1, 0]


@pytest.mark.parametrize(
    ("data", "message"),
    [
        (
            {"site": {"latitude_deg": 95}},
            "site.latitude_deg: Input should be less than or equal to 90 (got 95)",
        ),
        ({**MINIMAL, "colour": "red"}, "colour: Extra inputs are not permitted (got 'red')"),
        ({**MINIMAL, "turntable": {"driver": "telnet"}}, "turntable.driver: Input should be"),
        ({**MINIMAL, "turntable": {"signs": [1, 0, 1]}}, "signs must be +1 or -1, got 0"),
        ({**MINIMAL, "slot": [{"id": 1}, {"id": 1}]}, "slot ids must be unique, repeated: [1]"),
        (
            {**MINIMAL, "turntable": {"limits": {"middle": {"position_min_deg": -90}}}},
            "position_min_deg and position_max_deg go together",
        ),
        (
            {**MINIMAL, "turntable": {"driver": "acl", "url": "socket://h:1", "axes": [1, 2, 9]}},
            "axes must be three different ids 1..8 for driver 'acl', got [1, 2, 9]",
        ),
        (
            {**MINIMAL, "turntable": {"driver": "canopen-402", "url": "x", "axes": [1, 2, 128]}},
            "axes must be three different ids 1..127 for driver 'canopen-402'",
        ),
        (
            {**MINIMAL, "turntable": {"drive": [{"steps_per_degree": 0}] * 3}},
            "turntable.drive.0.steps_per_degree: Input should be greater than 0 (got 0)",
        ),
        (
            {**MINIMAL, "turntable": {"drive": [{"word_order": "middle"}] * 3}},
            "turntable.drive.0.word_order: Input should be 'big' or 'little' (got 'middle')",
        ),
        ({**MINIMAL, "turntable": {"drive": [{}] * 2}}, "turntable.drive: List should have"),
        (
            {**MINIMAL, "service": {"max_body_bytes": 10}},
            "service.max_body_bytes: Input should be greater than or equal to 1024 (got 10)",
        ),
        (
            {**MINIMAL, "slot": [{"id": 1, "format": "can-dbc", "url": "u", "can_node": 16}]},
            "slot.0.can_node: Input should be less than or equal to 15 (got 16)",
        ),
        ({**MINIMAL, "sim": {"thermal": "cubic"}}, "sim.thermal: Input should be 'linear-bias'"),
        (
            {**MINIMAL, "sim": {"thermal_hysteresis_c": 1.5}},
            'thermal_hysteresis_c (1.5) needs thermal = "polynomial"',
        ),
    ],
)
def test_bad_fields_are_named(data: dict[str, object], message: str) -> None:
    with pytest.raises(StationConfigError) as error:
        parse_station(data, "station.toml")
    assert str(error.value).startswith("station.toml: ")
    assert message in str(error.value)


def test_files(tmp_path: Path) -> None:
    with pytest.raises(StationConfigError, match="does not exist"):
        load_station(tmp_path / "missing.toml")
    broken = tmp_path / "broken.toml"
    broken.write_text("[site\nlatitude_deg = 1\n")
    with pytest.raises(StationConfigError, match="not valid TOML"):
        load_station(broken)
    good = tmp_path / "good.toml"
    good.write_text('[site]\nlatitude_deg = 10.0\n[[slot]]\nid = 2\nformat = "sim"\n')
    station = load_station(good)
    assert station.slot_by_id(2).rate_hz == 100.0
    with pytest.raises(StationConfigError, match=r"slot 3 is not configured \(station has \[2\]\)"):
        station.slot_by_id(3)
