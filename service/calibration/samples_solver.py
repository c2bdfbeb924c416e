"""The samples mode: one triad from every sample of its rate windows, and its window means.

One joint linear problem (Gauss-Newton's step from the windows' own time bases,
which is where the references were evaluated):

* the window means, as in the windows mode: ``y_w = K r_w + b (+ drift t_w) +
  J_w nu_w + u_w + e_w``, each output axis with covariance ``diag(white / n) +
  stated + extra`` (``gls.py``; ``extra`` is what REML finds on the windows
  mode's own fit of the same means), where ``J_w nu_w`` is the mean's share of
  the window's nuisance;
* the centred samples of each rate window (``moments.py``), white with the
  variance each window measured (times its long-run factor), which carry K and
  the nuisance but not b;
* each window's time base ``theta + nu`` with its prior, about zero.

The nuisance (time offset, clock scale, table axes' phases and a bias trend per
window) is estimated with K and b, so the time-alignment uncertainty is in the
sigmas. The accelerometer's rate windows add the slot's lever-arm error ``d``
(3, m, body frame) through ``K L d``, bilinear in K and d: Gauss-Newton about
the last solve's K and d (``lever_arm.py``) until neither moves by more than
``LEVER_SETTLED`` of its sigma. A weak prior (``LEVER_ARM_PRIOR_M``) holds the
components no rotation of the plan can see (``w x (w x d)`` is blind to ``d``
along ``w``).

A window whose samples do not fit the joint solution keeps only its mean
(``REJECT_SIGMAS``); an accelerometer rate window is then left out, since its
mean's reference needs the lever arm. Dense normal equations (a few hundred unknowns: 15, 3 for
the lever arm, and 8 per rate window), Cholesky-solved; the parameter covariance
is their inverse, scaled by ``max(1, chi^2 / dof)``. Pure numpy and scipy.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.linalg import LinAlgError, cho_factor, cho_solve

from turncal.service.calibration.gls import whiten
from turncal.service.calibration.lever_arm import LeverPoint
from turncal.service.calibration.moments import RateMoments
from turncal.service.calibration.noise_model import BiasInstability, instability_covariance
from turncal.service.calibration.solver import SolverError, TriadSolution, solve_triad

FloatArray = NDArray[np.float64]

MAX_PHASE_RAD = 2e-3
"""Largest turn of a window's reference (rad) that its time base may be uncertain by, or
be moved by in the joint solve, for its samples to be used: the time base enters
linearly, and the neglected second-order term is about half this squared (2 ppm)."""
LEVER_ARM_PRIOR_M = 1.0
"""Prior 1-sigma of a slot's lever-arm error (m): no fixture is a metre off, and the
prior decides only what the data cannot see."""
LEVER_PASSES = 8
"""Most Gauss-Newton solves of the lever-arm term (it settles in two or three)."""
LEVER_SETTLED = 1e-3
"""Largest change of K and d between two solves, in their sigmas, once settled."""
REJECT_SIGMAS = 6.0
"""A rate window's centred samples whose chi^2 exceeds its degrees of freedom by this many
of its standard deviations do not follow the joint solution (a time base caught in the
wrong basin, a table that did not turn as read): they are set aside, the window's mean
is kept, and the solve is repeated."""


@dataclass(frozen=True)
class _Layout:
    """Where each unknown sits: b (3), drift (3, optional), K row-major (9), the lever-arm
    error (3, when any window has one), then the free nuisance of each window with
    moments. ``point`` is where the lever-arm term is linearised and ``time_origin_s``
    the time a drifting bias refers to."""

    drift: bool
    lever: bool
    nuisance: list[NDArray[np.int64]]
    point: LeverPoint
    time_origin_s: float

    @property
    def k_offset(self) -> int:
        return 6 if self.drift else 3

    def k_row(self, axis: int) -> slice:
        return slice(self.k_offset + 3 * axis, self.k_offset + 3 * axis + 3)

    @property
    def lever_index(self) -> NDArray[np.int64]:
        start = self.k_offset + 9
        return np.arange(start, start + 3) if self.lever else np.arange(0)

    @property
    def size(self) -> int:
        return self.k_offset + 9 + len(self.lever_index) + sum(len(i) for i in self.nuisance)

    def columns(
        self, axis: int, moment: RateMoments
    ) -> tuple[NDArray[np.int64], FloatArray, FloatArray]:
        """The unknowns that output axis ``axis`` of ``moment``'s samples carry (its K row,
        and the lever-arm error), the map from the moment's reference to their design and
        the vector whose product with the reference is added to the measured value
        (``LeverPoint.sample_map``)."""
        row = self.k_row(axis)
        k = np.arange(row.start, row.stop)
        if not moment.has_lever:
            return k, np.eye(3), np.zeros(3)
        mapping, shift = self.point.sample_map(axis)
        return np.concatenate([k, self.lever_index]), mapping, shift


def _layout(
    moments: Sequence[RateMoments | None], point: LeverPoint, time_origin_s: float | None
) -> _Layout:
    drift = time_origin_s is not None
    lever = any(moment is not None and moment.has_lever for moment in moments)
    start = (6 if drift else 3) + 9 + (3 if lever else 0)
    indices = []
    for moment in moments:
        count = 0 if moment is None else int(np.count_nonzero(moment.prior_sigma > 0.0))
        indices.append(np.arange(start, start + count))
        start += count
    return _Layout(drift, lever, indices, point, time_origin_s or 0.0)


def _mean_design(
    axis: int,
    reference: FloatArray,
    moments: Sequence[RateMoments | None],
    time_s: FloatArray | None,
    layout: _Layout,
) -> tuple[FloatArray, FloatArray]:
    """(n, size) design of one output axis's window means, and (n,) what the lever-arm
    term's linearisation adds to the measured means."""
    design = np.zeros((len(reference), layout.size))
    shifts = np.zeros(len(reference))
    design[:, axis] = 1.0
    if time_s is not None:
        design[:, 3 + axis] = time_s - layout.time_origin_s
    design[:, layout.k_row(axis)] = reference
    for row, (moment, index) in enumerate(zip(moments, layout.nuisance, strict=True)):
        if moment is None:
            continue
        design[row, index] = moment.mean_sensitivity[axis, moment.prior_sigma > 0.0]
        if moment.lever_mean is not None:
            columns, mapping, shift = layout.columns(axis, moment)
            mean = np.concatenate([reference[row], moment.lever_mean.ravel()])
            design[row, columns] = mean @ mapping
            shifts[row] = mean @ shift
    return design, shifts


