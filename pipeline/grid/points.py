"""Grid points and rows: which 20 ms grid points consecutive sample times open (`candidates`), the final rows
(`GridRows`), and the growing sample buffers (`Series`) of `pipeline.grid.gridding`."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from pipeline.channels import DT

_EPS = 1e-9  # [s] as in pipeline.grid.resample


@dataclass(frozen=True)
class GridRows:
    """Final rows: grid index k (t = k * DT), segment, and the channel values (row, channel)."""

    k: np.ndarray  # (n,) int64
    segment: np.ndarray  # (n,) int32
    values: np.ndarray  # (n, C) float64, columns in `VehicleProfile.output_channels` order

    @property
    def t(self) -> np.ndarray:
        return self.k.astype(np.float64) * DT

    def __len__(self) -> int:
        return int(self.k.shape[0])

    @staticmethod
    def empty(n_channels: int) -> GridRows:
        return GridRows(np.zeros(0, np.int64), np.zeros(0, np.int32), np.zeros((0, n_channels)))

    @staticmethod
    def concat(parts: list[GridRows], n_channels: int) -> GridRows:
        parts = [p for p in parts if len(p)]
        if not parts:
            return GridRows.empty(n_channels)
        return GridRows(np.concatenate([p.k for p in parts]), np.concatenate([p.segment for p in parts]), np.concatenate([p.values for p in parts]))

    def rows(self) -> list[tuple[int, int, np.ndarray]]:
        """(k, segment, values) per row, for a consumer that takes rows one by one."""
        return list(zip(self.k.tolist(), self.segment.tolist(), self.values))


def candidates(times: np.ndarray, first: bool, gap: float, reach: float, dt: float = DT) -> np.ndarray:
    """Grid indices k (sorted, unique) that the consecutive sample times `times` open.

    Each pair (a, b) of consecutive times at most `gap` apart opens the k with
    k * dt in [a, b] that are within `reach` of a or b; a pair further apart opens
    only b itself (the first time of a new run). `first`: times[0] opens itself too
    (the first sample of an epoch). A caller continuing a series passes its last
    time as times[0] with first=False, so the points are the same whatever the chunks.
    """
    t = np.asarray(times, np.float64)
    lo: list[np.ndarray] = []
    hi: list[np.ndarray] = []
    if first and len(t):
        lo.append(np.ceil(t[:1] / dt - 1e-6))
        hi.append(np.floor(t[:1] / dt + 1e-6))
    if len(t) > 1:
        a, b = t[:-1], t[1:]
        d = b - a
        run = d <= gap + _EPS
        near = d <= 2 * reach + _EPS
        k_a, k_b = np.ceil(a / dt - 1e-6), np.floor(b / dt + 1e-6)
        k_b_lo = np.ceil(b / dt - 1e-6)
        # lone b (a new run), whole pair, or the two ends of a long pair
        lo.append(np.where(run, k_a, k_b_lo))
        hi.append(np.where(run & near, k_b, np.where(run, np.floor((a + reach) / dt + 1e-6), k_b)))
        far = run & ~near
        lo.append(np.ceil((b[far] - reach) / dt - 1e-6))
        hi.append(k_b[far])
    if not lo:
        return np.zeros(0, np.int64)
    lo_a, hi_a = np.concatenate(lo).astype(np.int64), np.concatenate(hi).astype(np.int64)
    n = np.maximum(hi_a - lo_a + 1, 0)
    total = int(n.sum())
    if not total:
        return np.zeros(0, np.int64)
    some = n > 0
    lo_a, hi_a = lo_a[some], hi_a[some]
    k0, k1 = int(lo_a.min()), int(hi_a.max())
    if k1 - k0 <= 4 * total + 1024:
        # the union of the intervals [lo, hi] as a coverage count over k0..k1 (+1 where one opens, -1 after it
        # closes): linear in the points, where sorting every interval's points (np.unique) was most of gridding's
        # time; a chunk that spans a long hole (points few, range long) takes the sort below instead
        width = k1 - k0 + 2
        cover = np.cumsum(np.bincount(lo_a - k0, minlength=width) - np.bincount(hi_a + 1 - k0, minlength=width))
        return np.flatnonzero(cover[:-1] > 0) + k0
    n = n[some]
    start = np.repeat(lo_a, n)
    offs = np.arange(int(n.sum())) - np.repeat(np.cumsum(n) - n, n)
    return np.unique(start + offs)


class Series:
    """A growing, time-sorted buffer of (t, v) samples."""

    __slots__ = ("t", "v")

    def __init__(self) -> None:
        self.t = np.zeros(0)
        self.v = np.zeros(0)

    def add(self, t: np.ndarray, v: np.ndarray) -> None:
        if len(t):
            self.t = np.concatenate((self.t, t))
            self.v = np.concatenate((self.v, v))

    def trim(self, before: float) -> None:
        """Drop samples before `before`, keeping one as the left neighbour."""
        cut = max(int(np.searchsorted(self.t, before, side="left")) - 1, 0)
        if cut:
            self.t, self.v = self.t[cut:], self.v[cut:]

    @property
    def last(self) -> float:
        return float(self.t[-1]) if len(self.t) else -math.inf
