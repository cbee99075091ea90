"""Streaming evaluation: CAN frames in, 20 ms grid rows and scored prediction windows out.

The same code as the batch path, applied incrementally:

- frames are screened and decoded with `pipeline.decode` (`screen_frames` carries its
  `ScreenState` from one chunk to the next, so out-of-order, duplicate, unknown-ID and
  error frames are rejected exactly as batch ingest rejects them);
- decoded samples go through the channel transforms and the resampling rules of batch
  ingest (`pipeline.ingest`/`pipeline.resample`) on a sliding buffer (see `GridStream`);
- every grid row goes to the `WindowScorer`, which scores each evaluation window with
  `pipeline.evaluate.score_windows` once its last row (the truth at the full horizon) has
  arrived, and aggregates with `pipeline.evaluate.aggregate`.

Chunks. Frames are cut into 20 ms steps of bus time; each `StreamEvaluator.feed_batch`
processes the steps it completed as one chunk. A receiver that keeps up (real time)
hands over a frame or two at a time, so a chunk is one step; one that is behind (as
fast as possible) hands over everything queued, so a chunk is many steps and the
per-chunk numpy overhead is paid once for all of them. Rows and errors do not depend
on the chunking (every function is the batch one on a buffer; tests check it).

Latency of the state. Linear interpolation at grid time t needs the first sample after
t, and a gap or an invalid stretch is only known once `max_age`/`gap` has passed, so the
row for t is emitted once the stream clock (the latest frame time) has passed
t + `GridStream.delay_s`. Rows are final when emitted; nothing is revised.

Prediction timing. A window is scored when its last row arrives: the Predictor
contract predicts from the recorded controls u_0 .. u_{H-1}, which a stream only has by
then. Timing (`LatencyRecorder`): per-step processing time = chunk wall time / steps
in it (screen + decode + resample + the windows scored in it); per-step latency = the
chunk's wall time for each of its steps, meaningful only under real-time pacing.
"""

from __future__ import annotations

import math
import time
from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import can
import numpy as np

from ddk.predictor import Predictor
from pipeline.channels import DT
from pipeline.evaluate import aggregate, score_windows, window_rmse

# The v2 profile features streaming implements; a profile that uses another is refused.
SUPPORTED_FEATURES: frozenset[str] = frozenset()

# ---------------------------------------------------------------- latency


def _stats_ms(a: np.ndarray) -> dict[str, float]:
    if not a.size:
        return {"p50": float("nan"), "p99": float("nan"), "max": float("nan"), "mean": float("nan")}
    a = a * 1e3
    return {"p50": float(np.percentile(a, 50)), "p99": float(np.percentile(a, 99)), "max": float(a.max()), "mean": float(a.mean())}


@dataclass
class LatencyRecorder:
    """Processing time of each chunk [s] and the number of 20 ms steps it held.

    A chunk is what the stream processed in one go: one 20 ms step when the receiver
    keeps up with the bus, several when frames of several steps were already queued
    (it fell behind, or replay runs as fast as possible). Two views:

    - per-step processing time: chunk time / steps in the chunk, one value per step;
    - per-step latency: the chunk time, one value per step of it, i.e. the wall time from
      the receiver taking the frame that closed the step off the bus to the step's rows
      being resampled and scored. It leaves out any time the frame waited in the bus
      queue before that, so it is only a latency where nothing queues: real-time pacing
      with every chunk a single step (`merged_chunks == 0`).
    """

    seconds: list[float] = field(default_factory=list)
    steps: list[int] = field(default_factory=list)

    def add(self, seconds: float, steps: int = 1) -> None:
        self.seconds.append(float(seconds))
        self.steps.append(max(int(steps), 1))

    def extend(self, other: LatencyRecorder) -> None:
        self.seconds += other.seconds
        self.steps += other.steps

    def _arrays(self) -> tuple[np.ndarray, np.ndarray]:
        # a live display reads this while the receiver thread appends: cut both to a common length
        n = min(len(self.seconds), len(self.steps))
        return np.asarray(self.seconds[:n], np.float64), np.asarray(self.steps[:n], np.int64)

    def counts(self) -> dict[str, int]:
        sec, st = self._arrays()
        return {
            "chunks": int(sec.size),
            "steps": int(st.sum()),
            "merged_chunks": int((st > 1).sum()),
            "max_steps_per_chunk": int(st.max()) if st.size else 0,
        }

    def step_time_ms(self) -> dict[str, float | int]:
        """Per-step processing time (chunk time / steps), percentiles over steps."""
        sec, st = self._arrays()
        return {**self.counts(), **_stats_ms(np.repeat(sec / np.maximum(st, 1), st))}

    def latency_ms(self) -> dict[str, float | int]:
        """Per-step latency (the chunk time for each of its steps), percentiles over steps."""
        sec, st = self._arrays()
        return {**self.counts(), **_stats_ms(np.repeat(sec, st))}

    def summary_ms(self) -> dict[str, float | int]:
        return self.step_time_ms()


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
    from pipeline.episodes import read_split, read_windows

    windows = read_windows(episodes_dir)
    df = read_split(episodes_dir, split)
    mine = df[df["log"] == log]
    t_of = {int(e): g["t"].to_numpy(np.float64) for e, g in mine.groupby("episode", sort=False)}
    sel = windows[(windows["split"] == split) & windows["episode"].isin(list(t_of))].sort_values("window")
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
    `pipeline.episodes.draw_windows` without the offsets.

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


