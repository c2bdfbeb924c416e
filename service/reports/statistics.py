"""Lot statistics over one parameter's values: capability, robust outlier scores, Pareto.

Pure functions of numpy arrays. Values are in report units, in production
order (the order the units were calibrated), since the within-process sigma
behind Cpk comes from the moving range of consecutive units.
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.stats import median_abs_deviation

FloatArray = NDArray[np.float64]

# d2 of a subgroup of two: E[range] / sigma for two normal samples, the
# individuals-chart constant that turns the mean moving range into a sigma.
D2_MOVING_RANGE = 1.128
# A robust score above this is an outlier (Iglewicz and Hoaglin's modified z-score).
OUTLIER_SCORE = 3.5
# The most bins a histogram spreads over its values and limits together.
MAX_BINS = 120


@dataclass(frozen=True)
class Capability:
    """Summary of one parameter in a lot against its limits ``low``..``high``.

    ``std`` is the overall sample standard deviation (n - 1); ``sigma_within`` the
    mean moving range / d2. ``cpk`` uses ``sigma_within``, ``ppk`` uses ``std``.
    Both are None without limits or with fewer than two values; infinite when
    the values do not vary at all and lie inside the limits.
    """

    count: int
    mean: float
    std: float | None
    minimum: float
    maximum: float
    sigma_within: float | None
    cpk: float | None
    ppk: float | None


def _index(mean: float, low: float, high: float, sigma: float) -> float:
    """min(high - mean, mean - low) / (3 sigma); +-inf for sigma 0."""
    margin = min(high - mean, mean - low)
    if sigma == 0.0:
        return math.inf if margin >= 0.0 else -math.inf
    return margin / (3.0 * sigma)


def capability(values: FloatArray, limits: tuple[float, float] | None) -> Capability:
    """Mean, spread and Cpk/Ppk of ``values`` (production order, at least one value)."""
    count = len(values)
    mean = float(np.mean(values))
    std = float(np.std(values, ddof=1)) if count >= 2 else None
    within = float(np.mean(np.abs(np.diff(values)))) / D2_MOVING_RANGE if count >= 2 else None
    cpk = ppk = None
    if limits is not None and std is not None and within is not None:
        low, high = limits
        cpk, ppk = _index(mean, low, high, within), _index(mean, low, high, std)
    return Capability(
        count, mean, std, float(np.min(values)), float(np.max(values)), within, cpk, ppk
    )


def robust_scores(values: FloatArray) -> FloatArray:
    """(value - median) / (1.4826 MAD) per value; NaN everywhere when the MAD is zero.

    1.4826 MAD estimates the standard deviation of normal data, so a score
    reads as a z-score that a few wild values cannot inflate.
    """
    spread = float(median_abs_deviation(values, scale="normal"))
    if spread == 0.0 or not math.isfinite(spread):
        return np.full(len(values), math.nan)
    return np.asarray((values - np.median(values)) / spread, dtype=np.float64)


@dataclass(frozen=True)
class ParetoBar:
    """One failure reason: how many units failed it, and the cumulative share of failures."""

    reason: str
    count: int
    cumulative_percent: float


def pareto(reasons: Iterable[str]) -> list[ParetoBar]:
    """Reasons counted, most frequent first (ties by name), with the cumulative percentage."""
    counts = sorted(Counter(reasons).items(), key=lambda item: (-item[1], item[0]))
    total = sum(count for _, count in counts)
    bars, running = [], 0
    for reason, count in counts:
        running += count
        bars.append(ParetoBar(reason, count, 100.0 * running / total))
    return bars


def histogram_edges(values: FloatArray, limits: tuple[float, float] | None) -> FloatArray:
    """Bin edges spanning the values and the limits: about sqrt(n) bins over the values.

    The bin width is set by the values' own range, so a tight lot between wide
    limits still shows its shape; the axis then extends to the limits, with at
    most ``MAX_BINS`` bins in all.
    """
    low, high = float(np.min(values)), float(np.max(values))
    start, stop = (min(low, limits[0]), max(high, limits[1])) if limits else (low, high)
    bins = int(np.clip(round(math.sqrt(len(values))), 5, 40))
    width = (high - low) / bins if high > low else max(abs(low) * 1e-3, 1e-9)
    count = int(np.clip(math.ceil((stop - start) / width), 1, MAX_BINS))
    # The last edge never falls short of the largest value through rounding.
    return np.linspace(start, max(start + width * count, stop), count + 1, dtype=np.float64)
