"""Request bodies and response models of the REST API (``/api/v1``).

Bodies reject unknown fields. Angles are degrees, rates deg/s; calibration
parameters carry SI values and the same values in report units (mg, deg/h, ppm, mrad).
"""

from __future__ import annotations

from typing import Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Field, field_validator

from turncal.service.calibration.records import SolverMode
from turncal.service.store.keys import Role

SERIAL_PATTERN = r"^[0-9A-Za-z_-]{1,32}$"
ROW_ID_MAX = 2**63 - 1  # ids and versions are 64-bit database integers

# Three values per axis (x, y, z or outer, middle, inner); lists, not tuples, so that the
# OpenAPI document says "array of 3" without prefixItems, which not every tool reads.
Triple = Annotated[list[float], Field(min_length=3, max_length=3)]
Modes = Annotated[list[str], Field(min_length=3, max_length=3)]


class Body(BaseModel):
    """A request body: unknown fields are an error."""

    model_config = ConfigDict(extra="forbid")


# -- request bodies ------------------------------------------------------------


class SlotSelection(Body):
    slot: int = Field(ge=1, le=ROW_ID_MAX, description="Fixture slot id of the station.")
    serial: str = Field(pattern=SERIAL_PATTERN, description="Serial the unit must report.")


class StartRun(Body):
    """Calibrate the units in these slots with these profiles."""

    slots: list[SlotSelection] = Field(min_length=1)
    lot: str = Field(min_length=1, max_length=64)
    part: str = Field(min_length=1, max_length=64, description="Part number (limits file).")
    profiles: list[Annotated[str, Field(min_length=1, max_length=256)]] = Field(
        min_length=1, max_length=8, description="Profile names, run in order."
    )
    mode: SolverMode | None = Field(
        default=None,
        description="Solver mode: windows (window means, the paper's method) or samples "
        "(every sample of the rate windows as well); default the station file's.",
    )
    verify: bool = Field(
        default=False,
        description="Verify the calibrations written into the units (K = I and b = 0 against "
        "their active, approved versions; no version is stored) instead of calibrating them; "
        "with the 'verify' profile.",
    )


class CompensationWrite(Body):
    """Write an approved version into the unit in ``slot``."""

    slot: int = Field(ge=1, le=ROW_ID_MAX, description="Fixture slot the unit is in.")
    version: int | None = Field(
        default=None, ge=1, le=ROW_ID_MAX, description="Approved version (default: active)."
    )


class Approval(Body):
    reason: str | None = Field(default=None, max_length=500)


class Revocation(Body):
    reason: str = Field(min_length=1, max_length=500)


class Jog(Body):
    """Move one axis by ``delta_deg`` (degrees, non-zero, at most 90 either way)."""

    axis: Literal["outer", "middle", "inner"]
    delta_deg: float = Field(ge=-90.0, le=90.0, allow_inf_nan=False)

    @field_validator("delta_deg")
    @classmethod
    def _moves(cls, value: float) -> float:
        if value == 0.0:
            raise ValueError("delta_deg must not be 0")
        return value


class NewKey(Body):
    name: str = Field(min_length=1, max_length=64, description="Who or what holds the key.")
    role: Role


# -- responses -----------------------------------------------------------------


class LimitFailure(BaseModel):
    """A pass/fail check the calibration failed; value and limits in ``unit`` (report units)."""

    check: str
    value: float
    low: float | None
    high: float | None
    unit: str
    message: str


class WindowView(BaseModel):
    """One committed window of one slot (``service.records.WindowRecord``).

    Vectors are in the IMU's axes: specific force m/s^2, angular rate rad/s;
    table angles deg, rates deg/s; times s; temperature degrees Celsius. Every field
    of the record but its ``rate_moments`` and ``force_moments`` (the samples mode's
    solver input).
    """

    id: int | None
    run_id: int
    slot: int
    sequence: int
    profile: str
    step_index: int
    kind: Literal["static", "rate"]
    sample_count: int
    duration_s: float
    measured_specific_force: Triple
    measured_angular_rate: Triple
    specific_force_std: Triple
    angular_rate_std: Triple
    specific_force_standard_error: Triple
    angular_rate_standard_error: Triple
    reference_specific_force: Triple
    reference_angular_rate: Triple
    reference_rate_sigma: Triple
    start_position_deg: Triple
    mean_rate_deg_s: Triple
    temperature_c: float
    sample_time_s: float | None
    time_offset_s: float
    time_offset_sigma_s: float
    rejected_frames: int
    lost_samples: int


class UnitView(BaseModel):
    serial: str
    part: str
    lot: str
    created_at: str
    active_version: int | None


class ThermalPointView(BaseModel):
    version: int
    run_id: int
    temperature_c: float = Field(
        description="Mean of the calibration's windows' unit temperatures."
    )
    temperature_spread_c: float


class ThermalParameterView(BaseModel):
    order: int = Field(description="Highest polynomial order in the Akaike average, 0..3.")
    reference_c: float
    valid_c: list[float] = Field(description="Lowest and highest temperature fitted (degC).")
    coefficients: list[float] = Field(
        description="Coefficient k multiplies (T - reference_c)^k; SI unit of the parameter "
        "per degC^k."
    )
    covariance: list[list[float]]
    chi2: float
    dof: int
    aic: list[float] = Field(description="AIC of each order tried (index = order).")
    weights: list[float] = Field(description="Akaike weight of each order (index = order).")


