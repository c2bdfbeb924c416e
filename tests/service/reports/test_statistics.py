"""Lot statistics against hand computations: capability, robust scores, Pareto, histogram bins."""

import itertools
import math
import random
import statistics

import numpy as np
import pytest

from turncal.service.reports.statistics import (
    MAX_BINS,
    OUTLIER_SCORE,
    capability,
    histogram_edges,
    pareto,
    robust_scores,
)

# E[range of two normal samples] / sigma, the individuals-chart d2 (SPC tables).
D2 = 1.128
# 1 / Phi^-1(3/4): 1.4826 MAD estimates sigma of normal data.
MAD_TO_SIGMA = 1.4826


def gauss_values(seed: int, count: int, mean: float, sd: float) -> list[float]:
    rng = random.Random(seed)
    return [rng.gauss(mean, sd) for _ in range(count)]


def hand_capability(
    values: list[float], low: float, high: float
) -> tuple[float, float, float, float, float]:
    """(mean, stdev, sigma within, Cpk, Ppk), written out with the statistics module."""
    mean = statistics.mean(values)
    stdev = statistics.stdev(values)
    ranges = [abs(after - before) for before, after in itertools.pairwise(values)]
    within = statistics.mean(ranges) / D2
    margin = min(high - mean, mean - low)
    return mean, stdev, within, margin / (3 * within), margin / (3 * stdev)


def hand_scores(values: list[float]) -> list[float]:
    median = statistics.median(values)
    mad = statistics.median([abs(value - median) for value in values])
    return [(value - median) / (MAD_TO_SIGMA * mad) for value in values]


def test_capability_matches_a_hand_computation() -> None:
    values = gauss_values(seed=1, count=40, mean=2.0, sd=5.0)
    limits = (-30.0, 25.0)
    mean, stdev, within, cpk, ppk = hand_capability(values, *limits)
    result = capability(np.array(values), limits)
    assert result.count == 40
    assert result.mean == pytest.approx(mean, rel=1e-12)
    assert result.std == pytest.approx(stdev, rel=1e-12)
    assert result.minimum == min(values)
    assert result.maximum == max(values)
    assert result.sigma_within == pytest.approx(within, rel=1e-12)
    assert result.cpk == pytest.approx(cpk, rel=1e-12)
    assert result.ppk == pytest.approx(ppk, rel=1e-12)


def test_cpk_follows_production_order_and_ppk_does_not() -> None:
    values = gauss_values(seed=2, count=30, mean=0.0, sd=1.0)
    in_order = sorted(values)  # a drifting process: small moving ranges
    limits = (-6.0, 6.0)
    shuffled, drifting = (
        capability(np.array(values), limits),
        capability(np.array(in_order), limits),
    )
    assert drifting.cpk == pytest.approx(hand_capability(in_order, *limits)[3], rel=1e-12)
    assert shuffled.cpk == pytest.approx(hand_capability(values, *limits)[3], rel=1e-12)
    assert drifting.cpk is not None and shuffled.cpk is not None
    assert drifting.cpk > 2 * shuffled.cpk
    assert drifting.ppk == pytest.approx(shuffled.ppk, rel=1e-12)


@pytest.mark.parametrize("mean", [8.0, -8.0], ids=["near upper limit", "near lower limit"])
def test_cpk_and_ppk_use_the_nearer_limit(mean: float) -> None:
    values = gauss_values(seed=3, count=50, mean=mean, sd=0.5)
    low, high = -10.0, 10.0
    result = capability(np.array(values), (low, high))
    average, stdev, within, _, _ = hand_capability(values, low, high)
    nearer = high - average if mean > 0 else average - low
    assert result.cpk == pytest.approx(nearer / (3 * within), rel=1e-12)
    assert result.ppk == pytest.approx(nearer / (3 * stdev), rel=1e-12)


def test_a_mean_outside_the_limits_gives_negative_indices() -> None:
    values = gauss_values(seed=4, count=20, mean=12.0, sd=0.5)
    _, _, _, cpk, ppk = hand_capability(values, -10.0, 10.0)
    result = capability(np.array(values), (-10.0, 10.0))
    assert cpk < 0 and ppk < 0
    assert result.cpk == pytest.approx(cpk, rel=1e-12)
    assert result.ppk == pytest.approx(ppk, rel=1e-12)


def test_no_spread_inside_the_limits_is_infinitely_capable() -> None:
    result = capability(np.full(6, 3.0), (0.0, 10.0))
    assert (result.std, result.sigma_within) == (0.0, 0.0)
    assert result.cpk == math.inf and result.ppk == math.inf


def test_no_spread_outside_the_limits_is_infinitely_incapable() -> None:
    result = capability(np.full(6, 12.0), (0.0, 10.0))
    assert result.cpk == -math.inf and result.ppk == -math.inf


def test_one_value_has_no_spread_and_no_indices() -> None:
    result = capability(np.array([4.5]), (0.0, 10.0))
    assert (result.count, result.mean, result.minimum, result.maximum) == (1, 4.5, 4.5, 4.5)
    assert (result.std, result.sigma_within, result.cpk, result.ppk) == (None, None, None, None)


def test_without_limits_there_are_no_indices_but_a_spread() -> None:
    values = gauss_values(seed=5, count=10, mean=1.0, sd=2.0)
    result = capability(np.array(values), None)
    assert result.std == pytest.approx(statistics.stdev(values), rel=1e-12)
    assert (result.cpk, result.ppk) == (None, None)


