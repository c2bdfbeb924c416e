"""Station configuration: one TOML file, validated, unknown keys rejected.

Angles in degrees, rates deg/s, accelerations deg/s^2, lever arms in metres
(inner-gimbal frame). Axis lists are ordered (outer, middle, inner).
"""

from __future__ import annotations

import tomllib
from pathlib import Path
from typing import Annotated, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from turncal.service.calibration import kinematics
from turncal.service.calibration.records import SolverMode
from turncal.service.calibration.windows import SlotKinematics

Triple = Annotated[list[float], Field(min_length=3, max_length=3)]


class StationConfigError(ValueError):
    """The station file is missing, malformed or inconsistent."""


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class Site(_Strict):
    latitude_deg: float = Field(ge=-90.0, le=90.0)
    height_m: float = Field(default=0.0, ge=-500.0, le=9000.0)
    g_local: float | None = Field(default=None, gt=9.7, lt=9.84)


class AxisLimits(_Strict):
    """Limits of one axis; ``position_*_deg`` None means continuous (slip ring)."""

    rate_max_deg_s: float = Field(default=400.0, gt=0.0)
    accel_max_deg_s2: float = Field(default=200.0, gt=0.0)
    position_min_deg: float | None = None
    position_max_deg: float | None = None

    @model_validator(mode="after")
    def _ordered(self) -> AxisLimits:
        low, high = self.position_min_deg, self.position_max_deg
        if (low is None) != (high is None):
            raise ValueError("position_min_deg and position_max_deg go together")
        if low is not None and high is not None and low >= high:
            raise ValueError(f"position_min_deg {low} must be below position_max_deg {high}")
        return self


class TableLimits(_Strict):
    outer: AxisLimits = AxisLimits()
    middle: AxisLimits = AxisLimits()
    inner: AxisLimits = AxisLimits()

    def axes(self) -> tuple[AxisLimits, AxisLimits, AxisLimits]:
        return (self.outer, self.middle, self.inner)


class SerialLine(_Strict):
    """Serial line settings; ignored for ``socket://`` URLs and ptys."""

    baudrate: int = Field(default=115200, gt=0)
    bytesize: Literal[7, 8] = 8
    parity: Literal["N", "E", "O"] = "N"
    stopbits: Literal[1, 2] = 1


class DriveConfig(_Strict):
    """One per-axis drive (``modbus-az``, ``canopen-402``): scaling and word layout.

    ``steps_per_degree``: drive increments (steps, encoder counts) per degree of
    table angle. ``word_order`` and ``register_base`` apply to Modbus only:
    "big" puts the upper 16-bit word at the lower address (Oriental AZ), and
    ``register_base`` is added to every register address.
    """

    steps_per_degree: float = Field(default=1000.0, gt=0.0)
    word_order: Literal["big", "little"] = "big"
    register_base: int = Field(default=0, ge=0, le=65535)


class TurntableConfig(_Strict):
    """The table: its driver and where it is.

    ``axes``: controller axis numbers (ACL), Modbus device ids (``modbus-az``) or
    CANopen node ids (``canopen-402``) of the (outer, middle, inner) axes.
    ``url``: ``modbus-az`` takes ``tcp://HOST:PORT`` for Modbus TCP, or a serial
    port / pyserial URL for Modbus RTU; ``canopen-402`` takes a CAN bus URL
    (``socketcand://HOST:PORT/CHANNEL``, ``socketcan://can0``, ``slcan://DEVICE``).
    ``link_grace_s``: how long a run waits for a table link that stalled or dropped
    to come back (reconnecting) before it fails; the window it cut is taken again.
    """

    driver: Literal["acl", "modbus-az", "canopen-402", "sim"] = "sim"
    url: str = ""
    serial: SerialLine = SerialLine()
    axes: Annotated[list[int], Field(min_length=3, max_length=3)] = [1, 2, 3]
    drive: Annotated[list[DriveConfig], Field(min_length=3, max_length=3)] = [DriveConfig()] * 3
    heartbeat_ms: int = Field(default=100, ge=10, le=10000)
    geometry: Literal["zyx"] = "zyx"
    signs: Annotated[list[int], Field(min_length=3, max_length=3)] = [1, 1, 1]
    zero_offset_deg: Triple = [0.0, 0.0, 0.0]
    limits: TableLimits = TableLimits()
    timeout_s: float = Field(default=2.0, gt=0.0)
    safe_stop_retry_s: float = Field(default=10.0, ge=0.0)
    link_grace_s: float = Field(default=10.0, ge=0.0, le=600.0)
    poll_interval_s: float = Field(default=0.01, gt=0.0, le=1.0)

    @model_validator(mode="after")
    def _consistent(self) -> TurntableConfig:
        for sign in self.signs:
            if sign not in (-1, 1):
                raise ValueError(f"signs must be +1 or -1, got {sign}")
        highest = {"acl": 8, "sim": 8, "modbus-az": 247, "canopen-402": 127}[self.driver]
        if len(set(self.axes)) != 3 or not all(1 <= axis <= highest for axis in self.axes):
            raise ValueError(
                f"axes must be three different ids 1..{highest} for driver {self.driver!r}, "
                f"got {self.axes}"
            )
        if self.driver != "sim" and not self.url:
            raise ValueError(f"url is required for driver {self.driver!r}")
        return self


