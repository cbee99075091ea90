"""The spread over windows: the bootstrap's intervals against oracles that are not its code (hand-computed
resamples, a case with no spread, a paired ratio fixed by construction, scipy's own bootstrap), and the
report's wording where an interval contains 1."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import stats

from pipeline.artifacts.results import Ratio, Ratios, parse_metrics
from pipeline.channels import STATE
from pipeline.evaluate import SCORES, bootstrap_intervals, counts_of, percentile_interval, resample_counts, resampled_means
from pipeline.report.findings import automatic_reading


def _per_window(values: np.ndarray) -> dict[int, np.ndarray]:
    """(W,) per-window RMSE -> one horizon, the same in every channel."""
    return {10: np.repeat(np.asarray(values, dtype=np.float64)[:, None], len(STATE), axis=1)}


def test_counts_are_the_draws_of_each_resample() -> None:
    idx = np.array([[0, 0, 2], [1, 2, 2], [2, 1, 0]])
    assert counts_of(idx, 3).tolist() == [[2, 0, 1], [0, 1, 2], [1, 1, 1]]
    c = resample_counts(7, 50, np.random.default_rng(3))
    assert c.shape == (50, 7) and (c.sum(axis=1) == 7).all()  # each resample draws W windows
    assert (resample_counts(7, 50, np.random.default_rng(3)) == c).all()  # seeded


def test_percentile_interval_from_a_fixed_resample_set_by_hand() -> None:
    # windows with RMSE 1, 2, 6; five fixed resamples, their means worked out by hand:
    # {1,1,1} 1, {1,2,6} 3, {2,2,2} 2, {6,6,2} 14/3, {1,1,6} 8/3
    idx = np.array([[0, 0, 0], [0, 1, 2], [1, 1, 1], [2, 2, 1], [0, 0, 2]])
    means = resampled_means(np.array([1.0, 2.0, 6.0]), counts_of(idx, 3))
    assert means == pytest.approx([1.0, 3.0, 2.0, 14 / 3, 8 / 3])
    # sorted 1, 2, 8/3, 3, 14/3; level 0.5: quantiles 0.25 and 0.75 at positions 1 and 3 of 0..4 (linear rule)
    lo, hi = percentile_interval(means, 0.5)
    assert (lo, hi) == pytest.approx((2.0, 3.0))
    # level 0.8: positions 0.4 and 3.6: 1 + 0.4 (2 - 1) = 1.4, 3 + 0.6 (14/3 - 3) = 4
    assert percentile_interval(means, 0.8) == pytest.approx((1.4, 4.0))


def test_identical_windows_give_an_interval_of_zero_width() -> None:
    counts = resample_counts(40, 500, np.random.default_rng(0))
    cells, ratios = bootstrap_intervals({"a": _per_window(np.full(40, 0.37)), "b": _per_window(np.full(40, 0.74))}, counts, 0.95)
    lo, hi = cells["a"][10]
    assert lo == pytest.approx(np.full(6, 0.37)) and hi == pytest.approx(np.full(6, 0.37))
    point, r_lo, r_hi = ratios[10][:, 1, 0]  # b over a, every score
    assert point == pytest.approx(np.full(len(SCORES), 2.0)) and r_lo == pytest.approx(point) and r_hi == pytest.approx(point)


def test_paired_ratio_of_a_model_with_twice_the_errors_is_exactly_two() -> None:
    # Windows that differ widely: each model's own interval is wide, but resampled together B / A is 2 in every resample.
    a = np.random.default_rng(5).gamma(1.0, 1.0, 60)
    counts = resample_counts(60, 1000, np.random.default_rng(1))
    cells, ratios = bootstrap_intervals({"a": _per_window(a), "b": _per_window(2 * a)}, counts, 0.95)
    lo, hi = cells["a"][10]
    assert (hi - lo)[0] > 0.2 * a.mean()
    point, r_lo, r_hi = ratios[10][:, 1, 0]
    np.testing.assert_allclose([point, r_lo, r_hi], 2.0, rtol=1e-12)
    # unpaired (independent resamples for b) the ratio would spread: pairing is what makes it exact
    unpaired = resampled_means(2 * a, resample_counts(60, 1000, np.random.default_rng(2))) / resampled_means(a, counts)
    assert np.ptp(unpaired) > 0.5


def test_interval_agrees_with_scipy_bootstrap() -> None:
    # scipy's percentile bootstrap draws other resamples, so the two agree within the Monte-Carlo error of B = 20000.
    x = np.random.default_rng(9).lognormal(0.0, 0.6, 80)
    cells, _ = bootstrap_intervals({"a": _per_window(x)}, resample_counts(80, 20000, np.random.default_rng(0)), 0.95)
    ref = stats.bootstrap((x,), np.mean, n_resamples=20000, method="percentile", confidence_level=0.95, rng=np.random.default_rng(1))
    lo, hi = cells["a"][10]
    se = ref.standard_error
    assert abs(lo[0] - ref.confidence_interval.low) < 0.1 * se and abs(hi[0] - ref.confidence_interval.high) < 0.1 * se


def test_a_diverged_window_leaves_no_interval() -> None:
    x = np.ones(10)
    x[3] = np.inf
    cells, ratios = bootstrap_intervals(
        {"a": _per_window(x), "b": _per_window(np.ones(10))}, resample_counts(10, 200, np.random.default_rng(0)), 0.95
    )
    assert np.isnan(cells["a"][10][0]).all() and np.isnan(ratios[10][1, 0, 1]).all()


def _metrics(values: dict[str, float]) -> dict:
    cell = lambda v: {"rmse": v, "rmse_pooled": v, "max_abs": v}  # noqa: E731
    return {n: {"10s": {ch: cell(v) for ch in STATE}} for n, v in values.items()}


def _ratios(pairs: dict[tuple[str, str], tuple[float, float, float]]) -> Ratios:
    """Ratios for every score of (a, b) and their reciprocal (b, a)."""
    table: dict = {"10s": {s: {} for s in SCORES}}
    for (a, b), (r, lo, hi) in pairs.items():
        for s in SCORES:
            table["10s"][s].setdefault(a, {})[b] = Ratio(r, lo, hi)
            table["10s"][s].setdefault(b, {})[a] = Ratio(1 / r, 1 / hi, 1 / lo)
    return Ratios(0.95, 1000, table)


def test_findings_say_not_distinguishable_where_the_interval_contains_one() -> None:
    m = parse_metrics(_metrics({"ddk": 0.50, "physics": 0.55, "constant_velocity": 2.0}), "test")
    r = _ratios(
        {("physics", "ddk"): (1.1, 0.92, 1.31), ("constant_velocity", "ddk"): (4.0, 3.1, 5.2), ("constant_velocity", "physics"): (3.6, 2.9, 4.5)}
    )
    line = next(s for s in automatic_reading(m, ratios=r) if s.startswith("At **10 s**"))
    assert "positions: **ddk** lowest (0.5 m) but **not distinguishable** from physics (1.1× [0.92, 1.31])" in line
    assert "4.0× [3.1, 5.2] lower than constant velocity" in line
    assert "best" not in line.split(";")[0]  # no order claimed for the tied pair
    rank = next(s for s in automatic_reading(m, ratios=r) if s.startswith("**ddk** ranks"))
    assert rank.startswith("**ddk** ranks 1st on positions")


def test_findings_claim_the_order_where_the_interval_supports_it() -> None:
    m = parse_metrics(_metrics({"ddk": 0.50, "physics": 0.90, "constant_velocity": 2.0}), "test")
    r = _ratios(
        {("physics", "ddk"): (1.8, 1.4, 2.2), ("constant_velocity", "ddk"): (4.0, 3.1, 5.2), ("constant_velocity", "physics"): (2.2, 1.6, 2.9)}
    )
    line = next(s for s in automatic_reading(m, ratios=r) if s.startswith("At **10 s**"))
    assert "positions: **ddk** best (0.5 m), 1.8× [1.4, 2.2] lower than physics" in line and "not distinguishable" not in line
    # a tie with the better model shares its rank: physics is 2nd only where its gap to ddk is supported
    tied = _ratios(
        {("physics", "ddk"): (1.8, 0.9, 2.2), ("constant_velocity", "ddk"): (4.0, 3.1, 5.2), ("constant_velocity", "physics"): (2.2, 1.6, 2.9)}
    )
    line = next(s for s in automatic_reading(m, ratios=tied) if s.startswith("At **10 s**"))
    assert "not distinguishable" in line