def test_robust_scores_are_distances_from_the_median_in_mad_sigmas() -> None:
    values = [*gauss_values(seed=6, count=31, mean=-4.0, sd=3.0), 40.0, -50.0]
    scores = robust_scores(np.array(values))
    assert scores.tolist() == pytest.approx(hand_scores(values), rel=1e-5)


def test_robust_scores_of_an_even_count_use_the_middle_pair() -> None:
    values = [1.0, 2.0, 4.0, 8.0, 16.0, 32.0]
    assert robust_scores(np.array(values)).tolist() == pytest.approx(hand_scores(values), rel=1e-5)


def test_zero_mad_gives_no_scores() -> None:
    scores = robust_scores(np.array([2.0, 2.0, 2.0, 2.0, 9.0]))
    assert np.isnan(scores).all()


def test_one_wild_value_leaves_the_other_robust_scores_unchanged() -> None:
    """A lot's largest value at +0.5 or at +1000: same median and MAD, very different sd."""
    base = gauss_values(seed=7, count=20, mean=0.0, sd=1.0)
    ordinary, wild = [*base, max(base) + 0.5], [*base, 1000.0]
    assert robust_scores(np.array(wild))[:-1].tolist() == pytest.approx(
        robust_scores(np.array(ordinary))[:-1].tolist(), rel=1e-12
    )
    assert robust_scores(np.array(wild))[-1] > OUTLIER_SCORE

    def z_scores(values: list[float]) -> list[float]:
        mean, stdev = statistics.mean(values), statistics.stdev(values)
        return [(value - mean) / stdev for value in values]

    # The wild value inflates the sd about 1000 / sqrt(21) ~ 200 times: every z-score collapses,
    # and no z-score of 21 values can exceed (n - 1) / sqrt(n) = 4.4.
    assert max(abs(z) for z in z_scores(ordinary)[:-1]) > 1.5
    assert max(abs(z) for z in z_scores(wild)[:-1]) < 0.5
    assert z_scores(wild)[-1] <= 20 / math.sqrt(21)


def test_pareto_counts_most_frequent_first_ties_by_name() -> None:
    reasons = ["b failed", "a failed", "c failed", "a failed", "b failed", "d failed", "a failed"]
    bars = pareto(reasons)
    expected = [("a failed", 3), ("b failed", 2), ("c failed", 1), ("d failed", 1)]
    assert [(bar.reason, bar.count) for bar in bars] == expected
    running = 0
    for bar, (_, count) in zip(bars, expected, strict=True):
        running += count
        assert bar.cumulative_percent == pytest.approx(100 * running / len(reasons))
    assert bars[-1].cumulative_percent == pytest.approx(100.0)


def test_pareto_of_no_failures_is_empty() -> None:
    assert pareto([]) == []


def assert_spans(edges: np.ndarray, values: np.ndarray, limits: tuple[float, float] | None) -> None:
    """Edges increase with equal widths, span values and limits, and keep every value."""
    lowest = min([float(values.min()), *(limits or ())])
    highest = max([float(values.max()), *(limits or ())])
    widths = np.diff(edges)
    assert (widths > 0).all()
    assert widths == pytest.approx(np.full(len(widths), widths[0]), rel=1e-9)
    assert edges[0] <= lowest
    assert edges[-1] >= highest
    assert int(np.histogram(values, bins=edges)[0].sum()) == len(values)
    assert len(edges) <= MAX_BINS + 1


@pytest.mark.parametrize("limits", [None, (-60.0, 60.0), (-2.0, 1.0), (-1e4, 1e4)], ids=str)
def test_histogram_edges_span_values_and_limits(limits: tuple[float, float] | None) -> None:
    values = np.array(gauss_values(seed=8, count=150, mean=0.5, sd=3.0))
    assert_spans(histogram_edges(values, limits), values, limits)


def test_histogram_edges_keep_the_largest_value_of_a_decimal_range() -> None:
    """0.9 / 5 bins = 0.18, and 5 * 0.18 is 0.8999999999999999 in binary."""
    values = np.array([0.0, 0.3, 0.9])
    assert_spans(histogram_edges(values, None), values, None)


def test_histogram_edges_span_seeded_random_lots() -> None:
    rng = np.random.default_rng(9)
    for _ in range(200):
        values = rng.normal(
            rng.normal(0.0, 50.0), rng.uniform(0.01, 20.0), int(rng.integers(2, 300))
        )
        low, high = sorted(rng.normal(0.0, 100.0, 2))
        limits = (float(low), float(high)) if rng.uniform() < 0.7 else None
        assert_spans(histogram_edges(values, limits), values, limits)


def test_a_tight_lot_between_wide_limits_has_at_most_max_bins() -> None:
    values = np.linspace(1.0, 1.1, 4)
    limits = (-11.0, 11.0)
    assert_spans(histogram_edges(values, limits), values, limits)


@pytest.mark.parametrize("value", [0.0, 250.0, -3e-4])
@pytest.mark.parametrize("limits", [None, (-60.0, 300.0)], ids=str)
def test_histogram_edges_of_a_constant_value(
    value: float, limits: tuple[float, float] | None
) -> None:
    values = np.full(12, value)
    assert_spans(histogram_edges(values, limits), values, limits)