class SlotConfig(_Strict):
    """One fixture slot: the IMU's format and link.

    ``can-dbc`` takes a CAN bus URL, the unit's ``can_node`` address on that bus
    and optionally the ``dbc`` file describing its messages (default: the one
    shipped for the simulated unit). ``link_grace_s``: how long a run waits for
    this IMU's link to come back (reconnecting) before it fails (default: the
    turntable's ``link_grace_s``).
    """

    id: int = Field(ge=1, le=64)
    format: Literal["xsens", "vectornav", "can-dbc", "sim"] = "sim"
    url: str = ""
    rate_hz: float = Field(default=100.0, gt=0.0, le=4000.0)
    mounting_deg: Triple = [0.0, 0.0, 0.0]
    lever_arm_m: Triple = [0.0, 0.0, 0.0]
    serial: SerialLine = SerialLine()
    can_node: int = Field(default=0, ge=0, le=15)
    dbc: str | None = None
    sim_serial: str | None = Field(default=None, pattern=r"^[0-9A-Za-z_-]{1,32}$")
    link_grace_s: float | None = Field(default=None, ge=0.0, le=600.0)

    @model_validator(mode="after")
    def _url(self) -> SlotConfig:
        if self.format != "sim" and not self.url:
            raise ValueError(f"url is required for format {self.format!r}")
        return self


class StoreConfig(_Strict):
    keep_raw: bool = True


class SolverConfig(_Strict):
    """Solver options.

    ``bias_drift`` adds a linear bias drift per triad; off gives the paper's model.
    ``mode`` is "windows" (window means, the paper's method) or "samples" (every
    sample of the rate windows as well; ``calibration/samples_solver.py``).
    """

    bias_drift: bool = True
    mode: SolverMode = "windows"


class FoldersConfig(_Strict):
    """A station's own profiles and part limits, searched before the shipped ones.

    Relative paths are relative to the station file.
    """

    profiles: list[str] = Field(default_factory=list)
    parts: list[str] = Field(default_factory=list)


class ChamberConfig(_Strict):
    """The temperature chamber around the table (``[chamber]``): its controller's driver and
    URL (``socket://HOST:5025`` for a Watlow F4T), and what a run watches. Every
    ``poll_interval_s`` (host s) a run reads it; the run stops safely (table stopped,
    chamber conditioning off) when its sensor input is in error, its air leaves
    [``min_c``, ``max_c``] (degC), or its link stays down longer than ``link_grace_s``."""

    driver: Literal["watlow-f4t"] = "watlow-f4t"
    url: str = Field(min_length=1)
    timeout_s: float = Field(default=2.0, gt=0.0, le=60.0)
    poll_interval_s: float = Field(default=2.0, gt=0.0, le=60.0)
    link_grace_s: float = Field(default=30.0, ge=0.0, le=600.0)
    min_c: float = Field(default=-45.0, ge=-100.0, le=200.0)
    max_c: float = Field(default=90.0, ge=-100.0, le=200.0)

    @model_validator(mode="after")
    def _ordered(self) -> ChamberConfig:
        if self.min_c >= self.max_c:
            raise ValueError(f"min_c ({self.min_c}) must be below max_c ({self.max_c})")
        return self


