"""Streaming evaluation: CAN frames in, 20 ms grid rows and scored prediction windows out.

The batch code, applied incrementally:

- `GridStream` is `pipeline.grid.gridding.CanGridder`, the gridding batch ingest runs:
  frames are screened and decoded with `pipeline.decode.messages` (bus, direction, extended
  ID, checksum and counter rules of the profile; the `ScreenState` carries from one
  chunk to the next) and gridded by `pipeline.grid.gridding.Gridder`, which emits each
  row once it is final. Rows do not depend on the chunking, so a stream equals batch;
- every grid row goes to the `WindowScorer`s (`pipeline.replay.scoring`).

Chunks. Frames are cut into 20 ms steps of bus time; each `StreamEvaluator.feed_batch`
processes the steps it completed as one chunk. A receiver that keeps up (real time)
hands over a frame or two at a time, so a chunk is one step; one that is behind (as
fast as possible) hands over everything queued, so a chunk is many steps and the
per-chunk numpy overhead is paid once for all of them.

Latency of the state. Linear interpolation at grid time t needs the first sample after
t, and a gap or an invalid stretch is only known once `max_age`/`gap` has passed, so the
row for t is emitted once the stream clock (the latest frame time) has passed
t + `GridStream.delay_s` at the latest. Rows are final when emitted; nothing is revised.

Prediction timing. A window is scored when its last row arrives: the Predictor
contract predicts from the recorded controls u_0 .. u_{H-1}, which a stream only has by
then. Timing (`LatencyRecorder`): per-step processing time = chunk wall time / steps
in it (screen + decode + grid + the windows scored in it); per-step latency = the
chunk's wall time for each of its steps, meaningful only under real-time pacing.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field

import can
import numpy as np

from pipeline.channels import DT
from pipeline.decode.messages import MessageSamples
from pipeline.decode.plan import DecodePlan
from pipeline.errors import ProfileError
from pipeline.grid.gridding import CanGridder
from pipeline.profile.resolved import VehicleProfile
from pipeline.readers.frames import FrameBatch, from_messages
from pipeline.replay.scoring import ScoredWindow, StreamWindow, WindowCounts, WindowScorer, grid_index, windows_from_episodes

__all__ = [
    "SUPPORTED_FEATURES",
    "GridStream",
    "LatencyRecorder",
    "ScoredWindow",
    "StreamEvaluator",
    "StreamSnapshot",
    "StreamWindow",
    "WindowCounts",
    "WindowScorer",
    "grid_index",
    "windows_from_episodes",
]

# The v2 profile features streaming implements; a profile that uses another is refused.
# (position_lever_arm: the Gridder, shared with batch ingest, applies it.)
SUPPORTED_FEATURES: frozenset[str] = frozenset({"buses", "transmitted", "checksum", "counter", "time_zone", "position_lever_arm"})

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


# ---------------------------------------------------------------- the frame stream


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


class GridStream(CanGridder):
    """Frames in, final grid rows out: batch ingest's `CanGridder`, with the counts a replay summary shows.

    A profile with table sources (an INS export beside the CAN log) streams with
    `tables`: each source's samples already on the CAN clock (`pipeline.ingest.stage.table_feed`
    with the offsets batch ingest reported); they are gridded with the frames as batch
    ingest grids them, so the stream's rows still equal the batch rows.
    """

    def __init__(self, profile: VehicleProfile, plan: DecodePlan, backjump: float = 1.0, tables: Mapping[str, MessageSamples] | None = None) -> None:
        wanted = [s.name for s in profile.sources_of("table")] if len(profile.sources) > 1 else []
        missing = [n for n in wanted if n not in (tables or {})]
        if missing:
            raise ProfileError(
                profile.path,
                f"has table sources ({', '.join(missing)}): a stream needs their samples on the CAN clock (tables=, see pipeline.ingest.stage.table_feed)",
            )
        profile.refuse_unsupported(SUPPORTED_FEATURES | ({"several_sources", "clock_offset"} if wanted else set()), "streaming (replay)")
        super().__init__(profile, plan, backjump, tables={n: tables[n] for n in wanted} if wanted and tables else None)
        self.channels = profile.output_channels
        # worst case until a row is final: the largest max_age (a hold channel waits for its next sample)
        self.delay_s = max(float(c.max_age) for c in profile.channels.values())

    def push_frames(self, batch: FrameBatch) -> list[tuple[int, int, np.ndarray]]:
        """Screen, decode and grid a chunk of frames; returns the grid rows that became final."""
        return self.push(batch).rows()

    def finish_rows(self) -> list[tuple[int, int, np.ndarray]]:
        """End of the stream: every remaining grid point is final."""
        return self.finish().rows()

    @property
    def frames_seen(self) -> int:
        return self.frames_read

    @property
    def gaps(self) -> int:
        return self.grid.stats.gaps

    @property
    def segments(self) -> int:
        return self.grid.stats.segments

    @property
    def grid_points(self) -> int:
        return self.grid.stats.grid_points

    @property
    def valid_counts(self) -> dict[str, int]:
        return self.grid.stats.valid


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
        profile: VehicleProfile,
        plan: DecodePlan,
        scorers: dict[str, WindowScorer],
        chunk_frames: int = 512,
        backjump: float = 1.0,
        on_row: Callable[[int, int, np.ndarray], None] | None = None,
        tables: Mapping[str, MessageSamples] | None = None,
    ) -> None:
        self.grid = GridStream(profile, plan, backjump, tables)
        self.on_row = on_row  # sees every final grid row (grid index, segment, values)
        self.scorers = scorers
        self.chunk_frames, self.backjump = chunk_frames, backjump  # a chunk closes after chunk_frames frames or at a jump back of backjump [s]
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
        back, cap = self.backjump, self.chunk_frames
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
        t0 = time.perf_counter()
        n = len(self._buf) if final else self._closed
        steps = self._closed_steps + (1 if final and n > self._closed else 0)
        chunk, self._buf = self._buf[:n], self._buf[n:]
        self._closed = self._closed_steps = 0
        rows = self.grid.push_frames(from_messages(chunk)) if chunk else []
        if final:
            rows += self.grid.finish_rows()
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
            if prev is not None and prev[0] == sc.latest.window:
                snap.latest[name] = prev
            else:
                rmse = sc.latest_rmse()
                assert rmse is not None  # None only without a latest window
                snap.latest[name] = (sc.latest.window, sc.latest.t_start, rmse)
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
            "frames": {
                "seen": g.frames_seen,
                "decoded": g.frames_decoded,
                "rejected": dict(g.rejected),
                "warnings": dict(g.warnings),
                "rejected_by_message": {m: dict(v) for m, v in sorted(g.by_message.items())},
            },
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
