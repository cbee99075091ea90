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

from dataclasses import dataclass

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
    """What resampling at one set of grid times needs of a sample series' times alone (`_neighbours`, and the
    interpolation's weights and validity), worked out once per distinct series: the channels of one message
    resample samples at the same times (equal arrays, not the same objects)."""

    def __init__(self, tg: np.ndarray) -> None:
        self.tg = tg
        self._seen: dict[tuple[int, float, float], list[tuple[np.ndarray, dict]]] = {}

    def _entry(self, ts: np.ndarray) -> dict:
        key = (len(ts), float(ts[0]), float(ts[-1])) if len(ts) else (0, 0.0, 0.0)
        same = self._seen.setdefault(key, [])
        for t, entry in same:
            if t is ts or np.array_equal(t, ts):  # equal times (finite): the same answers
                return entry
        entry = {}
        same.append((ts, entry))
        return entry

    def of(self, ts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        entry = self._entry(ts)
        if "near" not in entry:
            entry["near"] = _neighbours(ts, self.tg)
        return entry["near"]

    def linear(self, ts: np.ndarray, max_age: float, gap: float) -> _Linear:
        entry = self._entry(ts)
        if (max_age, gap) not in entry:
            entry[max_age, gap] = _Linear.of(ts, self.tg, max_age, gap, self.of(ts))
        return entry[max_age, gap]


@dataclass(frozen=True)
class _Linear:
    """Linear interpolation of samples at times ts on the grid tg, all but the values: the neighbours p, q, the
    weight w of q, where the sample at p is taken as it is (`hit`), and which grid points are valid."""

    p: np.ndarray
    q: np.ndarray
    w: np.ndarray
    hit: np.ndarray
    ok: np.ndarray

    @classmethod
    def of(cls, ts: np.ndarray, tg: np.ndarray, max_age: float, gap: float, near: tuple[np.ndarray, np.ndarray]) -> _Linear:
        n = len(ts)
        prev, nxt = near
        ok = (prev >= 0) & (nxt < n)
        p, q = np.clip(prev, 0, n - 1), np.clip(nxt, 0, n - 1)
        tp, tq = ts[p], ts[q]
        exact = ok & (q <= p)  # a sample sits on the grid point
        ok &= (tg - tp <= max_age + _EPS) & (tq - tg <= max_age + _EPS)
        ok &= exact | (tq - tp <= gap + _EPS)
        den = tq - tp
        w = np.divide(tg - tp, den, out=np.zeros(len(tg)), where=den > 0)
        # on an exact hit use that sample (the last of equal times)
        return cls(p, q, w, exact | (den <= 0), ok)


def resample_continuous(
    ts: np.ndarray, vs: np.ndarray, tg: np.ndarray, max_age: float, gap: float, near: Neighbours | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Linear interpolation of samples (ts, vs) at grid times tg -> (values, valid).

    ts must be non-decreasing and vs finite (drop NaN samples first: `finite_samples`).
    `near`: what the samples' times give on the grid, shared with other series at the times tg.
    """
    n = len(ts)
    values = np.full(len(tg), np.nan)
    if n == 0 or len(tg) == 0:
        return values, np.zeros(len(tg), bool)
    lin = near.linear(ts, max_age, gap) if near is not None else _Linear.of(ts, tg, max_age, gap, _neighbours(ts, tg))
    vp = vs[lin.p]
    v = np.where(lin.hit, vp, vp + lin.w * (vs[lin.q] - vp))
    values[lin.ok] = v[lin.ok]
    return values, lin.ok.copy()  # (a copy: the shared mask stays as it is whatever the caller does with it)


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
