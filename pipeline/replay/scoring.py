"""Scoring evaluation windows on grid rows as they arrive: the scoring half of streaming evaluation.

Every grid row goes to a `WindowScorer`, which scores each evaluation window with
`pipeline.evaluate.score_windows` once its last row (the truth at the full horizon)
has arrived, and aggregates with `pipeline.evaluate.aggregate`, as the evaluate
stage does. The rows come from `pipeline.grid.gridding` (via `pipeline.replay.stream`).
"""

from __future__ import annotations

from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ddk.predictor import Predictor
from pipeline.artifacts.episodes import EpisodesFolder
from pipeline.channels import DT
from pipeline.evaluate import aggregate, score_windows, window_rmse

# ---------------------------------------------------------------- windows


@dataclass(frozen=True)
class StreamWindow:
    """One evaluation window, located by grid index so stream and batch name the same rows."""

    window: int
    k_start: int  # grid index of step 0: t = k_start * DT
    start_row: int  # row offset of step 0 in its run (batch: in its episode)
    origin: np.ndarray | None  # (3,) absolute (xo, yo, psio); None: the window's first pose


def grid_index(t: np.ndarray | float) -> np.ndarray:
    return np.rint(np.asarray(t, dtype=np.float64) / DT).astype(np.int64)


def windows_from_episodes(episodes_dir: str | Path, split: str, log: str) -> list[StreamWindow]:
    """The stored evaluation windows of `log` (a log stem) in `split`, as the evaluate stage scores them."""
    episodes = EpisodesFolder(episodes_dir)  # checked: windows inside their episodes, contiguous finite rows
    windows = episodes.windows(split)
    df = episodes.split(split)
    mine = df[df["log"] == log]
    t_of = {int(e): g["t"].to_numpy(np.float64) for e, g in mine.groupby("episode", sort=False)}
    sel = windows[windows["episode"].isin(list(t_of))].sort_values("window")
    out = []
    for wid, ep, start, xo, yo, psio in sel[["window", "episode", "start", "xo", "yo", "psio"]].itertuples(index=False):
        out.append(StreamWindow(int(wid), int(grid_index(t_of[int(ep)][int(start)])), int(start), np.array([xo, yo, psio], dtype=np.float64)))
    return out


# ---------------------------------------------------------------- scoring rows


@dataclass
class ScoredWindow:
    window: int
    t_start: float
    errors: np.ndarray  # (H+1, 6) predicted - true, vehicle frame


@dataclass
class WindowCounts:
    scored: int = 0
    insufficient_history: int = 0  # start row < c - 1: the evaluate stage skips these too
    not_contiguous: int = 0  # a stored window whose rows the stream did not deliver in one run
    incomplete: int = 0  # still open when the stream ended (or was interrupted)

    def to_dict(self) -> dict[str, int]:
        return dict(vars(self))