def _time_origin(time_s: FloatArray, moments: Sequence[RateMoments | None]) -> float:
    """The time the bias refers to with a drift: the mean time of the windows whose
    reference needs no lever arm (the accelerometer's static windows, as in the windows
    mode, so that both modes' biases refer to one instant)."""
    plain = _without_lever(moments)
    return float(time_s[plain].mean() if plain.any() else time_s.mean())


def _without_lever(moments: Sequence[RateMoments | None]) -> NDArray[np.bool_]:
    """Per window, whether its mean's reference needs no lever arm (static windows, the
    gyro's)."""
    return np.array([moment is None or not moment.has_lever for moment in moments], dtype=bool)


def _mean_variance(
    axis: int, standard_error: FloatArray, moments: Sequence[RateMoments | None]
) -> FloatArray:
    """White variance of each window mean: from its moments when it has them."""
    variance = standard_error[:, axis] ** 2
    for row, moment in enumerate(moments):
        if moment is not None:
            variance[row] = (
                moment.white_variance[axis] * moment.long_run_factor[axis] / moment.count
            )
    return variance


@dataclass
class _NormalEquations:
    layout: _Layout
    information: FloatArray
    right: FloatArray
    whitened: list[tuple[FloatArray, FloatArray]]


def _normal_equations(
    reference: FloatArray,
    measured: FloatArray,
    standard_error: FloatArray,
    moments: Sequence[RateMoments | None],
    time_s: FloatArray | None,
    mean_covariance: list[FloatArray],
    point: LeverPoint,
    time_origin_s: float | None,
) -> _NormalEquations:
    """The means (each output axis with its (n, n) covariance), the samples and the priors;
    a bias drift's time origin ``time_origin_s`` (None: as ``_time_origin`` finds it)."""
    if time_s is not None and time_origin_s is None:
        time_origin_s = _time_origin(time_s, moments)
    layout = _layout(moments, point, None if time_s is None else time_origin_s)
    equations = _NormalEquations(
        layout, np.zeros((layout.size, layout.size)), np.zeros(layout.size), []
    )
    for axis in range(3):
        design, shift = _mean_design(axis, reference, moments, time_s, layout)
        covariance = np.diag(_mean_variance(axis, standard_error, moments)) + mean_covariance[axis]
        white = whiten(design, measured[:, axis] + shift, covariance)
        equations.information += white.design.T @ white.design
        equations.right += white.design.T @ white.observed
        equations.whitened.append((white.design, white.observed))
    for moment, index in zip(moments, layout.nuisance, strict=True):
        if moment is not None:
            _add_samples(equations.information, equations.right, moment, index, layout)
    lever = layout.lever_index
    equations.information[lever, lever] += 1.0 / LEVER_ARM_PRIOR_M**2
    return equations