# ---------------------------------------------------------------- the frame stream


@dataclass(frozen=True)
class StreamConfig:
    """Streaming evaluation settings (params.yaml `replay:`)."""

    chunk_frames: int = 512  # decode at the latest after this many frames even within one 20 ms step
    backjump_reset_s: float = 1.0  # a frame this far before the chunk's end starts a chunk at once


@dataclass
class StreamSnapshot:
    """What a live display shows; replaced as a whole, so a reader never sees half an update."""

    t: float = float("nan")  # grid time of the latest row [s, log clock]
    t_first: float = float("nan")  # grid time of the stream's first row (a display shows t - t_first)
    segment: int = -1
    state: np.ndarray = field(default_factory=lambda: np.full(8, np.nan))
    rows: int = 0
    frames: int = 0
    scored: int = 0  # windows scored so far (first model)
    latest: dict[str, tuple[int, float, dict[int, np.ndarray]]] = field(default_factory=dict)  # model -> (window, t0, horizon -> RMSE (6,))
    last_latency_s: float = float("nan")  # processing time of the last chunk
    last_steps: int = 0  # 20 ms steps in the last chunk


class GridStream:
    """Decoded samples in, final 20 ms grid rows out: `pipeline.ingest`'s per-epoch steps on a sliding buffer.

    Batch ingest (`ingest_log`) per epoch: grid over the active intervals of every
    required message's sample times (`resample.grid_over`), `ingest.channels_on_grid`,
    a row where every channel is valid, `resample.segments`, and each segment's yaw
    shifted to start in [-pi, pi). Here the same functions run on buffers that keep
    only the samples a new grid point can depend on (`max(max_age, gap)` back); a grid
    point is computed once it is final (`resample.final_until`: a sample at or after it
    for every source, or more than `max_age` without one). Two things need carrying
    across buffers: the heading unwrap (the buffer's unwrap differs from the log's by a
    multiple of 2 pi: aligned on the last emitted row) and the segment count.
    """

    def __init__(self, profile: Any, plan: Any, backjump: float = 1.0) -> None:
        profile.refuse_unsupported(SUPPORTED_FEATURES, "streaming (replay)")
        self.profile, self.plan, self.backjump = profile, plan, float(backjump)
        self.channels = profile.output_channels
        self.groups = profile.required_groups()
        # (channel, group, signals, max_age) for the finality test
        self._sources = []
        for name in self.channels:
            spec = profile.channels[name]
            srcs = list(spec.pairs())
            by_group: dict[str, list[str]] = {}
            for g, s in srcs:
                by_group.setdefault(g, []).append(s)
            for g, sigs in by_group.items():
                self._sources.append((name, g, tuple(sigs), float(spec.max_age)))
        self.keep_s = max(max(float(c.max_age) for c in profile.channels.values()), float(profile.gap)) + 2 * DT
        self.delay_s = max(float(c.max_age) for c in profile.channels.values())  # worst case until a row is final
        self.screen_state = None
        self.rejected: dict[str, int] = {}
        self.frames_seen = 0
        self.frames_decoded = 0
        self.gaps = 0
        self.epochs = 0
        self.segments = 0
        self.grid_points = 0
        self.valid_counts = {c: 0 for c in self.channels}
        self.reference = profile.reference
        self._epoch: int | None = None
        self._reset_epoch()

    # -- buffers of the current epoch
    def _reset_epoch(self) -> None:
        self._t: dict[str, np.ndarray] = {g: np.zeros(0) for g in self.plan_groups()}
        self._sig: dict[str, dict[str, np.ndarray]] = {g: {s: np.zeros(0) for s in sigs} for g, sigs in self._group_signals().items()}
        self._last_k: int | None = None  # last grid index computed (emitted or invalid)
        self._last_ok = False
        self._yaw_raw_last: float | None = None  # buffer-unwrapped yaw of the last row (before the shift)
        self._yaw_shift = 0.0  # subtracted from the buffer-unwrapped yaw in the current segment

    def plan_groups(self) -> list[str]:
        return list(self.groups)

    def _group_signals(self) -> dict[str, tuple[str, ...]]:
        wanted = self.profile.can_signals()
        return {g: tuple(wanted.get(g, ())) for g in self.groups}

    def _samples(self) -> dict:
        from pipeline.decode import MessageSamples

        return {g: MessageSamples(np.arange(len(self._t[g])), self._t[g], self._sig[g]) for g in self.groups}

    # -- input
    def push_frames(self, batch: Any) -> list[tuple[int, int, np.ndarray]]:
        """Screen and decode a chunk of frames (a `FrameBatch`); returns the grid rows that became final."""
        from pipeline.decode import decode_frames, screen_frames

        self.frames_seen += len(batch)
        scr = screen_frames(batch, self.plan, self.backjump, self.screen_state)
        self.screen_state = scr.state
        for r, n in scr.counts().items():
            self.rejected[r] = self.rejected.get(r, 0) + n
        acc = scr.accepted
        self.frames_decoded += int(acc.sum())
        if not acc.any():
            return []
        decoded = decode_frames(batch, self.plan, acc)
        rows_out: list[tuple[int, int, np.ndarray]] = []
        epochs = scr.epoch
        for e in np.unique(epochs[acc]):
            e = int(e)
            if self._epoch is None:
                self._epoch = e
                self.epochs = 1
            elif e != self._epoch:
                rows_out += self._advance(final_all=True)  # the epoch ended: batch grids it on its own
                self._reset_epoch()
                self._epoch = e
                self.epochs += 1
            for g in self.groups:
                ms = decoded.get(g)
                if ms is None or not len(ms.rows):
                    continue
                keep = epochs[ms.rows] == e
                if not keep.any():
                    continue
                t_new = ms.t[keep]
                if len(self._t[g]):
                    d = np.diff(np.concatenate(([self._t[g][-1]], t_new)))
                else:
                    d = np.diff(t_new)
                self.gaps += int((d > self.profile.gap + 1e-9).sum())
                self._t[g] = np.concatenate((self._t[g], t_new))
                for s in self._sig[g]:
                    self._sig[g][s] = np.concatenate((self._sig[g][s], ms.signals[s][keep]))
            if self.reference is None:
                from pipeline.ingest import first_fix

                self.reference = first_fix(self.profile, self._samples())
            rows_out += self._advance(final_all=False)
        return rows_out

    def finish(self) -> list[tuple[int, int, np.ndarray]]:
        """End of the stream: every remaining grid point is final."""
        return self._advance(final_all=True)

    # -- the grid
    def _advance(self, final_all: bool) -> list[tuple[int, int, np.ndarray]]:
        from pipeline.ingest import channels_on_grid
        from pipeline.resample import grid_over
        from pipeline.transforms import TransformContext

        all_t = np.sort(np.concatenate([self._t[g] for g in self.groups]))
        if not len(all_t):
            return []
        tg = grid_over(all_t, self.profile.gap)
        k = grid_index(tg)
        start = 0 if self._last_k is None else int(np.searchsorted(k, self._last_k, side="left"))
        # include the last computed row again (overlap) to align the heading unwrap
        tg, k = tg[start:], k[start:]
        if self._last_k is not None and (not len(k) or k[0] != self._last_k):
            overlap = False
        else:
            overlap = self._last_k is not None
        if not final_all:
            final = np.ones(len(tg), bool)
            for _, g, sigs, max_age in self._sources:
                t = self._t[g]
                ok = np.logical_and.reduce([np.isfinite(self._sig[g][s]) for s in sigs]) if len(t) else np.zeros(0, bool)
                t_last = float(t[ok][-1]) if ok.any() else -np.inf
                final &= (tg <= t_last + 1e-9) | (tg - t_last > max_age + 1e-9)
            n_final = int(np.argmin(final)) if not final.all() else len(final)
            tg, k = tg[:n_final], k[:n_final]
        if len(k) <= (1 if overlap else 0):
            return []
        ctx = TransformContext(self.reference)
        values, valid = channels_on_grid(self.profile, self._samples(), tg, ctx)
        ok = np.logical_and.reduce([valid[c] for c in self.channels])
        out: list[tuple[int, int, np.ndarray]] = []
        yaw = values["yaw"]
        i0 = 0
        if overlap:
            # the buffer's unwrap vs the one the last row was computed with: a multiple of 2 pi
            if self._yaw_raw_last is not None and np.isfinite(yaw[0]):
                self._yaw_shift += 2 * np.pi * np.round((yaw[0] - self._yaw_raw_last) / (2 * np.pi))
            i0 = 1
        self.grid_points += len(k) - i0
        for c in self.channels:
            self.valid_counts[c] += int(np.count_nonzero(valid[c][i0:]))
        table = np.column_stack([values[c] for c in self.channels])  # (n, channels): one row copy per grid point
        iyaw = self.channels.index("yaw")
        klist, oklist, yawlist = k.tolist(), ok.tolist(), yaw.tolist()
        for i in range(i0, len(klist)):
            ki, oki, yi = klist[i], oklist[i], yawlist[i]
            if oki:
                if not (self._last_ok and self._last_k == ki - 1):
                    self.segments += 1  # new segment: after an invalid run, a gap, or a new epoch
                    self._yaw_shift = 2 * np.pi * np.floor((yi + np.pi) / (2 * np.pi))
                row = table[i].copy()
                row[iyaw] = yi - self._yaw_shift
                out.append((ki, self.segments - 1, row))
            self._last_k, self._last_ok = ki, oki
            self._yaw_raw_last = yi if math.isfinite(yi) else None
        self._trim()
        return out

    def _trim(self) -> None:
        """Drop samples no future grid point can use (keeping one before the horizon as its left neighbour)."""
        if self._last_k is None:
            return
        horizon = self._last_k * DT - self.keep_s
        for g in self.groups:
            t = self._t[g]
            cut = max(int(np.searchsorted(t, horizon, side="left")) - 1, 0)
            if cut:
                self._t[g] = t[cut:]
                for s in self._sig[g]:
                    self._sig[g][s] = self._sig[g][s][cut:]