class WindowScorer:
    """Grid rows in; each window scored with `score_windows` once its truth has arrived.

    Two sources of windows: a fixed list (`windows`, e.g. `windows_from_episodes`), or,
    with `windows=None`, every `stride` rows of each run from `first_row` on with the
    window's first pose as origin (zero offsets) — the same rule as
    `pipeline.episodes.stage.draw_windows` without the offsets.

    `push` takes the rows; a window whose last row arrived is cut out then and scored
    at the next `flush` (the evaluator flushes after every chunk), all windows due in
    one call: a chunk of many steps scores its windows as one batch, as the evaluate
    stage does (a batch only changes float rounding inside a model).
    `min_start_row`: windows starting earlier in their run are skipped (counted as
    insufficient history), whatever this model's history: the evaluate stage skips
    windows by the longest history of all models it scores, so a replay of several
    models passes that here to score the same windows.
    """

    def __init__(
        self,
        predictor: Predictor,
        horizons: Sequence[int],
        n_controls: int = 2,
        windows: Sequence[StreamWindow] | None = None,
        stride: int = 250,
        first_row: int = 4,
        *,
        subsystem: bool = False,
        min_start_row: int = 0,
        batch_size: int = 64,
    ) -> None:
        self.predictor = predictor
        self.subsystem = bool(subsystem)
        self.horizons = tuple(sorted(int(h) for h in horizons))
        self.hmax = self.horizons[-1]
        self.need = int(predictor.history) - 1
        self.min_start = max(self.need, int(min_start_row))
        self.n = n_controls
        self.stride, self.first_row = int(stride), int(first_row)
        self.batch_size = max(int(batch_size), 1)
        self.fixed = windows is not None
        self._pending: dict[int, list[StreamWindow]] = {}
        self._due: list[tuple[StreamWindow, np.ndarray]] = []  # (window, its rows: history + H + 1)
        self.counts = WindowCounts()
        if windows is not None:
            for w in windows:
                if w.start_row < self.min_start:
                    self.counts.insufficient_history += 1
                    continue
                self._pending.setdefault(w.k_start + self.hmax, []).append(w)
        self._rows: deque[np.ndarray] = deque(maxlen=max(self.need, first_row) + self.hmax + 1)
        self._run_start_k: int | None = None
        self._last_k: int | None = None
        self._last_seg: int | None = None
        self._next_id = 0
        self.scored: list[ScoredWindow] = []
        self.latest: ScoredWindow | None = None

    @property
    def next_id(self) -> int:
        """The id the next self-made window gets (windows are numbered 0, 1, ... per scorer)."""
        return self._next_id

    def push(self, k: int, segment: int, values: np.ndarray) -> int:
        """One grid row (k: grid index; values: STATE then the controls). Returns windows now due (see `flush`)."""
        if self._last_k is None or k != self._last_k + 1 or segment != self._last_seg:
            self._rows.clear()
            self._run_start_k = k
        self._last_k, self._last_seg = k, segment
        self._rows.append(np.asarray(values, dtype=np.float64))
        assert self._run_start_k is not None
        row = k - self._run_start_k
        if not self.fixed and row >= self.first_row and (row - self.first_row) % self.stride == 0:
            w = StreamWindow(self._next_id, k, row, None)
            self._next_id += 1
            if row < self.min_start:
                self.counts.insufficient_history += 1
            else:
                self._pending.setdefault(k + self.hmax, []).append(w)
        done = 0
        for w in self._pending.pop(k, []):
            if w.k_start - self.need < self._run_start_k:
                if self.fixed:
                    self.counts.not_contiguous += 1
                continue  # a self-made window always fits; a stored one must match the batch run
            n = self.hmax + 1 + self.need
            self._due.append((w, np.asarray([self._rows[i] for i in range(len(self._rows) - n, len(self._rows))])))
            done += 1
        return done

    def flush(self) -> int:
        """Score every window due, in batches of `batch_size`; returns how many."""
        due, self._due = self._due, []
        for a in range(0, len(due), self.batch_size):
            part = due[a : a + self.batch_size]
            spans = np.stack([sp for _, sp in part])  # (B, need + H + 1, 6 + n)
            hist, win = spans[:, : self.need, :6], spans[:, self.need :]
            true, u = win[:, :, :6], win[:, :-1, 6 : 6 + self.n]
            origins = np.stack([win[i, 0, :3] if w.origin is None else w.origin for i, (w, _) in enumerate(part)])
            err = score_windows(true, u, origins, self.predictor, hist if self.need else None, self.subsystem)
            for (w, _), e in zip(part, err):
                sw = ScoredWindow(w.window, w.k_start * DT, e)
                self.scored.append(sw)
                self.latest = sw
                self.counts.scored += 1
        return len(due)

    def close(self) -> None:
        self.flush()
        self.counts.incomplete += sum(len(v) for v in self._pending.values())
        self._pending.clear()

    def errors(self) -> np.ndarray:
        """(W, H+1, 6) errors of the scored windows, in window order."""
        if not self.scored:
            return np.zeros((0, self.hmax + 1, 6))
        order = sorted(self.scored, key=lambda s: s.window)
        return np.stack([s.errors for s in order])

    def metrics(self) -> dict | None:
        """`pipeline.evaluate.aggregate` of the scored windows (None when none was scored)."""
        e = self.errors()
        return aggregate(e, self.horizons) if len(e) else None

    def latest_rmse(self) -> dict[int, np.ndarray] | None:
        if self.latest is None:
            return None
        return {h: window_rmse(self.latest.errors[None], h)[0] for h in self.horizons}