class ThermalModelView(BaseModel):
    serial: str
    criterion: str
    points: list[ThermalPointView]
    parameters: dict[str, ThermalParameterView]


class ParameterView(BaseModel):
    estimate: float
    sigma: float
    unit: str = Field(description="SI unit of estimate and sigma.")
    report_estimate: float = Field(description="K diagonal: relative to 1.")
    report_sigma: float
    report_unit: str


class Estimate(BaseModel):
    estimate: float
    sigma: float


class Review(BaseModel):
    action: Literal["approve", "revoke"]
    actor: str
    reason: str | None
    at: str


class CalibrationView(BaseModel):
    serial: str
    version: int
    run_id: int
    created_at: str
    solver_version: str
    solver_mode: SolverMode = Field(
        description="windows: window means (the paper's method); samples: every sample too."
    )
    profile_hash: str
    active: bool
    approval: Literal["pending", "approved", "revoked"]
    reviews: list[Review]
    part: str
    limits_version: int | None
    passed: bool | None
    failures: list[LimitFailure]
    params: dict[str, ParameterView]
    bias_drift: dict[str, Estimate] = Field(description="m/s^2/s or rad/s/s.")
    lever_arm_error: dict[str, Estimate] = Field(
        default_factory=dict,
        description="m, body frame: the estimated lever arm minus the station file's "
        "(samples mode with accelerometer rate windows; else empty).",
    )
    residual_rms: dict[str, float] = Field(description="accel m/s^2, gyro rad/s.")
    condition: dict[str, float]
    window_ids: list[int]


class ResidualEntry(BaseModel):
    """One window's error per axis before and after the calibration, in report units."""

    window_id: int | None
    sequence: int
    profile: str
    step: int
    kind: Literal["static", "rate"]
    start_position_deg: Triple
    mean_rate_deg_s: Triple
    before: Triple = Field(description="measured - reference.")
    after: Triple = Field(description="K^-1 (measured - b) - reference; bias drift not applied.")
    sigma: Triple = Field(description="1-sigma the solver weighed the window with.")


class ResidualSummary(BaseModel):
    """Per-axis RMS over a triad's windows (null when the triad used none)."""

    rms_before: Triple | None
    rms_after: Triple | None


class ResidualUnits(BaseModel):
    accel: str = Field(description="mg.")
    gyro: str = Field(description="deg/h.")


class ResidualSummaries(BaseModel):
    accel: ResidualSummary
    gyro: ResidualSummary


class CalibrationResiduals(BaseModel):
    """Errors per window before/after a calibration: accel static windows, gyro all windows."""

    serial: str
    version: int
    run_id: int
    units: ResidualUnits
    accel: list[ResidualEntry]
    gyro: list[ResidualEntry]
    summary: ResidualSummaries


class LotSummary(BaseModel):
    """Counts over a lot's units; passed/failed by each unit's active version, else its newest
    (not counted when that newest was revoked)."""

    lot: str
    part: str = Field(description="The lot's part number (several: sorted, comma-separated).")
    units: int
    calibrated: int = Field(description="Units with an active calibration.")
    passed: int
    failed: int
    pending_approval: int = Field(description="Active calibrations not yet approved.")


class LotUnit(BaseModel):
    serial: str
    part: str
    active_version: int | None
    latest_version: int | None
    passed: bool | None = Field(
        description="Verdict of the active version, else of the newest (null: none, or revoked)."
    )
    approval: Literal["pending", "approved", "revoked"] | None = Field(
        description="Review state of the active version (null: none is active)."
    )


class UnitSummary(LotUnit):
    """A unit with its calibration state, as ``GET /units`` lists it."""

    lot: str


class TableState(BaseModel):
    """The turntable as last seen: by the running run, or by the monitor between runs."""

    connected: bool
    source: Literal["run", "monitor"]
    at: str | None
    position_deg: Triple | None
    rate_deg_s: Triple | None
    interlock_closed: bool | None
    interlock_fault: bool | None
    mode: Modes | None
    error: str | None


class Health(BaseModel):
    status: Literal["ok", "degraded"]
    version: str
    station: str
    table: dict[str, Any]
    imus: dict[str, Any]
    chamber: dict[str, Any] | None = Field(
        default=None, description="The chamber's link (None: the station has no chamber)."
    )
    run_id: int | None


class KeyView(BaseModel):
    id: int
    name: str
    role: Role
    prefix: str
    created_at: str
    revoked_at: str | None


class IssuedKey(KeyView):
    key: str = Field(description="The whole key; shown this once and never stored.")


class WebhookStatus(BaseModel):
    """Where one webhook of the station file stands (since the service started)."""

    name: str
    url: str
    events: list[str]
    delivered_event_id: int = Field(description="Journal event delivered (or skipped) last.")
    failures: int = Field(description="Tries that failed since the service started.")
    last_error: str | None = Field(description="Why the last try failed; None once delivered.")


class AuditEntry(BaseModel):
    id: int
    at: str
    actor: str
    key_id: int | None
    role: str | None
    method: str
    path: str
    status: int
    detail: dict[str, Any] | None


class Problem(BaseModel):
    """An RFC 9457 problem; extension members (``run_id``, ``errors``, ...) may follow."""

    model_config = ConfigDict(extra="allow")

    type: str
    title: str
    status: int
    detail: str
    instance: str
