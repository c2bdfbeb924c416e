"""What a rate window's samples say beyond its mean: centred moments for the samples mode.

Every gyro sample ``i`` of a rate window obeys (IMU axes, rad/s)

    y_i = K r_i + b + u + N_i nu + e_i

with ``r_i`` the kinematic reference at the sample's aligned time, ``u`` the
window's share of the slowly wandering bias (common to its samples), and ``nu``
the window's nuisance parameters: the time base's correction (offset s, clock
scale, phase of each table axis in degrees; its columns are ``d r_i / d theta``,
K taken as identity there) and a linear bias trend per output axis (rad/s per s
of ``t_i - t_mean``: a wander slower than the window). Centred on the window's
means, ``b`` and ``u`` drop out:

    y~_i = K r~_i + N~_i nu + e~_i

The moments of that centred part are everything the samples add to the
window's mean, which the windows mode already has.

The accelerometer's samples of a rate window obey the same model with the
specific force as reference, plus the lever-arm term ``K L_i d`` for an error
``d`` (m, body frame) of the slot's configured lever arm, where ``L_i`` (3, 3)
is the specific force per metre of lever arm (``w x (w x d) + dw/dt x d``, in
IMU axes). Its moments then carry the extended reference ``[r_i, L_i]`` (12
values: the force, then ``L_i`` row-major) so that the solver can form
``K L_i`` at any K; ``lever_mean`` is the window's mean ``L``. They are kept per output
axis and unweighted; ``white_variance`` is the centred residual's variance per
axis and ``long_run_factor`` (>= 1) how much more the residual's one-second
block sums vary than white noise would make them (filtered outputs,
quantisation, a wander faster than the trend): the samples mode weighs each
axis by ``1 / (white_variance * long_run_factor)``. Pure numpy.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]

TIME_BASE_PARAMETERS = (
    "offset_s",
    "scale",
    "phase_outer_deg",
    "phase_middle_deg",
    "phase_inner_deg",
)
NUISANCE_COUNT = len(TIME_BASE_PARAMETERS) + 3
"""Time base (5) and a bias trend per output axis (3)."""
BLOCK_S = 1.0
"""Length of the residual blocks whose sums tell the long-run variance (s)."""


@dataclass(frozen=True)
class RateMoments:
    """Centred per-sample moments of one rate window (see the module docstring).

    Shapes, with q = ``NUISANCE_COUNT``, ``a`` the output axis and m the reference's
    values (3, or 12 with a lever arm): ``rr`` (m, m) = sum r~ r~^T; ``ry`` (a, m) =
    sum y~_a r~; ``rn`` (a, m, q) = sum r~ N~_a;
    ``nn`` (a, q, q) = sum N~_a^T N~_a; ``ny`` (a, q) = sum N~_a y~_a; ``yy``
    (a,) = sum y~_a^2. ``state`` (q,) is the nuisance's value at which the
    references were evaluated; ``prior_sigma`` (q,) its prior 1-sigma about
    zero (0: held at its value, inf: no prior); ``mean_sensitivity`` (a, q) the
    window-mean reference's derivative with respect to it. ``time_base_sigma``
    (5,) is the 1-sigma of the window's own time-base fit, ``rotation_rad_s`` the
    fastest rate at which the reference turns in IMU axes (the middle and inner
    axes' rates) and ``duration_s`` the window's length: what
    ``phase_uncertainty_rad`` makes of them. With a lever arm (the
    accelerometer's), the reference has 12 values (the module docstring) and
    ``lever_mean`` (3, 3) is the window's mean ``L``; otherwise 3 and None.
    """

    count: int
    rr: FloatArray
    ry: FloatArray
    rn: FloatArray
    nn: FloatArray
    ny: FloatArray
    yy: FloatArray
    state: FloatArray
    prior_sigma: FloatArray
    mean_sensitivity: FloatArray
    white_variance: FloatArray
    long_run_factor: FloatArray
    time_base_sigma: FloatArray
    rotation_rad_s: float
    duration_s: float
    lever_mean: FloatArray | None = None

    @property
    def has_lever(self) -> bool:
        """Whether the reference carries the lever-arm term (12 values, not 3)."""
        return self.lever_mean is not None

    def phase_shift_rad(self, time_base: FloatArray) -> float:
        """Angle (rad) by which a time-base change (offset s, scale, phases deg) turns the
        reference in IMU axes, at most over the window."""
        offset, scale = abs(float(time_base[0])), abs(float(time_base[1]))
        phase = float(np.max(np.abs(time_base[3:5]))) * np.pi / 180.0
        return (offset + scale * self.duration_s / 2.0) * self.rotation_rad_s + phase

    def phase_uncertainty_rad(self) -> float:
        """Three sigmas of the window's own time base, as a turn of its reference (rad): the
        linear model of the time base holds while this is small."""
        return 3.0 * self.phase_shift_rad(self.time_base_sigma)

    def weights(self) -> FloatArray:
        """Per output axis, the weight of one centred sample (1 / the output's unit squared)."""
        result: FloatArray = 1.0 / (self.white_variance * self.long_run_factor)
        return result

    def to_json(self) -> dict[str, Any]:
        """Plain lists (infinite prior sigmas as None), for the store's JSON column."""
        values: dict[str, Any] = {
            "count": self.count,
            "rotation_rad_s": self.rotation_rad_s,
            "duration_s": self.duration_s,
        }
        for name in _ARRAYS:
            values[name] = getattr(self, name).tolist()
        values["prior_sigma"] = [None if np.isinf(s) else float(s) for s in self.prior_sigma]
        if self.lever_mean is not None:
            values["lever_mean"] = self.lever_mean.tolist()
        return values

    @classmethod
    def from_json(cls, values: dict[str, Any]) -> RateMoments:
        arrays = {name: np.asarray(values[name], dtype=float) for name in _ARRAYS}
        prior = np.array([np.inf if s is None else s for s in values["prior_sigma"]], float)
        lever = values.get("lever_mean")
        return cls(
            count=int(values["count"]),
            prior_sigma=prior,
            rotation_rad_s=float(values["rotation_rad_s"]),
            duration_s=float(values["duration_s"]),
            lever_mean=None if lever is None else np.asarray(lever, dtype=float),
            **arrays,
        )


_ARRAYS = (
    "rr",
    "ry",
    "rn",
    "nn",
    "ny",
    "yy",
    "state",
    "mean_sensitivity",
    "white_variance",
    "long_run_factor",
    "time_base_sigma",
)


def _long_run_factor(residual: FloatArray, sample_time_s: FloatArray) -> FloatArray:
    """Per axis: variance of the residual's block sums over that of white noise, at least 1."""
    n = len(residual)
    period = float(np.median(np.diff(sample_time_s))) if n > 1 else BLOCK_S
    length = max(1, round(BLOCK_S / max(period, 1e-9)))
    blocks = n // length
    if blocks < 4 or length == 1:
        return np.ones(3)
    sums = residual[: blocks * length].reshape(blocks, length, 3).sum(axis=1)
    variance = np.sum(residual**2, axis=0) / n
    factor: FloatArray = np.mean(sums**2, axis=0) / (length * np.maximum(variance, 1e-300))
    return np.maximum(factor, 1.0)


def _nuisance_columns(time_base_columns: FloatArray, sample_time_s: FloatArray) -> FloatArray:
    """(n, 3, q): the time base's columns, then a centred time per output axis (the trend)."""
    n = len(sample_time_s)
    nuisance = np.zeros((n, 3, NUISANCE_COUNT))
    nuisance[:, :, :5] = time_base_columns
    for axis in range(3):
        nuisance[:, axis, 5 + axis] = sample_time_s - sample_time_s.mean()
    return nuisance


@dataclass(frozen=True)
class _Centred:
    """A window's reference, measured rates and nuisance columns minus their means."""

    reference: FloatArray
    measured: FloatArray
    nuisance: FloatArray
    nuisance_mean: FloatArray

    @classmethod
    def of(cls, reference: FloatArray, measured: FloatArray, nuisance: FloatArray) -> _Centred:
        mean = nuisance.mean(axis=0)
        return cls(
            reference - reference.mean(axis=0),
            measured - measured.mean(axis=0),
            nuisance - mean,
            mean,
        )


def _moments(
    centred: _Centred,
    state: FloatArray,
    prior: FloatArray,
    white_variance: FloatArray,
    long_run_factor: FloatArray,
    time_base_sigma: FloatArray,
    rotation_rad_s: float,
    sample_time_s: FloatArray,
    lever_mean: FloatArray | None,
) -> RateMoments:
    r, y, n = centred.reference, centred.measured, centred.nuisance
    return RateMoments(
        count=len(r),
        rr=r.T @ r,
        ry=y.T @ r,
        rn=np.einsum("ij,iak->ajk", r, n),
        nn=np.einsum("iak,ial->akl", n, n),
        ny=np.einsum("iak,ia->ak", n, y),
        yy=np.sum(y**2, axis=0),
        state=np.concatenate([state, np.zeros(3)]),
        prior_sigma=np.concatenate([prior, np.full(3, np.inf)]),
        mean_sensitivity=centred.nuisance_mean,
        white_variance=white_variance,
        long_run_factor=long_run_factor,
        time_base_sigma=time_base_sigma,
        rotation_rad_s=rotation_rad_s,
        duration_s=float(np.ptp(sample_time_s)),
        lever_mean=lever_mean,
    )


def rate_moments(
    reference: FloatArray,
    measured: FloatArray,
    time_base_columns: FloatArray,
    sample_time_s: FloatArray,
    time_base_state: FloatArray,
    time_base_prior_sigma: FloatArray,
    time_base_sigma: FloatArray,
    rotation_rad_s: float,
    lever: FloatArray | None = None,
) -> RateMoments:
    """The centred moments of one rate window, with its noise measured from its residual.

    ``reference`` and ``measured`` are (n, 3) in IMU axes (rates rad/s, or
    specific forces m/s^2 with ``lever`` (n, 3, 3), their derivative per metre
    of lever arm);
    ``time_base_columns`` (n, 3, 5) the reference's derivative with respect to
    the time base (offset s, scale, three phases deg) at ``time_base_state``
    (5,), whose prior 1-sigmas are ``time_base_prior_sigma`` (5,) and whose
    fitted 1-sigmas are ``time_base_sigma`` (5,).
    """
    n = len(reference)
    extended = _extended(reference, lever)
    centred = _Centred.of(extended, measured, _nuisance_columns(time_base_columns, sample_time_s))
    free = np.concatenate([time_base_prior_sigma, np.full(3, np.inf)]) > 0.0
    residual = np.empty_like(centred.measured)
    white = np.empty(3)
    for axis in range(3):
        basis = np.column_stack([centred.reference, centred.nuisance[:, axis, free]])
        observed = centred.measured[:, axis]
        coefficients, _, rank, _ = np.linalg.lstsq(basis, observed, rcond=None)
        residual[:, axis] = observed - basis @ coefficients
        white[axis] = np.sum(residual[:, axis] ** 2) / max(n - 1 - int(rank), 1)
    return _moments(
        centred,
        time_base_state,
        time_base_prior_sigma,
        np.maximum(white, 1e-300),
        _long_run_factor(residual, sample_time_s),
        time_base_sigma,
        rotation_rad_s,
        sample_time_s,
        None if lever is None else lever.mean(axis=0),
    )


def _extended(reference: FloatArray, lever: FloatArray | None) -> FloatArray:
    """The reference with the lever-arm derivative appended row-major: (n, 3) or (n, 12)."""
    if lever is None:
        return reference
    return np.column_stack([reference, lever.reshape(len(reference), 9)])


def planned_moments(
    reference: FloatArray,
    time_base_columns: FloatArray,
    sample_time_s: FloatArray,
    time_base_prior_sigma: FloatArray,
    white_variance: float,
    rotation_rad_s: float,
    lever: FloatArray | None = None,
    time_base_sigma: FloatArray | None = None,
) -> RateMoments:
    """The moments a planned window would have (for predicted sigmas): the measured values
    taken as the reference, white noise of ``white_variance`` per sample (SI units
    squared); ``lever`` as in ``rate_moments``, ``time_base_sigma`` (5,) the window's
    own time-base fit's 1-sigma (None: zero)."""
    nuisance = _nuisance_columns(time_base_columns, sample_time_s)
    return _moments(
        _Centred.of(_extended(reference, lever), reference, nuisance),
        np.zeros(5),
        time_base_prior_sigma,
        np.full(3, white_variance),
        np.ones(3),
        np.zeros(5) if time_base_sigma is None else time_base_sigma,
        rotation_rad_s,
        sample_time_s,
        None if lever is None else lever.mean(axis=0),
    )