class SimChamberConfig(_Strict):
    """The simulated chamber (``[sim.chamber]``; ``drivers/sim/thermal.py``): degC and sim s."""

    ambient_c: float = Field(default=23.0, ge=-40.0, le=60.0)
    air_tau_s: float = Field(default=120.0, gt=0.0, le=100_000.0)
    unit_tau_s: float = Field(default=600.0, gt=0.0, le=100_000.0)
    self_heating_c: float = Field(default=3.0, ge=0.0, le=50.0)


class SimConfig(_Strict):
    """Settings of the simulated bench (used when a driver or format is ``sim``, and by
    ``turncal sim``). ``noise``: "white" (white noise and a bias random walk) or
    "mems" (also bias instability and output quantisation, drivers/sim/noise.py).
    ``thermal``: how each unit's parameters depend on its temperature,
    "linear-bias" (its biases by about 1e-5 m/s^2 and 1e-6 rad/s per degC, K not
    at all) or "polynomial" (every b and K a random third-order polynomial about
    25 degC, ``drivers/sim/thermal_truth.py``), with ``thermal_hysteresis_c``
    (degC) between rising and falling temperatures. ``chamber``: a simulated
    chamber around the table, served by ``turncal sim``."""

    speed: float = Field(default=100.0, gt=0.0, le=10000.0)
    seed: int = 1
    noise: Literal["white", "mems"] = "white"
    thermal: Literal["linear-bias", "polynomial"] = "linear-bias"
    thermal_hysteresis_c: float = Field(default=0.0, ge=0.0, le=20.0)
    chamber: SimChamberConfig | None = None

    @model_validator(mode="after")
    def _hysteresis_needs_polynomial(self) -> SimConfig:
        if self.thermal_hysteresis_c > 0.0 and self.thermal != "polynomial":
            raise ValueError(
                f'thermal_hysteresis_c ({self.thermal_hysteresis_c:g}) needs thermal = "polynomial"'
            )
        return self


class ServiceConfig(_Strict):
    """Limits of ``turncal serve`` that keep bad input cheap to refuse.

    ``max_body_bytes`` caps a request body (413 beyond it, counted while it
    streams in); ``body_timeout_s`` is the longest wait for the next part of a
    body (408); ``max_event_streams`` the open event streams one key may hold
    (429 beyond); ``max_header_bytes`` caps the request line and headers
    together (the server answers 400 beyond it).
    """

    max_body_bytes: int = Field(default=1_000_000, ge=1024, le=1_000_000_000)
    body_timeout_s: float = Field(default=10.0, gt=0.0, le=600.0)
    max_event_streams: int = Field(default=16, ge=1, le=10_000)
    max_header_bytes: int = Field(default=16_384, ge=1024, le=1_048_576)


WebhookEvent = Literal["run", "calibration"]
WEBHOOK_EVENTS: tuple[WebhookEvent, ...] = ("run", "calibration")


class WebhookConfig(_Strict):
    """A receiver of the station's results, pushed (``service/station/webhooks.py``).

    ``events``: "run" (a run ended: completed, failed or aborted) and/or
    "calibration" (a version and its verdict). The signing secret is read from
    the environment variable ``secret_env`` at start-up, never from this file.
    ``timeout_s`` bounds one delivery; failed ones are retried after 1, 2, 4, ...
    seconds, at most ``max_backoff_s`` apart.
    """

    name: str = Field(pattern=r"^[0-9A-Za-z_.-]{1,64}$")
    url: str = Field(pattern=r"^https?://[^\s/?#]+[^\s]*$", max_length=2000)
    secret_env: str = Field(pattern=r"^[A-Z_][A-Z0-9_]{0,127}$")
    events: list[WebhookEvent] = Field(default_factory=lambda: list(WEBHOOK_EVENTS), min_length=1)
    timeout_s: float = Field(default=10.0, gt=0.0, le=300.0)
    max_backoff_s: float = Field(default=300.0, ge=1.0, le=86_400.0)


