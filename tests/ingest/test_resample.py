"""Resampling rules against exact answers, and the streaming (prefix) property."""

from __future__ import annotations

import numpy as np
import pytest

from pipeline.grid.resample import Neighbours, grid, resample_continuous, resample_hold


def test_grid_is_absolute_multiples_of_dt():
    g = grid(1000.013, 1000.1)
    assert np.allclose(g, [1000.02, 1000.04, 1000.06, 1000.08, 1000.1])
    assert np.allclose(np.round(g / 0.02), g / 0.02, atol=1e-6)


def test_linear_interpolation_is_exact_for_a_line():
    rng = np.random.default_rng(0)
    ts = np.sort(100.0 + np.cumsum(rng.uniform(0.005, 0.015, 300)))
    vs = 3.0 * ts - 2.0
    tg = grid(ts[0], ts[-1])
    v, ok = resample_continuous(ts, vs, tg, max_age=0.1, gap=0.1)
    assert ok.all()
    assert np.allclose(v, 3.0 * tg - 2.0, rtol=0, atol=1e-9)


def test_hold_takes_last_sample_and_max_age_invalidates():
    ts = np.array([0.0, 0.05, 0.1, 0.3])
    vs = np.array([1.0, 2.0, 3.0, 4.0])
    tg = np.arange(0, 16) * 0.02
    v, ok = resample_hold(ts, vs, tg, max_age=0.05, gap=1.0)
    expect = {0.0: 1, 0.02: 1, 0.04: 1, 0.06: 2, 0.08: 2, 0.1: 3, 0.12: 3, 0.14: 3, 0.3: 4}
    for t, val, good in zip(tg, v, ok):
        key = round(t, 2)
        if key in expect:
            assert good and val == expect[key], key
        else:
            assert not good and np.isnan(val), key


def test_never_interpolates_across_a_gap():
    ts = np.array([0.0, 0.01, 0.02, 0.5, 0.51, 0.52])
    vs = ts * 10
    tg = grid(0.0, 0.52)
    v, ok = resample_continuous(ts, vs, tg, max_age=1.0, gap=0.1)  # max_age alone would allow it
    inside = (tg > 0.02 + 1e-9) & (tg < 0.5 - 1e-9)
    assert not ok[inside].any() and ok[~inside].all()
    vh, okh = resample_hold(ts, vs, tg, max_age=1.0, gap=0.1)
    assert not okh[inside].any() and okh[~inside].all()


def test_continuous_max_age_uses_either_neighbour():
    ts = np.array([0.0, 0.07])
    tg = np.array([0.0, 0.02, 0.04, 0.06])
    _, ok = resample_continuous(ts, ts, tg, max_age=0.04, gap=1.0)
    assert list(ok) == [True, False, True, False]  # 0.02: next is 0.05 away; 0.04: both within 0.04; 0.06: prev 0.06 old


@pytest.mark.parametrize("fn", [resample_continuous, resample_hold])
def test_streaming_prefix_gives_batch_values(fn):
    """What a streaming caller sees: grid points at or before the last sample never change as samples arrive."""
    rng = np.random.default_rng(1)
    dt = rng.uniform(0.005, 0.03, 400)
    dt[[50, 200]] = 0.4  # two gaps
    ts = 10.0 + np.cumsum(dt)
    vs = np.sin(ts)
    tg = grid(ts[0], ts[-1])
    v_all, ok_all = fn(ts, vs, tg, 0.05, 0.1)
    for n in range(5, len(ts), 17):
        v, ok = fn(ts[:n], vs[:n], tg, 0.05, 0.1)
        fin = tg <= ts[n - 1]
        assert np.array_equal(ok[fin], ok_all[fin])
        assert np.array_equal(v[fin], v_all[fin], equal_nan=True)


def test_shared_neighbour_searches_give_each_series_its_own_answer():
    """Series at equal times (other arrays) share one search; a series with the same length and ends but other
    times in between is searched on its own: every result equals the unshared one."""
    tg = grid(0.0, 2.0)
    ts = np.linspace(0.0, 2.0, 57)
    other = ts.copy()
    other[10:20] += 0.013  # same length, first and last time
    near = Neighbours(tg)
    cases = [
        (ts, np.sin(ts), resample_continuous, 0.1),
        (ts.copy(), np.cos(ts), resample_hold, 0.1),
        (ts.copy(), np.cos(ts), resample_continuous, 0.1),
        (ts.copy(), np.cos(ts), resample_continuous, 0.02),  # another max_age: other validity, same searches
        (other, other**2, resample_continuous, 0.1),
    ]
    for times, vs, fn, max_age in cases:
        v, ok = fn(times, vs, tg, max_age, 0.2, near)
        v0, ok0 = fn(times, vs, tg, max_age, 0.2)
        assert np.array_equal(ok, ok0) and np.array_equal(v, v0, equal_nan=True)
    assert len(near._seen) == 1 and len(next(iter(near._seen.values()))) == 2  # ts searched once, other once
