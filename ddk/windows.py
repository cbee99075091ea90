"""Training windows: p + c consecutive steps of an episode, moved into a fresh vehicle frame, normalised.

The frame origin of each window is its step-0 pose (the last of its c history
frames: the current state, as in control) plus uniform offsets in
[-dx, dx] x [-dy, dy] x [-dpsi, dpsi], drawn anew every time a window is drawn
(paper Sec. V-A), from the caller's seeded generator.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from ddk.config import FrameOffsets
from ddk.frames import to_vehicle_frame
from ddk.koopman import scored_steps
from ddk.normalise import Normalisation


@dataclass(frozen=True)
class Batch:
    # (B, c + p, m) normalised, float32, row c - 1 is step 0 (`sample`, `fixed`); or, from
    # `sample_scored` / `fixed_scored`, (B, head + p / stride + 1, c, m): the c-frame stack at every scored step
    states: np.ndarray
    controls: np.ndarray  # (B, p, n) normalised u_0 .. u_{p-1}, float32


class WindowSampler:
    """Uniform over every window start in every episode long enough to hold one."""

    def __init__(
        self,
        episodes: Sequence[tuple[np.ndarray, np.ndarray]],
        history: int,
        horizon: int,
        normalisation: Normalisation,
        offsets: FrameOffsets = FrameOffsets(),
        vehicle_frame: bool = True,
    ) -> None:
        self.c, self.p = history, horizon
        self.length = history + horizon
        self.normalisation, self.offsets, self.vehicle_frame = normalisation, offsets, vehicle_frame
        states, controls, starts = [], [], []
        row = 0
        self.episodes_short = 0
        for i, (s, u) in enumerate(episodes):
            s, u = np.asarray(s, dtype=np.float64), np.asarray(u, dtype=np.float64)
            if s.ndim != 2 or s.shape[1] != normalisation.m or u.shape != (s.shape[0], normalisation.n):
                raise ValueError(f"episode {i}: states {s.shape} / controls {u.shape} do not fit m={normalisation.m}, n={normalisation.n}")
            if not (np.isfinite(s).all() and np.isfinite(u).all()):
                raise ValueError(f"episode {i}: non-finite values")
            T = s.shape[0]
            if T < self.length:
                self.episodes_short += 1  # too short for one window; counted, not silently lost
                continue
            states.append(s)
            controls.append(u)
            starts.append(row + np.arange(T - self.length + 1))
            row += T
        if not starts:
            raise ValueError(f"no episode holds a window of {self.length} steps")
        self._states = np.concatenate(states)
        # Controls are not moved by the frame change: normalised and cast once here instead of per
        # batch (elementwise, so each row is bit for bit what normalising the gathered rows gives).
        self._controls_norm = normalisation.normalise_control(np.concatenate(controls)).astype(np.float32)
        self._starts = np.concatenate(starts)
        self._rows = np.arange(self.length)

    @property
    def n_windows(self) -> int:
        return len(self._starts)

    def sample(self, batch: int, rng: np.random.Generator) -> Batch:
        starts = self._starts[rng.integers(0, len(self._starts), size=batch)]
        return self.gather(starts, rng)

    def sample_scored(self, batch: int, rng: np.random.Generator, stride: int, head: int = 0) -> Batch:
        """As `sample` (same draws from rng, same windows and frames), but only the state rows the
        losses read at the `scored_steps`: states (B, head + p / stride + 1, c, m)."""
        starts = self._starts[rng.integers(0, len(self._starts), size=batch)]
        return self.gather(starts, rng, stride, head)

    def scored_rows(self, stride: int, head: int = 0) -> np.ndarray:
        """(head + p / stride + 1, c) window rows of the c-frame stack at each scored step, oldest first."""
        return scored_steps(self.p, stride, head)[:, None] + np.arange(self.c)[None]

    def gather(self, starts: np.ndarray, rng: np.random.Generator, stride: int | None = None, head: int = 0) -> Batch:
        """The windows starting at `starts`; with a stride only the scored rows (see `sample_scored`).

        The frame change and normalisation are elementwise per row, so the scored rows are bit for
        bit those of the full windows.
        """
        idx = starts[:, None] + self._rows[None]  # (B, c + p)
        u = self._controls_norm[idx[:, self.c - 1 : self.c - 1 + self.p]]  # (B, p, n), normalised float32
        if stride is None:
            s = self._states[idx]  # (B, c + p, m), episode frame
            step0 = s[:, self.c - 1]
        else:
            s = self._states[starts[:, None, None] + self.scored_rows(stride, head)[None]]  # (B, head + p/s + 1, c, m)
            step0 = s[:, 0, -1]
        if self.vehicle_frame:
            o = self.offsets
            off = rng.uniform(-1.0, 1.0, size=(len(starts), 3)) * np.array([o.dx, o.dy, o.dpsi])
            origin = step0[:, :3] + off
            s = to_vehicle_frame(s, origin if stride is None else origin[:, None])
        norm = self.normalisation
        return Batch(
            states=norm.normalise_state(s).astype(np.float32),
            controls=u,
        )

    def fixed(self, count: int, rng: np.random.Generator, stride: int | None = None, head: int = 0) -> Batch:
        """`count` windows (all of them if fewer), drawn once: a validation set comparable across epochs.
        With a stride, only the scored rows (as `sample_scored`)."""
        if count >= len(self._starts):
            starts = self._starts
        else:
            starts = np.sort(rng.choice(self._starts, size=count, replace=False))
        return self.gather(starts, rng, stride, head)