def _factor(information: FloatArray) -> tuple[FloatArray, bool]:
    try:
        return cho_factor(information)  # type: ignore[no-any-return]
    except LinAlgError:
        raise SolverError(
            "the plan cannot separate K, b and the windows' time bases (normal equations "
            "not positive definite)"
        ) from None


def solve_samples(
    reference: FloatArray,
    measured: FloatArray,
    standard_error: FloatArray,
    moments: Sequence[RateMoments | None],
    time_s: FloatArray | None = None,
    stated: FloatArray | None = None,
    span_s: tuple[FloatArray, FloatArray] | None = None,
) -> TriadSolution:
    """Solve one triad from window means (n, 3) and the rate windows' moments (None: a
    window with its mean only, such as a static one); arguments as ``solve_triad``.
    Moments with a lever arm (the accelerometer's) add the slot's lever-arm error."""
    if len(moments) != len(reference):
        raise SolverError(f"{len(moments)} moments for {len(reference)} windows")
    extra, K = _windows_fit(reference, measured, standard_error, moments, time_s, stated, span_s)
    point = LeverPoint.at(K)
    n = len(reference)
    correlated = []
    for axis in range(3):
        wander = np.zeros((n, n)) if stated is None else stated
        if span_s is not None:
            wander = wander + instability_covariance(extra[axis], *span_s)
        correlated.append(wander)
    kept = list(moments)
    used = np.ones(n, dtype=bool)
    rejected = []
    for row, moment in enumerate(moments):
        if moment is not None and moment.phase_uncertainty_rad() > MAX_PHASE_RAD:
            kept[row], used[row] = _set_aside(moment)
            rejected.append(row)
    origin = None if time_s is None else _time_origin(time_s, moments)
    for _ in range(LEVER_PASSES):
        while True:
            rows = np.flatnonzero(used)
            chosen = [kept[row] for row in rows]
            times = None if time_s is None else time_s[rows]
            equations = _normal_equations(
                reference[rows],
                measured[rows],
                standard_error[rows],
                chosen,
                times,
                [wander[np.ix_(rows, rows)] for wander in correlated],
                point,
                origin,
            )
            factor = _factor(equations.information)
            estimate = cho_solve(factor, equations.right)
            worst = _disagreeing(estimate, chosen, equations.layout)
            if worst is None:
                break
            kept[rows[worst]], used[rows[worst]] = _set_aside(kept[rows[worst]])
            rejected.append(int(rows[worst]))
        covariance = cho_solve(factor, np.eye(equations.layout.size))
        if not equations.layout.lever:
            break
        moved = _lever_point_change(estimate, covariance, point, equations.layout)
        point = _lever_point(estimate, equations.layout)
        if moved < LEVER_SETTLED:
            break
    else:
        raise SolverError(
            f"the lever-arm error did not settle in {LEVER_PASSES} solves (the last moved K "
            f"or it by {moved:.3g} of its sigma)"
        )
    variance_factor = _variance_factors(estimate, equations.whitened, chosen, equations.layout)
    covariance *= max(1.0, float(np.max(variance_factor)))
    solution = _solution(
        estimate,
        covariance,
        reference[rows],
        measured[rows],
        chosen,
        times,
        equations.layout,
        extra,
        variance_factor,
    )
    return dataclasses.replace(solution, samples_rejected=tuple(sorted(rejected)))


def _lever_point(estimate: FloatArray, layout: _Layout) -> LeverPoint:
    """The solve's K and lever-arm error, where the next solve is linearised."""
    k = layout.k_offset
    return LeverPoint(estimate[k : k + 9].reshape(3, 3), estimate[layout.lever_index])