class StationConfig(_Strict):
    name: str = "station-1"
    site: Site
    turntable: TurntableConfig = TurntableConfig()
    slot: list[SlotConfig] = Field(default_factory=list)
    store: StoreConfig = StoreConfig()
    solver: SolverConfig = SolverConfig()
    folders: FoldersConfig = FoldersConfig()
    sim: SimConfig = SimConfig()
    service: ServiceConfig = ServiceConfig()
    webhook: list[WebhookConfig] = Field(default_factory=list)
    chamber: ChamberConfig | None = None

    @model_validator(mode="after")
    def _unique_slots(self) -> StationConfig:
        ids = [slot.id for slot in self.slot]
        duplicates = sorted({i for i in ids if ids.count(i) > 1})
        if duplicates:
            raise ValueError(f"slot ids must be unique, repeated: {duplicates}")
        names = [hook.name for hook in self.webhook]
        repeated = sorted({n for n in names if names.count(n) > 1})
        if repeated:
            raise ValueError(f"webhook names must be unique, repeated: {repeated}")
        return self

    def with_solver_mode(self, mode: SolverMode | None) -> StationConfig:
        """This station with its solver mode replaced by ``mode`` (None: as it is)."""
        if mode is None:
            return self
        return self.model_copy(update={"solver": self.solver.model_copy(update={"mode": mode})})

    def slot_by_id(self, slot_id: int) -> SlotConfig:
        for slot in self.slot:
            if slot.id == slot_id:
                return slot
        known = [slot.id for slot in self.slot]
        raise StationConfigError(f"slot {slot_id} is not configured (station has {known})")


def _first_error(error: ValidationError) -> str:
    first = error.errors()[0]
    where = ".".join(str(part) for part in first["loc"]) or "(top level)"
    value = first.get("input")
    shown = "" if isinstance(value, dict) else f" (got {value!r})"
    return f"{where}: {first['msg']}{shown}"


def parse_station(data: dict[str, object], source: str = "station config") -> StationConfig:
    """Validate a station mapping; errors name the field and value."""
    try:
        return StationConfig.model_validate(data)
    except ValidationError as error:
        raise StationConfigError(f"{source}: {_first_error(error)}") from None


def load_station(path: str | Path) -> StationConfig:
    """Read and validate a station TOML file."""
    path = Path(path)
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise StationConfigError(f"station file {path} does not exist") from None
    except tomllib.TOMLDecodeError as error:
        raise StationConfigError(f"{path}: not valid TOML: {error}") from None
    folders = data.get("folders")
    if isinstance(folders, dict):
        for key in ("profiles", "parts"):
            named = folders.get(key)
            if isinstance(named, list):
                folders[key] = [
                    str(path.resolve().parent / entry) if isinstance(entry, str) else entry
                    for entry in named
                ]
    return parse_station(data, str(path))


def default_sim_station(slots: int = 2) -> StationConfig:
    """The simulated bench used by ``turncal demo``: Belgrade, two slots."""
    return parse_station(
        {
            "name": "sim-bench",
            "site": {"latitude_deg": 44.82, "height_m": 117.0},
            "turntable": {"driver": "sim"},
            "slot": [{"id": i, "format": "sim", "rate_hz": 100.0} for i in range(1, slots + 1)],
        }
    )


def g_local(site: Site) -> float:
    """The station's gravity (m/s^2): the measured value, else WGS-84 normal gravity."""
    return site.g_local or kinematics.normal_gravity(site.latitude_deg, site.height_m)


def slot_kinematics(station: StationConfig, slot_id: int) -> SlotKinematics:
    """References of one slot from the station's site, geometry, mounting and lever arm."""
    site = station.site
    table = station.turntable
    slot = station.slot_by_id(slot_id)
    signs = (table.signs[0], table.signs[1], table.signs[2])
    zeros = (table.zero_offset_deg[0], table.zero_offset_deg[1], table.zero_offset_deg[2])
    return SlotKinematics(
        geometry=kinematics.Geometry(table.geometry, signs, zeros),
        g_local=g_local(site),
        earth_rate_n=kinematics.earth_rate_local(site.latitude_deg),
        mounting=kinematics.mounting_matrix(slot.mounting_deg),
        lever_arm_m=np.asarray(slot.lever_arm_m, dtype=float),
    )
