"""The training envelope: the ranges the splits cover, and which evaluation windows leave what training saw.

Quantities (physical SI, from the episodes' rows; docs/contracts.md): speed `vx` [m/s], `yaw_rate`
[rad/s], lateral acceleration `lat_accel` [m/s^2], `steer` [rad] and the longitudinal command
(`pedal` [1] or `accel` [m/s^2], whichever the episodes hold). The episodes carry no lateral
acceleration channel, so `lat_accel` is vx * yaw_rate: the centripetal part of a_y = dvy/dt + vx * yaw_rate,
which is all of it in a steady turn; the dvy/dt part would need differencing the vy estimate, whose noise
it would amplify.

Ranges per split: min, the 1st and 99th percentile, max of each quantity over the split's rows.

The envelope is the training split's [1st, 99th] percentile box per quantity. Percentiles rather than
min/max because one spike in the training logs (a sensor glitch, one kerb strike) would otherwise widen the
box to conditions the model saw for 20 ms; the 1 % tails are the conditions it saw too rarely to learn.
A row lies outside the box when any quantity lies outside its interval (the bounds belong to the box).

A window lies outside the envelope when more than `MAX_OUTSIDE_SHARE` (5 %) of its rows lie outside the
box. The training split itself has up to 2 % of its rows beyond the two tails of each quantity, so a
window drawn from the training's conditions sits near that; 5 % of a 10 s window is 0.5 s, a sustained
excursion (a corner taken faster than any in training) rather than the tails every split has. A single
threshold over all quantities keeps the rule one number a reader can check against the ranges table.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np
import pandas as pd

from pipeline.channels import LONGITUDINAL, STEER, UNITS

LOW_PERCENTILE, HIGH_PERCENTILE = 1.0, 99.0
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
    vx = df["vx"].to_numpy(np.float64)
    r = df["yaw_rate"].to_numpy(np.float64)
    return np.column_stack([vx, r, vx * r, df[STEER].to_numpy(np.float64), df[longitudinal_of(df)].to_numpy(np.float64)])


def ranges(values: np.ndarray) -> np.ndarray:
    """(N, Q) -> (Q, 4): min, 1st percentile, 99th percentile, max of each quantity (numpy's linear rule)."""
    if len(values) == 0:
        raise ValueError("no rows to take ranges of")
    p = np.percentile(values, [LOW_PERCENTILE, HIGH_PERCENTILE], axis=0)
    return np.column_stack([values.min(axis=0), p[0], p[1], values.max(axis=0)])


@dataclass(frozen=True)
class Box:
    """The training envelope: per quantity the training split's [1st, 99th] percentile interval."""

    names: tuple[str, ...]
    lo: np.ndarray  # (Q,)
    hi: np.ndarray  # (Q,)

    @classmethod
    def of_training(cls, names: Sequence[str], train_ranges: np.ndarray) -> Box:
        return cls(tuple(names), train_ranges[:, 1].copy(), train_ranges[:, 2].copy())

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


def ranges_json(names: Sequence[str], r: np.ndarray) -> dict[str, dict[str, float]]:
    """(Q, 4) ranges -> quantity -> {min, p1, p99, max}."""
    return {q: dict(zip(STATS, (float(v) for v in r[i]))) for i, q in enumerate(names)}


def split_ranges(tables: Mapping[str, pd.DataFrame]) -> dict[str, np.ndarray]:
    """split -> (Q, 4) ranges of its rows."""
    return {s: ranges(quantities(df)) for s, df in tables.items()}
