"""Episodes: ingested logs -> train/val/test episodes, normalisation, seeded evaluation windows.

The split is never by window, so no stretch of road is seen in training and
scored in evaluation: by whole logs, by time blocks inside logs with guard gaps,
or pinned by the user (`pipeline.episodes.splits`). An episode is one gap-free run of a log
(an ingest segment, cut again wherever the 20 ms grid is broken, a value is not
finite, the car stands still longer than `standstill_s` below `min_speed`, or the
split changes) that is long enough to use; what is dropped is counted by reason.

Normalisation (paper Sec. V-A), on the train split only:

- velocities (vx, vy, yaw_rate) and controls: min/max over every train sample;
- poses: over train windows of `pose_horizon + 1` steps (every `pose_stride`
  rows). Training moves each window into a vehicle frame whose origin is the
  window's first pose plus offsets drawn uniformly from
  [-dx, dx] x [-dy, dy] x [-dpsi, dpsi]. The pose scale is the *worst case over
  that offset box* (not a sample of it), so no training draw leaves [-2, 2]:
  with (xi, eta, theta) the window in the frame of its first pose, an extra
  frame rotation c in [-dpsi, dpsi] and a translation offset of norm at most
  rho = hypot(dx, dy),
      |x'| <= max_c |cos(c) xi + sin(c) eta| + rho,
      |y'| <= max_c |-sin(c) xi + cos(c) eta| + rho,
      |yaw'| <= |theta| + dpsi,
  where the max over c is exact (endpoints and the one interior peak).

Evaluation windows (val and test episodes): `window_steps + 1` rows starting at
`history_rows`, `history_rows + window_stride`, ...; `history_rows` rows are
left before the first start so that models reading c <= history_rows + 1 frames
score every window. Shorter horizons (2 s, 4 s) are the first steps of the same
windows. Offsets are drawn once, seeded, and stored with the absolute origin
    xo = x0 + dx,  yo = y0 + dy,  psio = yaw0 + dpsi
(offsets added in the ingested local frame, not rotated), (x0, y0, yaw0) the
window's first pose.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np
import pandas as pd

from ddk.config import Bool, FrameOffsets, NonNegativeFloat, NonNegativeInt, PositiveInt, config
from ddk.frames import to_vehicle_frame
from ddk.normalise import Normalisation, fit_normalisation
from pipeline.artifacts.episodes import EVAL_SPLITS, WINDOW_COLUMNS, write_episodes
from pipeline.artifacts.ingested import IngestedFolder
from pipeline.channels import DT, STATE, VELOCITY, controls_for
from pipeline.episodes import biases
from pipeline.episodes.splits import GUARD, SPLITS, SplitConfig, assign_logs, split_logs, time_labels
from pipeline.errors import ConfigError, InputError

__all__ = [
    "EVAL_SPLITS",
    "SPLITS",
    "WINDOW_COLUMNS",
    "split_logs",
]  # re-exported: the split lives in pipeline.episodes.splits, the files in pipeline.artifacts

# Grid times are multiples of 20 ms of absolute float64 timestamps; 1e-4 s is far
# above their rounding error and far below a missing step.
_DT_TOL = 1e-4
# Independent seeded streams, so changing the split does not change the offsets.
_STREAM_OFFSETS = 2  # (1 and 3: pipeline.episodes.splits)


@config(section="episodes")
class EpisodesConfig:
    """The `episodes:` section of params.yaml."""

    seed: NonNegativeInt = 11
    # {by: log|time|pinned, fractions, block_s, guard_s, train/val/test: [logs]} (pipeline.episodes.splits, checked there);
    # the original {train: f, val: f, test: f} is by log
    split: dict[str, Any] = field(
        default_factory=lambda: {"by": "log", "fractions": {"train": 0.7, "val": 0.15, "test": 0.15}, "block_s": 120.0, "guard_s": None}
    )
    min_length_s: NonNegativeFloat = 12.0  # shorter runs are dropped (counted)
    min_speed: NonNegativeFloat = 0.0  # [m/s] standstill trim: stretches slower than this ...
    standstill_s: NonNegativeFloat = 2.0  # [s] ... for at least this long are dropped (counted); min_speed 0 = off
    pose_horizon: PositiveInt = 80  # steps of the pose-normalisation windows (= train.p)
    pose_stride: PositiveInt | None = None  # rows between pose windows; None -> pose_horizon // 4
    window_steps: PositiveInt = 500  # evaluation windows: window_steps + 1 rows (10 s)
    window_stride: PositiveInt = 250
    history_rows: NonNegativeInt = 4  # rows before each window start, for models with history c > 1
    offsets: FrameOffsets = FrameOffsets()
    # channels normalised about 0 rather than their range's midpoint (ddk.normalise): the lateral ones, odd by
    # their physics, so that driving straight is the normalised origin; () = the paper's midpoints for all
    zero_centred: tuple[Literal["vx", "vy", "yaw_rate", "steer", "pedal", "accel"], ...] = ("vy", "yaw_rate", "steer")
    # fit each log's yaw-rate and vy biases against its own heading and position and take them off (pipeline.episodes.biases):
    # a gyro's zero point and a vy estimator's offset change from drive to drive, so no model can learn them
    sensor_biases: Bool = True

    def __post_init__(self) -> None:
        self.split_config  # noqa: B018 (checks episodes.split)

    @property
    def window_s(self) -> float:
        """Length of an evaluation window [s]."""
        return self.window_steps * DT

    @property
    def split_config(self) -> SplitConfig:
        return SplitConfig.from_params(self.split, self.window_s)

    @property
    def dx(self) -> float:
        return self.offsets.dx

    @property
    def dy(self) -> float:
        return self.offsets.dy

    @property
    def dpsi(self) -> float:
        """Yaw offset bound [rad]."""
        return self.offsets.dpsi

    @property
    def stride_poses(self) -> int:
        return self.pose_stride if self.pose_stride is not None else max(1, self.pose_horizon // 4)

    @property
    def min_rows(self) -> int:
        """Rows an episode needs: min_length_s, and at least one pose window."""
        return max(int(math.ceil(self.min_length_s / DT - 1e-9)), self.pose_horizon + 1)


@dataclass(frozen=True)
class Run:
    """One gap-free, finite run of a log: a candidate episode."""

    log: str
    segment: int
    frame: pd.DataFrame  # columns t, STATE, controls; consecutive 20 ms rows


# ---------------------------------------------------------------- pure parts


def split_runs(log: str, frame: pd.DataFrame) -> tuple[list[Run], dict[str, int]]:
    """Cut a log's rows into gap-free finite runs; counts what was dropped or cut.

    frame: rows of one ingested log (t, segment, channels), in file order.
    """
    counts = {"non_finite_samples": 0, "cuts_inside_segment": 0}
    values = frame.drop(columns=["t", "segment"]).to_numpy(dtype=np.float64)
    finite = np.isfinite(values).all(axis=1) & np.isfinite(frame["t"].to_numpy())
    counts["non_finite_samples"] = int((~finite).sum())
    t = frame["t"].to_numpy(dtype=np.float64)
    seg = frame["segment"].to_numpy()
    n = len(frame)
    # A new run starts after a dropped row, at a segment change, or where the grid step is not 20 ms.
    new = np.ones(n, dtype=bool)
    if n > 1:
        steady = np.abs(np.diff(t) - DT) <= _DT_TOL
        same_seg = seg[1:] == seg[:-1]
        new[1:] = ~(steady & same_seg & finite[1:] & finite[:-1])
        counts["cuts_inside_segment"] = int((same_seg & ~steady & finite[1:] & finite[:-1]).sum())
    runs: list[Run] = []
    run_id = np.cumsum(new)
    for rid in np.unique(run_id[finite]):
        rows = np.flatnonzero((run_id == rid) & finite)
        part = frame.iloc[rows].drop(columns=["segment"]).reset_index(drop=True)
        runs.append(Run(log=log, segment=int(seg[rows[0]]), frame=part))
    return runs, counts


def pose_window_bounds(local_poses: np.ndarray, dx: float, dy: float, dpsi: float) -> np.ndarray:
    """Worst-case |x'|, |y'|, |yaw'| of each window over the offset box (module docstring).

    local_poses: (W, T, 3) windows in the frame of their first pose (no offsets).
    returns:     (W, 3) upper bounds, attained up to the translation term.
    """
    xi, eta, theta = local_poses[..., 0], local_poses[..., 1], local_poses[..., 2]
    r = np.hypot(xi, eta)
    phi = np.arctan2(eta, xi)
    rho = math.hypot(dx, dy)

    def max_abs_cos(peak: np.ndarray) -> np.ndarray:
        # max over c in [-dpsi, dpsi] of |cos(peak - c)|: the peak's nearest congruent
        # point mod pi (clipped into the interval) or an endpoint.
        pm = peak - np.pi * np.round(peak / np.pi)
        cands = [np.full_like(peak, -dpsi), np.full_like(peak, dpsi), np.clip(pm, -dpsi, dpsi)]
        return np.max([np.abs(np.cos(peak - c)) for c in cands], axis=0)

    bx = (r * max_abs_cos(phi)).max(axis=1) + rho  # x' = r cos(phi - c)
    by = (r * max_abs_cos(phi - np.pi / 2)).max(axis=1) + rho  # y' = r sin(phi - c)
    byaw = np.abs(theta).max(axis=1) + dpsi
    return np.stack([bx, by, byaw], axis=1)


def train_pose_windows(states: np.ndarray, horizon: int, stride: int) -> np.ndarray:
    """(W, horizon + 1, 3) pose windows of one episode, each in the frame of its first pose."""
    if len(states) < horizon + 1:
        return np.empty((0, horizon + 1, 3))
    starts = np.arange(0, len(states) - horizon, stride)
    idx = starts[:, None] + np.arange(horizon + 1)[None, :]
    win = states[idx]  # (W, T, 6)
    return to_vehicle_frame(win, win[:, 0, :3])[..., :3]


def fit_train_normalisation(train: Sequence[np.ndarray], control_names: tuple[str, str], cfg: EpisodesConfig) -> Normalisation:
    """Normalisation from train episodes only; each episode (T, 8): STATE then controls."""
    absent = [c for c in cfg.zero_centred if c not in (*VELOCITY, *control_names)]
    if absent:  # the other longitudinal command (pedal for a car that logs accel, or the reverse)
        raise ConfigError(f"episodes.zero_centred names {absent}, which these episodes do not have (controls: {list(control_names)})")
    arr = np.concatenate(train, axis=0)
    bounds = np.concatenate(
        [pose_window_bounds(train_pose_windows(ep[:, :6], cfg.pose_horizon, cfg.stride_poses), cfg.dx, cfg.dy, cfg.dpsi) for ep in train],
        axis=0,
    )
    return fit_normalisation(
        STATE,
        control_names,
        velocities=arr[:, [STATE.index(v) for v in VELOCITY]],
        poses_in_frame=bounds,
        controls=arr[:, 6:8],
        zero_centred=cfg.zero_centred,
    )


def draw_windows(episodes: Sequence[tuple[str, int, np.ndarray]], cfg: EpisodesConfig) -> pd.DataFrame:
    """Seeded evaluation windows.

    episodes: (split, episode id, states (T, 6)) in a fixed order; offsets are drawn
    from one seeded stream in that order, so the table depends on nothing else.
    """
    rows = []
    length = cfg.window_steps + 1
    for split, ep, states in episodes:
        for start in range(cfg.history_rows, len(states) - length + 1, cfg.window_stride):
            rows.append((split, ep, start, states[start, 0], states[start, 1], states[start, 2]))
    rng = np.random.default_rng([cfg.seed, _STREAM_OFFSETS])
    off = rng.uniform(-1.0, 1.0, size=(len(rows), 3)) * np.array([cfg.dx, cfg.dy, cfg.dpsi])
    df = pd.DataFrame(
        {
            "split": [r[0] for r in rows],
            "window": np.arange(len(rows), dtype=np.int64),
            "episode": np.array([r[1] for r in rows], dtype=np.int32),
            "start": np.array([r[2] for r in rows], dtype=np.int64),
            "length": np.full(len(rows), length, dtype=np.int64),
            "xo": np.array([r[3] for r in rows], dtype=np.float64) + off[:, 0],
            "yo": np.array([r[4] for r in rows], dtype=np.float64) + off[:, 1],
            "psio": np.array([r[5] for r in rows], dtype=np.float64) + off[:, 2],
            "dx": off[:, 0],
            "dy": off[:, 1],
            "dpsi": off[:, 2],
        }
    )
    return df


def trim_standstill(run: Run, min_speed: float, min_rows: int) -> tuple[list[Run], int]:
    """Cut stretches of at least `min_rows` rows slower than `min_speed` out of a run; (pieces, rows dropped)."""
    if not min_speed > 0:
        return [run], 0
    slow = run.frame["vx"].to_numpy(np.float64) < min_speed
    if not slow.any():
        return [run], 0
    # lengths of the slow stretches, spread onto their rows
    edges = np.flatnonzero(np.diff(np.concatenate([[0], slow.astype(np.int8), [0]])))
    drop = np.zeros(len(slow), bool)
    for a, b in zip(edges[::2], edges[1::2]):
        if b - a >= min_rows:
            drop[a:b] = True
    return _pieces(run, np.where(drop, -1, 0))[0], int(drop.sum())


def _remove_biases(runs: list[Run]) -> tuple[list[Run], dict[str, Any]]:
    """A log's runs with its fitted yaw-rate and vy biases taken off (as logged where they cannot be fitted), and
    the fit (or why there is none) for the report."""
    try:
        fit = biases.estimate([r.frame[list(STATE)].to_numpy(np.float64) for r in runs])
    except biases.NotFitted as exc:
        return runs, {"not_fitted": str(exc)}
    out = []
    for r in runs:
        f = r.frame.copy()
        f["vy"] = f["vy"].to_numpy(np.float64) - fit.vy
        f["yaw_rate"] = f["yaw_rate"].to_numpy(np.float64) - fit.yaw_rate
        out.append(Run(r.log, r.segment, f))
    return out, fit.to_dict()


def _pieces(run: Run, labels: np.ndarray) -> tuple[list[Run], list[int]]:
    """Consecutive rows of equal label >= 0 as runs (rows labelled < 0 dropped), and each piece's label."""
    out, labs = [], []
    change = np.flatnonzero(np.diff(labels)) + 1
    for a, b in zip(np.concatenate([[0], change]), np.concatenate([change, [len(labels)]])):
        if labels[a] >= 0:
            out.append(Run(run.log, run.segment, run.frame.iloc[a:b].reset_index(drop=True)))
            labs.append(int(labels[a]))
    return out, labs