class StreamEvaluator:
    """The `FrameConsumer` of a replay: frames -> `GridStream` -> one `WindowScorer` per model.

    Frames are cut into 20 ms steps of bus time (a step closes when a frame at or
    after the next grid boundary arrives, or after `chunk_frames` frames). Every
    call of `feed_batch` processes all steps it closed as one chunk: one step when
    the receiver keeps up with the bus (real time), many when frames were queued
    (as fast as possible). The results do not depend on the chunking (`GridStream`
    applies the batch functions to whatever samples it holds; tests check stream ==
    batch for several chunkings); only the timing does (`LatencyRecorder`).
    """

    def __init__(
        self,
        profile: Any,
        plan: Any,
        scorers: dict[str, WindowScorer],
        cfg: StreamConfig = StreamConfig(),
        backjump: float = 1.0,
        on_row: Callable[[int, int, np.ndarray], None] | None = None,
    ) -> None:
        self.grid = GridStream(profile, plan, backjump)
        self.on_row = on_row  # sees every final grid row (grid index, segment, values)
        self.scorers = scorers
        self.cfg = cfg
        self.latency = LatencyRecorder()
        self.snapshot = StreamSnapshot()
        self.rows = 0
        self._buf: list[can.Message] = []
        self._closed = 0  # frames of _buf in closed steps (processed at the end of feed_batch)
        self._closed_steps = 0
        self._chunk_end = -np.inf
        self.finished = False

    def feed(self, msg: can.Message) -> None:
        self.feed_batch((msg,))

    def feed_batch(self, msgs: Sequence[can.Message]) -> None:
        """Frames in arrival order; every 20 ms step they close is processed, as one chunk."""
        buf, closed, steps, end = self._buf, self._closed, self._closed_steps, self._chunk_end
        back, cap = self.cfg.backjump_reset_s, self.cfg.chunk_frames
        for m in msgs:
            ts = m.timestamp
            if len(buf) > closed and (ts >= end or ts < end - back):
                closed, steps = len(buf), steps + 1
            if len(buf) == closed:
                end = (math.floor(ts / DT + 1e-9) + 1) * DT
            buf.append(m)
            if len(buf) - closed >= cap:
                closed, steps = len(buf), steps + 1
        self._closed, self._closed_steps, self._chunk_end = closed, steps, end
        if closed:
            self._process()

    def _process(self, final: bool = False) -> None:
        from pipeline.readers.frames import from_messages

        t0 = time.perf_counter()
        n = len(self._buf) if final else self._closed
        steps = self._closed_steps + (1 if final and n > self._closed else 0)
        chunk, self._buf = self._buf[:n], self._buf[n:]
        self._closed = self._closed_steps = 0
        rows = self.grid.push_frames(from_messages(chunk)) if chunk else []
        if final:
            rows += self.grid.finish()
        for k, seg, values in rows:
            if self.on_row is not None:
                self.on_row(k, seg, values)
            for sc in self.scorers.values():
                sc.push(k, seg, values)
        for sc in self.scorers.values():
            sc.flush()
        dt = time.perf_counter() - t0
        if steps:
            self.latency.add(dt, steps)
        self.rows += len(rows)
        snap = StreamSnapshot(frames=self.grid.frames_seen, rows=self.rows, last_latency_s=dt, last_steps=steps)
        snap.t_first = self.snapshot.t_first if rows == [] or np.isfinite(self.snapshot.t_first) else rows[0][0] * DT
        if rows:
            k, seg, values = rows[-1]
            snap.t, snap.segment, snap.state = k * DT, seg, values
        else:
            old = self.snapshot
            snap.t, snap.segment, snap.state = old.t, old.segment, old.state
        old_latest = self.snapshot.latest
        for name, sc in self.scorers.items():
            if sc.latest is None:
                continue
            prev = old_latest.get(name)
            same = prev is not None and prev[0] == sc.latest.window
            snap.latest[name] = prev if same else (sc.latest.window, sc.latest.t_start, sc.latest_rmse())  # type: ignore[assignment]
        snap.scored = next(iter(self.scorers.values())).counts.scored if self.scorers else 0
        self.snapshot = snap

    def finish(self) -> None:
        if self.finished:
            return
        self._process(final=True)
        for sc in self.scorers.values():
            sc.close()
        self.finished = True

    def summary(self) -> dict:
        g = self.grid
        return {
            "frames": {"seen": g.frames_seen, "decoded": g.frames_decoded, "rejected": dict(g.rejected)},
            "grid": {
                "rows": self.rows,
                "grid_points": g.grid_points,
                "segments": g.segments,
                "epochs": g.epochs,
                "gaps": g.gaps,
                "coverage": {c: (g.valid_counts[c] / g.grid_points if g.grid_points else 0.0) for c in g.channels},
                "state_delay_s": g.delay_s,
            },
            "windows": {name: sc.counts.to_dict() for name, sc in self.scorers.items()},
            "step_time_ms": self.latency.step_time_ms(),
        }
