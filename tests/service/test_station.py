"""Station files: validated, unknown keys rejected, errors name the field and value."""

from pathlib import Path

import pytest

from service.station import StationConfigError, load_station, parse_station

MINIMAL = {"site": {"latitude_deg": 44.82}}


def test_minimal_station_gets_the_simulated_defaults() -> None:
    station = parse_station(MINIMAL)
    assert station.turntable.driver == "sim" and station.solver.bias_drift
    assert station.turntable.limits.middle.position_min_deg is None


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
