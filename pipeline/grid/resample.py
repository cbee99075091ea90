"""Samples at irregular times -> values on the 20 ms grid, with validity.

Rules (docs/contracts.md): `continuous` channels interpolate linearly between
the samples either side of a grid point, `discrete` ones hold the last sample;
a grid point is invalid for a channel when a sample it would use is older than
`max_age`, or when it lies inside a gap (two consecutive samples more than
`gap` apart): values are never interpolated across a gap. Invalid runs split
segments.

Every function is pure over sorted sample arrays, so `pipeline.grid.gridding` runs
the same code on a growing buffer: a grid point's value and validity depend
only on the samples next to it (at most `max(max_age, gap)` away), so they are
final once those samples are in (`pipeline.grid.gridding.Gridder` decides when).
"""

from __future__ import annotations

import numpy as np

from pipeline.channels import DT

_EPS = 1e-9  # [s] slack for float timestamps that sit exactly on a limit


def grid(t0: float, t1: float, dt: float = DT) -> np.ndarray:
    """Grid times k*dt (absolute) with t0 <= k*dt <= t1."""
    if not (np.isfinite(t0) and np.isfinite(t1)) or t1 < t0:
        return np.zeros(0)
    k0 = int(np.ceil(t0 / dt - 1e-6))
    k1 = int(np.floor(t1 / dt + 1e-6))
    return np.arange(k0, k1 + 1, dtype=np.float64) * dt


def _neighbours(ts: np.ndarray, tg: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    # prev: last sample at or before tg; nxt: first sample at or after tg (same one on an exact hit)
    prev = np.searchsorted(ts, tg + _EPS, side="right") - 1
    nxt = np.searchsorted(ts, tg - _EPS, side="left")
    return prev, nxt


class Neighbours:
    """`_neighbours` of several sample series at one set of grid times, each distinct series searched once: the
    channels of one message resample samples at the same times (equal arrays, not the same objects)."""

    def __init__(self, tg: np.ndarray) -> None:
        self.tg = tg
        self._seen: dict[tuple[int, float, float], list[tuple[np.ndarray, tuple[np.ndarray, np.ndarray]]]] = {}

    def of(self, ts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        key = (len(ts), float(ts[0]), float(ts[-1])) if len(ts) else (0, 0.0, 0.0)
        same = self._seen.setdefault(key, [])
        for t, nb in same:
            if t is ts or np.array_equal(t, ts):  # equal times (finite): the same search results
                return nb
        nb = _neighbours(ts, self.tg)
        same.append((ts, nb))
        return nb


def resample_continuous(
    ts: np.ndarray, vs: np.ndarray, tg: np.ndarray, max_age: float, gap: float, near: Neighbours | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Linear interpolation of samples (ts, vs) at grid times tg -> (values, valid).

    ts must be non-decreasing and vs finite (drop NaN samples first: `finite_samples`).
    `near`: the searches of the samples' neighbours, shared with other series at the times tg.
    """
    n = len(ts)
    values = np.full(len(tg), np.nan)
    if n == 0 or len(tg) == 0:
        return values, np.zeros(len(tg), bool)
    prev, nxt = near.of(ts) if near is not None else _neighbours(ts, tg)
    ok = (prev >= 0) & (nxt < n)
    p, q = np.clip(prev, 0, n - 1), np.clip(nxt, 0, n - 1)
    tp, tq = ts[p], ts[q]
    exact = ok & (q <= p)  # a sample sits on the grid point
    ok &= (tg - tp <= max_age + _EPS) & (tq - tg <= max_age + _EPS)
    ok &= exact | (tq - tp <= gap + _EPS)
    den = tq - tp
    w = np.divide(tg - tp, den, out=np.zeros(len(tg)), where=den > 0)
    # on an exact hit use that sample (the last of equal times)
    v = np.where(exact | (den <= 0), vs[p], vs[p] + w * (vs[q] - vs[p]))
    values[ok] = v[ok]
    return values, ok


def resample_hold(
    ts: np.ndarray, vs: np.ndarray, tg: np.ndarray, max_age: float, gap: float, near: Neighbours | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Sample-and-hold of (ts, vs) at grid times tg -> (values, valid)."""
    n = len(ts)
    values = np.full(len(tg), np.nan)
    if n == 0 or len(tg) == 0:
        return values, np.zeros(len(tg), bool)
    prev = near.of(ts)[0] if near is not None else np.searchsorted(ts, tg + _EPS, side="right") - 1
    ok = prev >= 0
    p = np.clip(prev, 0, n - 1)
    tp = ts[p]
    ok &= tg - tp <= max_age + _EPS
    # inside a gap (the next sample comes more than `gap` after the held one): invalid
    q = np.clip(p + 1, 0, n - 1)
    in_gap = (p + 1 < n) & (ts[q] - tp > gap + _EPS) & (tg - tp > _EPS)
    ok &= ~in_gap
    values[ok] = vs[p][ok]
    return values, ok


RESAMPLERS = {"continuous": resample_continuous, "discrete": resample_hold}


def finite_samples(ts: np.ndarray, vs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Drop samples whose value is not finite (a multiplexed signal absent from a frame, NaN floats)."""
    keep = np.isfinite(vs)
    return ts[keep], vs[keep]
