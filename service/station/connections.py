"""Drivers from the station file and the command line's ``DRIVER+URL`` overrides.

``acl+socket://127.0.0.1:9878``, ``xsens+/dev/ttyUSB0``, ``vectornav+socket://...``:
a driver or format name, '+', and a pyserial URL or device path. ``modbus-az``
takes ``tcp://HOST:PORT`` (Modbus TCP) or a serial port or pyserial URL (Modbus
RTU); ``canopen-402`` and ``can-dbc`` take a CAN bus URL
(``socketcand://HOST:PORT/CHANNEL``). The same driver code talks to a real
port, a TCP bridge or a simulator.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from urllib.parse import urlsplit

from turncal.drivers.chamber import Chamber
from turncal.drivers.chamber.watlow_f4t import WatlowF4t
from turncal.drivers.imu import Imu
from turncal.drivers.imu.can_compensation import can_imu_unit
from turncal.drivers.imu.vectornav import VectorNavImu
from turncal.drivers.imu.xsens import XsensImu
from turncal.drivers.link import SerialSettings
from turncal.drivers.sim import SimBench
from turncal.drivers.turntable import Turntable
from turncal.drivers.turntable.acl import AclTurntable
from turncal.drivers.turntable.canopen402 import Cia402Turntable
from turncal.drivers.turntable.modbus_az import AzDrive, AzModbusTurntable
from turncal.service.plans.station_file import (
    ChamberConfig,
    SerialLine,
    StationConfig,
    TurntableConfig,
    parse_station,
)
from turncal.service.station.simulated_bench import build_bench

TURNTABLE_DRIVERS = ("acl", "modbus-az", "canopen-402", "sim")
IMU_FORMATS = ("xsens", "vectornav", "can-dbc", "sim")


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


def _turntable(config: TurntableConfig) -> Turntable:
    """The hardware driver the station's ``[turntable]`` names."""
    axes = (config.axes[0], config.axes[1], config.axes[2])
    timeout = config.timeout_s
    if config.driver == "acl":
        return AclTurntable(config.url, axes, timeout, _settings(config.serial))
    if config.driver == "modbus-az":
        drives = [
            AzDrive(
                device_id=device,
                steps_per_degree=drive.steps_per_degree,
                word_order=drive.word_order,
                register_base=drive.register_base,
                wrap=limits.position_min_deg is None,
            )
            for device, drive, limits in zip(axes, config.drive, config.limits.axes(), strict=True)
        ]
        parts = urlsplit(config.url)
        if parts.scheme == "tcp":
            if not parts.hostname or parts.port is None:
                raise DriverConfigError(f"turntable url {config.url!r}: expected tcp://HOST:PORT")
            return AzModbusTurntable(f"{parts.hostname}:{parts.port}", "tcp", drives, timeout)
        return AzModbusTurntable(config.url, "rtu", drives, timeout, _settings(config.serial))
    if config.driver == "canopen-402":
        return Cia402Turntable(
            config.url,
            axes,
            [drive.steps_per_degree for drive in config.drive],
            timeout,
            heartbeat_ms=config.heartbeat_ms,
        )
    raise DriverConfigError(f"turntable driver {config.driver!r} needs the simulated bench")


@dataclass(frozen=True)
class StationDrivers:
    """The table and the IMUs of the requested slots, not yet connected.

    ``bench`` is the in-process simulated bench when any part is ``sim``;
    ``chamber`` the station's temperature chamber, when it has one.
    """

    turntable: Turntable
    imus: dict[int, Imu]
    bench: SimBench | None
    chamber: Chamber | None = None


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
    else:
        table = _turntable(table_config)
    imus: dict[int, Imu] = {}
    for slot_id in serials:
        slot = station.slot_by_id(slot_id)
        if slot.format == "sim" and bench is not None:
            imus[slot_id] = bench.imu(slot_id)
        elif slot.format == "xsens":
            imus[slot_id] = XsensImu(slot.url, timeout, _settings(slot.serial))
        elif slot.format == "vectornav":
            imus[slot_id] = VectorNavImu(slot.url, timeout, _settings(slot.serial))
        elif slot.format == "can-dbc":
            imus[slot_id] = can_imu_unit(slot.url, slot.can_node, timeout, slot.dbc)
        else:
            raise DriverConfigError(
                f"slot {slot_id}: IMU format {slot.format!r} is not available yet"
            )
    chamber = None if station.chamber is None else _chamber(station.chamber)
    return StationDrivers(table, imus, bench, chamber)


def _chamber(config: ChamberConfig) -> Chamber:
    """The driver the station's ``[chamber]`` names."""
    return WatlowF4t(config.url, config.timeout_s)