def _lever_point_change(
    estimate: FloatArray, covariance: FloatArray, point: LeverPoint, layout: _Layout
) -> float:
    """How far the solve moved K and the lever-arm error from ``point``, in their sigmas."""
    k = layout.k_offset
    chosen = np.concatenate([np.arange(k, k + 9), layout.lever_index])
    before = np.concatenate([point.K.ravel(), point.error_m])
    sigma = np.sqrt(np.diag(covariance)[chosen])
    return float(np.max(np.abs(estimate[chosen] - before) / sigma))


def _set_aside(moment: RateMoments | None) -> tuple[None, bool]:
    """A window whose samples are set aside: without its moments, and whether its mean is
    still used: a gyro mean is, as in the windows mode; an accelerometer rate window's
    is not (its reference needs the lever arm that only samples estimate)."""
    return None, moment is None or not moment.has_lever


def _windows_fit(
    reference: FloatArray,
    measured: FloatArray,
    standard_error: FloatArray,
    moments: Sequence[RateMoments | None],
    time_s: FloatArray | None,
    stated: FloatArray | None,
    span_s: tuple[FloatArray, FloatArray] | None,
) -> tuple[tuple[tuple[BiasInstability, ...], ...], FloatArray]:
    """The windows mode's fit of the means whose reference needs no lever arm: the wander
    REML finds there (per output axis) and its K, where the lever-arm term is first
    linearised (identity when the means alone cannot be solved; the samples may still
    resolve K)."""
    plain = _without_lever(moments)
    times = None if time_s is None else time_s[plain]
    covariance = None if stated is None else stated[np.ix_(plain, plain)]
    span = None if span_s is None else (span_s[0][plain], span_s[1][plain])
    try:
        fit = solve_triad(
            reference[plain], measured[plain], standard_error[plain], times, covariance, span
        )
    except SolverError:
        return ((),) * 3, np.eye(3)
    return fit.extra or ((),) * 3, fit.K


def predicted_sigma(
    reference: FloatArray,
    standard_error: FloatArray,
    moments: Sequence[RateMoments | None],
    time_s: FloatArray | None = None,
) -> tuple[FloatArray, FloatArray]:
    """1-sigma of b (3,) and K (3, 3) that planned windows would give under white noise;
    a window whose own time base is too uncertain for its samples is set aside as
    ``solve_samples`` sets it aside."""
    kept, used = list(moments), np.ones(len(reference), dtype=bool)
    for row, moment in enumerate(moments):
        if moment is not None and moment.phase_uncertainty_rad() > MAX_PHASE_RAD:
            kept[row], used[row] = _set_aside(moment)  # as ``solve_samples`` does
    rows = np.flatnonzero(used)
    zeros = np.zeros((len(rows), len(rows)))
    equations = _normal_equations(
        reference[rows],
        np.zeros_like(reference[rows]),
        standard_error[rows],
        [kept[row] for row in rows],
        None if time_s is None else time_s[rows],
        [zeros] * 3,
        LeverPoint.at(np.eye(3)),
        None,
    )
    factor = _factor(equations.information)
    sigma = np.sqrt(np.diag(cho_solve(factor, np.eye(equations.layout.size))))
    k = equations.layout.k_offset
    return sigma[:3], sigma[k : k + 9].reshape(3, 3)


def _add_samples(
    information: FloatArray,
    right: FloatArray,
    moment: RateMoments,
    index: NDArray[np.int64],
    layout: _Layout,
) -> None:
    """Add one window's centred samples and its time base's prior."""
    free = moment.prior_sigma > 0.0
    weights = moment.weights()
    for axis in range(3):
        columns, mapping, shift = layout.columns(axis, moment)
        w = weights[axis]
        information[np.ix_(columns, columns)] += w * mapping.T @ moment.rr @ mapping
        cross = w * mapping.T @ moment.rn[axis][:, free]
        information[np.ix_(columns, index)] += cross
        information[np.ix_(index, columns)] += cross.T
        information[np.ix_(index, index)] += w * moment.nn[axis][np.ix_(free, free)]
        right[columns] += w * mapping.T @ (moment.ry[axis] + moment.rr @ shift)
        right[index] += w * (moment.ny[axis] + moment.rn[axis].T @ shift)[free]
    prior = moment.prior_sigma[free]
    bounded = np.isfinite(prior)
    information[index[bounded], index[bounded]] += 1.0 / prior[bounded] ** 2
    right[index[bounded]] -= moment.state[free][bounded] / prior[bounded] ** 2


