"""The training envelope: the ranges the splits cover, and which evaluation windows leave what training saw.

Quantities (physical SI, from the episodes' rows; docs/contracts.md): speed `vx` [m/s], `yaw_rate`
[rad/s], lateral acceleration `lat_accel` [m/s^2], `steer` [rad] and the longitudinal command
(`pedal` [1] or `accel` [m/s^2], whichever the episodes hold). The episodes carry no lateral
acceleration channel, so `lat_accel` is vx * yaw_rate: the centripetal part of a_y = dvy/dt + vx * yaw_rate,
which is all of it in a steady turn; the dvy/dt part would need differencing the vy estimate, whose noise
it would amplify.

Ranges per split: min, the 1st and 99th percentile, max of each quantity over the split's rows.

The envelope is the training split's [0.1th, 99.9th] percentile box per quantity; a row lies outside it when
any quantity lies outside its interval (the bounds belong to the box). A window lies outside the envelope
when more than `MAX_OUTSIDE_SHARE` (5 %, 0.5 s of a 10 s window: a sustained excursion, not a spike) of its
rows lie outside the box. Percentiles rather than min/max, so that one glitch in the training logs does not
widen the box to conditions seen for 20 ms. Not the 1st/99th: the tails are clustered in time (a hard
braking, one fast corner fill a whole window), so with five quantities the [1, 99] box called 32 % of the
default run's own training stretches (10 s, stride 5 s) "outside" and the [0.1, 99.9] box 5.9 % (test
windows: 23 % and 1.5 %). `train_share_outside` states that rate for every run, so a reader judges the
test's share against what the same rule says of the training data.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np
import pandas as pd
from numpy.typing import ArrayLike

from pipeline.channels import LONGITUDINAL, STEER, UNITS

LOW_PERCENTILE, HIGH_PERCENTILE = 0.1, 99.9  # the box (module docstring)
MAX_OUTSIDE_SHARE = 0.05  # a window is outside the envelope when more than this share of its rows leave the box
LAT_ACCEL = "lat_accel"
LAT_ACCEL_SOURCE = "vx * yaw_rate"  # no lateral acceleration channel in the episodes (module docstring)
STATS: tuple[str, ...] = ("min", "p1", "p99", "max")


def quantity_names(longitudinal: str) -> tuple[str, ...]:
    """The envelope's quantities for episodes whose longitudinal command is `longitudinal`."""
    return ("vx", "yaw_rate", LAT_ACCEL, STEER, longitudinal)


def quantity_info(longitudinal: str) -> dict[str, dict[str, str]]:
    """name -> {unit, source}: where each quantity comes from (a channel, or how it is computed)."""
    out = {q: {"unit": UNITS[q], "source": q} for q in quantity_names(longitudinal) if q != LAT_ACCEL}
    out[LAT_ACCEL] = {"unit": "m/s^2", "source": LAT_ACCEL_SOURCE}
    return {q: out[q] for q in quantity_names(longitudinal)}


def longitudinal_of(df: pd.DataFrame) -> str:
    return next(c for c in LONGITUDINAL if c in df.columns)


def quantities(df: pd.DataFrame) -> np.ndarray:
    """(N, 5) the quantities of an episodes split's rows, in `quantity_names` order."""
    return quantities_of(df["vx"], df["yaw_rate"], df[STEER], df[longitudinal_of(df)])


def quantities_of(vx: ArrayLike, yaw_rate: ArrayLike, steer: ArrayLike, longitudinal: ArrayLike) -> np.ndarray:
    """(N, 5) the quantities, in `quantity_names` order, of rows given as columns (N,) each."""
    v, r = np.asarray(vx, dtype=np.float64), np.asarray(yaw_rate, dtype=np.float64)
    return np.column_stack([v, r, v * r, np.asarray(steer, dtype=np.float64), np.asarray(longitudinal, dtype=np.float64)])


def ranges(values: np.ndarray) -> np.ndarray:
    """(N, Q) -> (Q, 4): min, 1st percentile, 99th percentile, max of each quantity (numpy's linear rule)."""
    if len(values) == 0:
        raise ValueError("no rows to take ranges of")
    p = np.percentile(values, [1.0, 99.0], axis=0)
    return np.column_stack([values.min(axis=0), p[0], p[1], values.max(axis=0)])


@dataclass(frozen=True)
class Box:
    """The training envelope: per quantity the training split's [LOW_PERCENTILE, HIGH_PERCENTILE] interval."""

    names: tuple[str, ...]
    lo: np.ndarray  # (Q,)
    hi: np.ndarray  # (Q,)

    @classmethod
    def of_training(cls, names: Sequence[str], train_values: np.ndarray) -> Box:
        lo, hi = np.percentile(train_values, [LOW_PERCENTILE, HIGH_PERCENTILE], axis=0)
        return cls(tuple(names), lo, hi)

    def outside(self, values: np.ndarray) -> np.ndarray:
        """(N, Q) -> (N, Q) True where a quantity lies outside its interval."""
        return (values < self.lo) | (values > self.hi)


@dataclass(frozen=True)
class WindowsOutside:
    """The scored windows against the envelope: per window the share of its rows outside the box."""

    share: np.ndarray  # (W,) share of the window's rows with any quantity outside the box
    share_by_quantity: np.ndarray  # (W, Q) share of its rows with that quantity outside its interval

    @property
    def outside(self) -> np.ndarray:
        """(W,) True for a window outside the envelope (more than MAX_OUTSIDE_SHARE of its rows leave the box)."""
        return self.share > MAX_OUTSIDE_SHARE


def windows_outside(box: Box, values: np.ndarray, first_rows: np.ndarray, rows: int) -> WindowsOutside:
    """values (N, Q) of a split's rows; first_rows (W,) the row of each window's step 0 in that frame; rows the
    window's row count (H_max + 1, the rows scored) -> each window's share of rows outside the box."""
    out = box.outside(values)  # (N, Q)
    idx = np.asarray(first_rows, dtype=np.int64)[:, None] + np.arange(rows)[None, :]  # (W, rows)
    per_q = out[idx]  # (W, rows, Q)
    return WindowsOutside(per_q.any(axis=2).mean(axis=1), per_q.mean(axis=1))


def stretch_starts(spans: Mapping[int, tuple[int, int]], rows: int) -> np.ndarray:
    """First rows of every stretch of `rows` rows at stride rows // 2 inside the episodes (row spans): the training
    split cut as the evaluation windows are (10 s windows overlap by half), for the rule's rate on training data."""
    step = max(1, rows // 2)
    return np.array([a + s for a, b in spans.values() for s in range(0, b - a - rows + 1, step)], dtype=np.int64)


def ranges_json(names: Sequence[str], r: np.ndarray) -> dict[str, dict[str, float]]:
    """(Q, 4) ranges -> quantity -> {min, p1, p99, max}."""
    return {q: dict(zip(STATS, (float(v) for v in r[i]))) for i, q in enumerate(names)}


def split_ranges(tables: Mapping[str, pd.DataFrame]) -> dict[str, np.ndarray]:
    """split -> (Q, 4) ranges of its rows."""
    return {s: ranges(quantities(df)) for s, df in tables.items()}