def run_episodes(
    ingested_dir: str | Path,
    out_dir: str | Path,
    cfg: EpisodesConfig,
    progress: Callable[[int, int], None] | None = None,
) -> dict:
    """The episodes stage: read every log the ingest folder's manifest lists, write `out_dir`; returns report.json's dict."""
    ingested = IngestedFolder(ingested_dir)
    logs = ingested.logs
    if not logs:
        raise InputError(ingested.path, "the ingest output holds no logs")
    split_cfg = cfg.split_config
    guard_s = split_cfg.guard(cfg.window_s)

    longitudinal: str | None = None
    runs_of: dict[str, list[Run]] = {}
    dropped = {
        "segments": {"shorter_than_min_length": 0},
        "samples": {"non_finite": 0, "shorter_than_min_length": 0, "standstill": 0, "guard_gap": 0, "log_not_in_any_split": 0},
    }
    cuts = 0
    rows_read = 0
    bias_of: dict[str, dict[str, Any]] = {}  # episodes.sensor_biases: each log's fit, or why it has none
    still_rows = max(1, int(math.ceil(cfg.standstill_s / DT - 1e-9)))
    for i, stem in enumerate(logs):
        frame, lon = ingested.read_log(stem)
        if longitudinal is None:
            longitudinal = lon
        elif lon != longitudinal:
            raise InputError(ingested.path / f"{stem}.parquet", f"longitudinal control {lon!r} differs from the other logs' {longitudinal!r}")
        rows_read += len(frame)
        runs, counts = split_runs(stem, frame)
        dropped["samples"]["non_finite"] += counts["non_finite_samples"]
        if cfg.sensor_biases:
            runs, bias_of[stem] = _remove_biases(runs)
        cuts += counts["cuts_inside_segment"]
        moving = []
        for run in runs:
            pieces, n = trim_standstill(run, cfg.min_speed, still_rows)
            dropped["samples"]["standstill"] += n
            moving += pieces
        runs_of[stem] = moving
        if progress is not None:
            progress(i + 1, len(logs))
    assert longitudinal is not None
    controls = controls_for(longitudinal)

    def drop_short(run: Run) -> bool:
        if len(run.frame) < cfg.min_rows:
            dropped["segments"]["shorter_than_min_length"] += 1
            dropped["samples"]["shorter_than_min_length"] += len(run.frame)
            return True
        return False

    # Logs that hold at least one usable run take part in the split.
    usable = sorted(log for log, rs in runs_of.items() if any(len(r.frame) >= cfg.min_rows for r in rs))
    feeds, unassigned = assign_logs(usable, split_cfg, cfg.seed)
    for log in unassigned:
        dropped["samples"]["log_not_in_any_split"] += sum(len(r.frame) for r in runs_of[log])
    # Episodes, in (log name, time) order: ids unique across splits and independent of the split.
    frames: dict[str, list[pd.DataFrame]] = {s: [] for s in SPLITS}
    seconds: dict[str, dict[str, float]] = {}
    ep_id = 0
    for log in sorted(runs_of):
        if log not in feeds:
            for run in runs_of[log]:
                if log not in unassigned:
                    drop_short(run)  # a log with no usable run: every run is too short
            continue
        rs = runs_of[log]
        t_all = np.concatenate([r.frame["t"].to_numpy(np.float64) for r in rs])
        order = np.argsort(t_all, kind="stable")
        labels_sorted = time_labels(t_all[order], feeds[log], split_cfg, guard_s, cfg.seed, log)
        labels = np.empty_like(labels_sorted)
        labels[order] = labels_sorted
        k = 0
        for run in rs:
            lab = labels[k : k + len(run.frame)]
            k += len(run.frame)
            dropped["samples"]["guard_gap"] += int((lab == GUARD).sum())
            pieces, labs = _pieces(run, lab)
            for piece, li in zip(pieces, labs):
                if drop_short(piece):
                    continue
                s = SPLITS[li]
                f = piece.frame[["t", *STATE, *controls]].copy()
                f.insert(0, "segment", np.int32(piece.segment))
                f.insert(0, "log", log)
                f.insert(0, "episode", np.int32(ep_id))
                frames[s].append(f)
                seconds.setdefault(log, {}).setdefault(s, 0.0)
                seconds[log][s] = round(seconds[log][s] + len(f) * DT, 6)
                ep_id += 1
    empty = [s for s in SPLITS if not frames[s]]
    if empty:
        raise ConfigError(
            f"episodes: no episode of at least {cfg.min_rows} rows for split(s) {', '.join(empty)} "
            f"(split by {split_cfg.by}; {len(usable)} usable log(s)); "
            + ("name logs for them in episodes.split" if split_cfg.by == "pinned" else "use more logs, by: time, or a lower min_length_s")
        )
    tables = {s: pd.concat(frames[s], ignore_index=True) for s in SPLITS}

    def episode_arrays(df: pd.DataFrame) -> list[tuple[int, np.ndarray]]:
        return [(int(e), g[[*STATE, *controls]].to_numpy(np.float64)) for e, g in df.groupby("episode", sort=True)]

    norm = fit_train_normalisation([a for _, a in episode_arrays(tables["train"])], controls, cfg)
    windows = draw_windows([(s, e, a[:, :6]) for s in EVAL_SPLITS for e, a in episode_arrays(tables[s])], cfg)
    no_windows = [s for s in EVAL_SPLITS if not (windows["split"] == s).any()]
    if no_windows:
        raise ConfigError(
            f"episodes: split(s) {', '.join(no_windows)} hold no evaluation window of {cfg.window_steps + 1} rows "
            f"after {cfg.history_rows} history rows; give them longer episodes (more logs, a longer block_s) or shorter windows"
        )

    report = {
        "logs_read": len(logs),
        "rows_read": rows_read,
        "logs_without_usable_segment": sorted(set(logs) - set(usable)),
        "logs_not_in_any_split": unassigned,
        "min_rows": cfg.min_rows,
        "cuts_inside_segment": cuts,
        "dropped_segments": dropped["segments"],
        "dropped_samples": dropped["samples"],
        "split": {
            "by": split_cfg.by,
            "fractions": dict(split_cfg.fractions),
            **({"block_s": split_cfg.block_s, "guard_s": guard_s} if any(len(f) > 1 for f in feeds.values()) else {}),
            **({"pinned": {s: list(v) for s, v in split_cfg.pinned.items()}} if split_cfg.by == "pinned" else {}),
            "seconds_per_log": {log: seconds[log] for log in sorted(seconds)},
        },
        "standstill": {"min_speed": cfg.min_speed, "standstill_s": cfg.standstill_s, "samples_dropped": dropped["samples"]["standstill"]},
        "splits": {
            s: {
                "logs": sorted({str(v) for v in tables[s]["log"].unique()}),
                "episodes": int(tables[s]["episode"].nunique()),
                "samples": int(len(tables[s])),
                "duration_s": round(len(tables[s]) * DT, 6),
                **({"windows": int((windows["split"] == s).sum())} if s in EVAL_SPLITS else {}),
            }
            for s in SPLITS
        },
        **({"sensor_biases": bias_of} if cfg.sensor_biases else {}),
        "longitudinal": longitudinal,
        "window_steps": cfg.window_steps,
        "seed": cfg.seed,
    }
    write_episodes(out_dir, tables, windows, norm, report, {"longitudinal": longitudinal, "seed": cfg.seed})
    return report