def _centred_chi2(
    estimate: FloatArray, moment: RateMoments, index: NDArray[np.int64], layout: _Layout
) -> FloatArray:
    """Per output axis, the weighted sum of squares of one window's centred samples."""
    free = moment.prior_sigma > 0.0
    chi2 = np.empty(3)
    for axis in range(3):
        columns, mapping, shift = layout.columns(axis, moment)
        x = np.concatenate([estimate[columns], estimate[index]])
        ry = moment.ry[axis] + moment.rr @ shift
        ny = moment.ny[axis] + moment.rn[axis].T @ shift
        yy = moment.yy[axis] + 2.0 * shift @ moment.ry[axis] + shift @ moment.rr @ shift
        linear = np.concatenate([mapping.T @ ry, ny[free]])
        cross = mapping.T @ moment.rn[axis][:, free]
        quadratic = np.block(
            [
                [mapping.T @ moment.rr @ mapping, cross],
                [cross.T, moment.nn[axis][np.ix_(free, free)]],
            ]
        )
        sum_squares = yy - 2.0 * x @ linear + x @ quadratic @ x
        chi2[axis] = moment.weights()[axis] * sum_squares
    return chi2


def _disagreeing(
    estimate: FloatArray, moments: Sequence[RateMoments | None], layout: _Layout
) -> int | None:
    """The window whose samples fit the joint solution worst beyond chance, or whose time
    base the solve moved beyond the linear model's reach (the first such)."""
    worst, worst_excess = None, 0.0
    for row, (moment, index) in enumerate(zip(moments, layout.nuisance, strict=True)):
        if moment is None:
            continue
        change = np.zeros(len(moment.state))
        change[moment.prior_sigma > 0.0] = estimate[index]
        if moment.phase_shift_rad(change[:5]) > MAX_PHASE_RAD:
            return row
        dof = moment.count - 1
        excess = (_centred_chi2(estimate, moment, index, layout).max() - dof) / np.sqrt(2 * dof)
        if excess > REJECT_SIGMAS and excess > worst_excess:
            worst, worst_excess = row, excess
    return worst


def _variance_factors(
    estimate: FloatArray,
    whitened: list[tuple[FloatArray, FloatArray]],
    moments: Sequence[RateMoments | None],
    layout: _Layout,
) -> FloatArray:
    """Per output axis, chi^2 / dof of the means and the centred samples together."""
    chi2 = np.array([float(np.sum((y - A @ estimate) ** 2)) for A, y in whitened])
    rows = float(len(whitened[0][1]))
    for moment, index in zip(moments, layout.nuisance, strict=True):
        if moment is not None:
            chi2 += _centred_chi2(estimate, moment, index, layout)
            rows += moment.count - 1
    result: FloatArray = chi2 / max(rows - layout.size / 3.0, 1.0)
    return result


def _solution(
    estimate: FloatArray,
    covariance: FloatArray,
    reference: FloatArray,
    measured: FloatArray,
    moments: Sequence[RateMoments | None],
    time_s: FloatArray | None,
    layout: _Layout,
    extra: tuple[tuple[BiasInstability, ...], ...],
    variance_factor: FloatArray,
) -> TriadSolution:
    sigma = np.sqrt(np.diag(covariance))
    k = slice(layout.k_offset, layout.k_offset + 9)
    residuals = np.empty_like(measured)
    for axis in range(3):
        design, shift = _mean_design(axis, reference, moments, time_s, layout)
        residuals[:, axis] = measured[:, axis] + shift - design @ estimate
    return TriadSolution(
        bias=estimate[:3].copy(),
        K=estimate[k].reshape(3, 3).copy(),
        bias_sigma=sigma[:3].copy(),
        K_sigma=sigma[k].reshape(3, 3).copy(),
        residuals=residuals,
        residual_rms=float(np.sqrt(np.mean(residuals**2))),
        variance_factor=variance_factor,
        bias_drift=estimate[3:6].copy() if layout.drift else None,
        bias_drift_sigma=sigma[3:6].copy() if layout.drift else None,
        extra=extra,
        lever_arm_error=estimate[layout.lever_index].copy() if layout.lever else None,
        lever_arm_error_sigma=sigma[layout.lever_index].copy() if layout.lever else None,
    )
