"""The one validity rule for episodes and evaluation windows, shared by every consumer (train, baselines,
evaluate, replay, track) and checked by the episodes writer before it writes.

Episodes: the rows of one episode are contiguous in the file, time-ordered and one
20 ms grid step apart (no hole, no repeated or unordered row), and every state and
control value is finite. Windows: each lies inside its episode (start >= 0,
start + length <= the episode's rows, at least two rows), its episode is in the
split it names, and its origin is finite.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np
import pandas as pd

from pipeline.channels import DT
from pipeline.errors import InputError

# Grid times are multiples of 20 ms of absolute float64 timestamps; 1e-4 s is far above
# their rounding error and far below a missing step.
DT_TOL = 1e-4


def episode_spans(df: pd.DataFrame, path: str | Path, values: Sequence[str]) -> dict[int, tuple[int, int]]:
    """Check the episode rule on a split's rows; returns episode id -> (first row, end row) in the frame."""
    n = len(df)
    if n == 0:
        return {}
    ep = df["episode"].to_numpy()
    starts = np.concatenate([[0], np.flatnonzero(ep[1:] != ep[:-1]) + 1])
    ends = np.concatenate([starts[1:], [n]])
    ids = ep[starts]
    uniq, counts = np.unique(ids, return_counts=True)
    if (counts > 1).any():
        e = int(uniq[np.argmax(counts > 1)])
        raise InputError(path, f"episode {e}: its rows are not contiguous (it appears in {int(counts[counts > 1][0])} separate blocks)")
    t = df["t"].to_numpy(np.float64)
    if not np.isfinite(t).all():
        i = int(np.flatnonzero(~np.isfinite(t))[0])
        raise InputError(path, f"episode {int(ep[i])}: non-finite time at row {i}")
    step = np.diff(t)
    same = ep[1:] == ep[:-1]
    bad = same & (np.abs(step - DT) > DT_TOL)
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise InputError(
            path,
            f"episode {int(ep[i])}: rows {i} and {i + 1} are {step[i] * 1000:.4g} ms apart, not one {DT * 1000:.0f} ms step "
            "(a hole in the data, or rows out of order)",
        )
    arr = df[list(values)].to_numpy(np.float64)
    finite = np.isfinite(arr)
    if not finite.all():
        i, j = (int(x[0]) for x in np.nonzero(~finite))
        raise InputError(path, f"episode {int(ep[i])}: non-finite {values[j]} at row {i} (episodes hold finite values only)")
    return {int(e): (int(a), int(b)) for e, a, b in zip(ids, starts, ends)}


def check_windows(windows: pd.DataFrame, spans: Mapping[int, tuple[int, int]], path: str | Path, split: str) -> None:
    """Check the window rule for the windows of one split against that split's episode spans."""
    if windows.empty:
        return
    ids = windows["window"].to_numpy()
    eps = windows["episode"].to_numpy()
    known = np.array([int(e) in spans for e in eps])
    if not known.all():
        i = int(np.flatnonzero(~known)[0])
        raise InputError(path, f"window {int(ids[i])}: episode {int(eps[i])} is not in {split}.parquet")
    start = windows["start"].to_numpy(np.int64)
    length = windows["length"].to_numpy(np.int64)
    rows = np.array([spans[int(e)][1] - spans[int(e)][0] for e in eps])
    bad = (start < 0) | (length < 2) | (start + length > rows)
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise InputError(
            path,
            f"window {int(ids[i])} (start {int(start[i])}, {int(length[i])} rows) does not lie inside episode {int(eps[i])} "
            f"of {split}.parquet ({int(rows[i])} rows)",
        )
    origin = windows[["xo", "yo", "psio"]].to_numpy(np.float64)
    if not np.isfinite(origin).all():
        i = int(np.flatnonzero(~np.isfinite(origin).all(axis=1))[0])
        raise InputError(path, f"window {int(ids[i])}: non-finite origin")
