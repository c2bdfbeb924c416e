"""The example station files in profiles/stations/ parse, and say what their names say.

They are the station file reference's examples (docs/hardware.md), so a key renamed
or a default tightened in the station file model breaks this test, not a reader.
"""

from __future__ import annotations

from importlib.resources import files
from pathlib import Path

import pytest

from turncal.service.plans.station_file import StationConfigError, load_station

# name -> (turntable driver, {slot id: IMU format})
EXPECTED = {
    "acl-xsens": ("acl", {1: "xsens", 2: "vectornav"}),
    "modbus-az": ("modbus-az", {1: "xsens"}),
    "canopen-402": ("canopen-402", {1: "can-dbc"}),
    "simulated": ("sim", {1: "sim", 2: "sim"}),
}


def example_files() -> dict[str, Path]:
    """Every shipped example station file, by name (file stem)."""
    folder = Path(str(files("turncal.profiles.stations")))
    return {path.stem: path for path in sorted(folder.glob("*.toml"))}


def test_the_four_examples_are_shipped() -> None:
    assert set(EXPECTED) <= set(example_files())


@pytest.mark.parametrize("name", sorted(example_files()))
def test_every_example_parses(name: str) -> None:
    station = load_station(example_files()[name])
    assert station.slot, f"{name}: a station without slots calibrates nothing"


@pytest.mark.parametrize("name", sorted(EXPECTED))
def test_example_has_the_driver_and_slots_of_its_name(name: str) -> None:
    station = load_station(example_files()[name])
    driver, formats = EXPECTED[name]
    assert station.turntable.driver == driver
    assert {slot.id: slot.format for slot in station.slot} == formats


def test_acl_example_limits_the_middle_axis_and_mounts_slot_2() -> None:
    path = example_files()["acl-xsens"]
    station = load_station(path)
    middle = station.turntable.limits.middle
    assert (middle.position_min_deg, middle.position_max_deg) == (-90.0, 90.0)
    assert station.turntable.limits.outer.position_min_deg is None  # continuous
    slot = station.slot_by_id(2)
    assert slot.mounting_deg != [0.0, 0.0, 0.0]
    assert slot.lever_arm_m != [0.0, 0.0, 0.0]
    # its own profile folder, relative to the station file
    assert [Path(folder) for folder in station.folders.profiles] == [
        path.resolve().parent / "profiles"
    ]


def test_modbus_example_scales_each_drive() -> None:
    station = load_station(example_files()["modbus-az"])
    assert [drive.steps_per_degree for drive in station.turntable.drive] == [3600, 3600, 1000]


def test_an_unknown_key_is_refused_naming_it(tmp_path: Path) -> None:
    text = example_files()["acl-xsens"].read_text(encoding="utf-8")
    copy = tmp_path / "station.toml"
    copy.write_text(text.replace("[turntable]\n", "[turntable]\nbaud = 9600\n", 1), "utf-8")
    with pytest.raises(StationConfigError, match=r"turntable\.baud"):
        load_station(copy)
