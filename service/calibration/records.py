"""Plain records passed between the sequencer, the store and the solver.

Vectors are in the IMU's own axes (body frame) and SI units: specific force
m/s^2, angular rate rad/s. Angles are degrees, rates deg/s (table level).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Final, Literal

from turncal.service.calibration.moments import RateMoments

SolverMode = Literal["windows", "samples"]
"""How the solver uses a unit's windows: their means (the paper's method) or also every
sample of its rate windows (``samples_solver.py``)."""
SOLVER_MODES: Final[tuple[SolverMode, ...]] = ("windows", "samples")

WindowKind = Literal["static", "rate"]

Vector3 = tuple[float, float, float]


@dataclass(frozen=True)
class WindowRecord:
    """One averaged window of one fixture slot, as committed to the store.

    ``reference_*`` are the kinematic references averaged over exactly the
    samples behind ``measured_*``. ``*_standard_error`` is the 1-sigma of the
    measured mean from the window's own noise; ``reference_rate_sigma`` is the
    1-sigma of the gyro reference from the residual time-alignment uncertainty.
    ``sample_time_s`` is the window's mean sample time on the slot's IMU clock
    (None for windows stored before it was recorded). ``rate_moments`` are a
    rate window's centred per-sample moments for the samples mode (None for
    static windows and windows stored before they were recorded); ``force_moments``
    the same of its specific force, with the lever-arm term (``moments.py``).
    """

    run_id: int
    slot: int
    sequence: int
    profile: str
    step_index: int
    kind: WindowKind
    sample_count: int
    duration_s: float
    measured_specific_force: Vector3
    measured_angular_rate: Vector3
    specific_force_std: Vector3
    angular_rate_std: Vector3
    specific_force_standard_error: Vector3
    angular_rate_standard_error: Vector3
    reference_specific_force: Vector3
    reference_angular_rate: Vector3
    reference_rate_sigma: Vector3
    start_position_deg: Vector3
    mean_rate_deg_s: Vector3
    temperature_c: float
    sample_time_s: float | None = None
    time_offset_s: float = 0.0
    time_offset_sigma_s: float = 0.0
    rejected_frames: int = 0
    lost_samples: int = 0
    rate_moments: RateMoments | None = field(default=None, compare=False)
    force_moments: RateMoments | None = field(default=None, compare=False)
    id: int | None = None


@dataclass(frozen=True)
class ParameterEstimate:
    """One calibration parameter with its 1-sigma (SI units)."""

    estimate: float
    sigma: float


@dataclass(frozen=True)
class CalibrationRecord:
    """An immutable calibration version of one unit serial.

    ``bias_drift`` holds the estimated linear bias drift per axis
    (``{triad}.drift.{axis}``, m/s^2/s or rad/s/s) when the solver modelled it;
    the biases in ``params`` then refer to the mean time of the triad's windows.
    ``passed`` and ``failures`` are the verdict against the limits of ``part``
    (version ``limits_version``), fixed when the version is created; None when
    the part has no limits on file. ``solver_mode`` is how the solver used the windows:
    "windows" (their means, the paper's method) or "samples" (``samples_solver.py``).
    ``lever_arm_error`` (``accel.lever_arm_error.{axis}``, m, body frame) is the estimated lever
    arm minus the slot's configured one, when the samples mode used the
    accelerometer's rate windows.
    """

    serial: str
    version: int
    run_id: int
    solver_version: str
    profile_hash: str
    params: dict[str, ParameterEstimate]
    residual_rms: dict[str, float]
    condition: dict[str, float]
    window_ids: list[int] = field(default_factory=list)
    bias_drift: dict[str, ParameterEstimate] = field(default_factory=dict)
    created_at: str = ""
    id: int | None = None
    part: str = ""
    limits_version: int | None = None
    passed: bool | None = None
    failures: list[dict[str, Any]] = field(default_factory=list)
    solver_mode: SolverMode = "windows"
    lever_arm_error: dict[str, ParameterEstimate] = field(default_factory=dict)
