"""Drivers from the station file and the command line's ``DRIVER+URL`` overrides.

``acl+socket://127.0.0.1:9878``, ``xsens+/dev/ttyUSB0``, ``vectornav+socket://...``:
a driver or format name, '+', and a pyserial URL or device path. The same
driver code talks to a real port, a TCP bridge or a simulator.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

from drivers.imu import Imu
from drivers.imu.vectornav import VectorNavImu
from drivers.imu.xsens import XsensImu
from drivers.link import SerialSettings
from drivers.sim import SimBench
from drivers.turntable import Turntable
from drivers.turntable.acl import AclTurntable
from service.simulated import build_bench
from service.station import SerialLine, StationConfig, parse_station

TURNTABLE_DRIVERS = ("acl", "sim")
IMU_FORMATS = ("xsens", "vectornav", "sim")


class DriverConfigError(ValueError):
    """An override or a station entry names a driver that cannot be built."""


def split_target(text: str, known: Sequence[str], what: str) -> tuple[str, str]:
    """``DRIVER+URL`` -> (driver, url); the driver must be one of ``known``."""
    name, plus, url = text.partition("+")
    if not plus or not url:
        raise DriverConfigError(
            f"{what} {text!r}: expected DRIVER+URL, e.g. {known[0]}+socket://127.0.0.1:9878"
        )
    if name not in known:
        raise DriverConfigError(
            f"{what} {text!r}: unknown driver {name!r} (known: {', '.join(known)})"
        )
    return name, url


def apply_overrides(
    station: StationConfig, turntable: str | None, imus: Sequence[str]
) -> StationConfig:
    """The station with ``--turntable DRIVER+URL`` and ``--imu SLOT=FORMAT+URL`` applied."""
    data = station.model_dump(mode="json")
    if turntable:
        driver, url = split_target(turntable, TURNTABLE_DRIVERS, "--turntable")
        data["turntable"].update(driver=driver, url=url)
    slots = {slot["id"]: slot for slot in data["slot"]}
    for item in imus:
        slot_text, equals, target = item.partition("=")
        if not equals or not slot_text.isdigit():
            raise DriverConfigError(
                f"--imu {item!r}: expected SLOT=FORMAT+URL, e.g. 1=xsens+/dev/ttyUSB0"
            )
        fmt, url = split_target(target, IMU_FORMATS, "--imu")
        slot = slots.setdefault(int(slot_text), {"id": int(slot_text)})
        slot.update(format=fmt, url=url)
    data["slot"] = list(slots.values())
    return parse_station(data, "station with overrides")


def _settings(line: SerialLine) -> SerialSettings:
    return SerialSettings(line.baudrate, line.bytesize, line.parity, line.stopbits)


@dataclass(frozen=True)
class StationDrivers:
    """The table and the IMUs of the requested slots, not yet connected.

    ``bench`` is the in-process simulated bench when any part is ``sim``.
    """

    turntable: Turntable
    imus: dict[int, Imu]
    bench: SimBench | None


def build_drivers(station: StationConfig, serials: Mapping[int, str]) -> StationDrivers:
    """Drivers for the slots in ``serials``; simulated parts share one in-process bench."""
    table_config = station.turntable
    simulated = {station.slot_by_id(slot).format == "sim" for slot in serials}
    simulated.add(table_config.driver == "sim")
    if len(simulated) > 1:
        raise DriverConfigError(
            "the simulated table carries only simulated IMUs and they need it: "
            "make the turntable and every requested slot 'sim', or none of them"
        )
    bench = build_bench(station, dict(serials)) if True in simulated else None
    timeout = table_config.timeout_s
    table: Turntable
    if table_config.driver == "sim" and bench is not None:
        table = bench.turntable(timeout)
    elif table_config.driver == "acl":
        axes = (table_config.axes[0], table_config.axes[1], table_config.axes[2])
        table = AclTurntable(table_config.url, axes, timeout, _settings(table_config.serial))
    else:
        raise DriverConfigError(f"turntable driver {table_config.driver!r} is not available yet")
    imus: dict[int, Imu] = {}
    for slot_id in serials:
        slot = station.slot_by_id(slot_id)
        if slot.format == "sim" and bench is not None:
            imus[slot_id] = bench.imu(slot_id)
        elif slot.format == "xsens":
            imus[slot_id] = XsensImu(slot.url, timeout, _settings(slot.serial))
        elif slot.format == "vectornav":
            imus[slot_id] = VectorNavImu(slot.url, timeout, _settings(slot.serial))
        else:
            raise DriverConfigError(
                f"slot {slot_id}: IMU format {slot.format!r} is not available yet"
            )
    return StationDrivers(table, imus, bench)
