"""Samples at irregular times -> values on the 20 ms grid, with validity.

Rules (docs/contracts.md): `continuous` channels interpolate linearly between
the samples either side of a grid point, `discrete` ones hold the last sample;
a grid point is invalid for a channel when a sample it would use is older than
`max_age`, or when it lies inside a gap (two consecutive samples more than
`gap` apart): values are never interpolated across a gap. Invalid runs split
segments.

Every function is pure over sorted sample arrays, so a streaming caller can run
the same code on a growing buffer: a grid point's value and validity depend
only on the samples at most `max(max_age, gap)` either side of it, and are
final once `is_final` says so (see `final_until`).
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


def active_intervals(t: np.ndarray, gap: float) -> list[tuple[float, float]]:
    """Maximal intervals of sorted times `t` whose consecutive times are at most `gap` apart.

    Outside them every message is silent for longer than `gap`, so no grid point
    there can be valid; building the grid only inside keeps a stray timestamp far
    in the future from creating millions of empty grid points.
    """
    if len(t) == 0:
        return []
    breaks = np.flatnonzero(np.diff(t) > gap + _EPS)
    starts = np.concatenate(([0], breaks + 1))
    stops = np.concatenate((breaks, [len(t) - 1]))
    return [(float(t[a]), float(t[b])) for a, b in zip(starts, stops)]


def grid_over(t: np.ndarray, gap: float, dt: float = DT) -> np.ndarray:
    """The grid restricted to the active intervals of `t`."""
    parts = [grid(a, b, dt) for a, b in active_intervals(t, gap)]
    return np.concatenate(parts) if parts else np.zeros(0)


def _neighbours(ts: np.ndarray, tg: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    # prev: last sample at or before tg; nxt: first sample at or after tg (same one on an exact hit)
    prev = np.searchsorted(ts, tg + _EPS, side="right") - 1
    nxt = np.searchsorted(ts, tg - _EPS, side="left")
    return prev, nxt


def resample_continuous(ts: np.ndarray, vs: np.ndarray, tg: np.ndarray, max_age: float, gap: float) -> tuple[np.ndarray, np.ndarray]:
    """Linear interpolation of samples (ts, vs) at grid times tg -> (values, valid).

    ts must be non-decreasing and vs finite (drop NaN samples first: `finite_samples`).
    """
    n = len(ts)
    values = np.full(len(tg), np.nan)
    if n == 0 or len(tg) == 0:
        return values, np.zeros(len(tg), bool)
    prev, nxt = _neighbours(ts, tg)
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


def resample_hold(ts: np.ndarray, vs: np.ndarray, tg: np.ndarray, max_age: float, gap: float) -> tuple[np.ndarray, np.ndarray]:
    """Sample-and-hold of (ts, vs) at grid times tg -> (values, valid)."""
    n = len(ts)
    values = np.full(len(tg), np.nan)
    if n == 0 or len(tg) == 0:
        return values, np.zeros(len(tg), bool)
    prev = np.searchsorted(ts, tg + _EPS, side="right") - 1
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


def final_until(t_last: float) -> float:
    """Grid points at or before this time are final, given a channel's samples up to `t_last`.

    Samples arrive in time order (screening rejects the rest), so once a sample at
    or after a grid point tg is in the buffer, both neighbours of tg are fixed, and
    so is the gap test of a held value. Points after `t_last` wait for the next
    sample; a point more than `max_age` after `t_last` is invalid whatever comes.
    """
    return float(t_last)


def segments(valid: np.ndarray, breaks: np.ndarray | None = None) -> np.ndarray:
    """Segment id (0, 1, ...) of each valid grid point, -1 where invalid.

    A new segment starts after every invalid run and at every index in `breaks`
    (e.g. the first grid point of a new epoch or active interval).
    """
    valid = np.asarray(valid, bool)
    n = len(valid)
    start = valid.copy()
    start[1:] &= ~valid[:-1]
    if breaks is not None and len(breaks):
        b = np.asarray(breaks, np.int64)
        b = b[(b >= 0) & (b < n)]
        start[b] = valid[b]
    seg = np.cumsum(start) - 1
    return np.where(valid, seg, -1).astype(np.int32)


def segment_starts_unwrapped(yaw: np.ndarray, seg: np.ndarray) -> np.ndarray:
    """Shift each segment's yaw by a multiple of 2*pi so that it starts in [-pi, pi).

    The heading is unwrapped over the whole log; this makes each segment's level
    independent of what happened before it (contract: unwrapped within a segment).
    """
    out = yaw.copy()
    for s in np.unique(seg[seg >= 0]):
        idx = np.flatnonzero(seg == s)
        k = np.floor((yaw[idx[0]] + np.pi) / (2 * np.pi))
        out[idx] = yaw[idx] - 2 * np.pi * k
    return out
