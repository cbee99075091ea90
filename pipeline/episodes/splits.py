"""Train/val/test splits a user chooses: by log, by time blocks inside logs, or pinned.

Every mode comes down to one question per log: which splits does it feed?

- `by: log` (default): whole logs, seeded shuffle, counts by the fractions; every split
  gets at least one log, so it needs three.
- `by: time`: every log feeds all three splits, cut by time (below). One log is enough.
- `by: pinned`: the user names the logs of each split (`train: [...]`, `val: [...]`,
  `test: [...]`, each a list of log names or fnmatch patterns). A log named in one split
  goes there whole; a log named in several is cut by time among those. "Train on track
  A, test on track B" is `train: [track_a*], val: [track_a*], test: [track_b*]`.

Cutting a log by time: its time line (from its first kept sample) is cut into blocks of
`block_s` seconds, and the blocks are dealt to its splits by a seeded shuffle, counts by
the fractions (renormalised over the log's splits, at least one block each); with
`block_s: null` the log is cut once per split, in order (train, then val, then test).
Wherever two blocks of different splits meet, a guard gap of `guard_s` seconds centred on
the boundary is dropped (counted), at least the evaluation window: no evaluation window
is nearer to training data than one window length, so none overlaps it.
"""

from __future__ import annotations

import fnmatch
import math
import zlib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np

from pipeline.errors import ConfigError

SPLITS: tuple[str, ...] = ("train", "val", "test")
MODES: tuple[str, ...] = ("log", "time", "pinned")
GUARD = -1  # label of a row inside a guard gap
_DEFAULT_FRACTIONS = {"train": 0.7, "val": 0.15, "test": 0.15}
# Independent seeded streams (the episodes stage uses 1 for this split, 2 for the window offsets).
_STREAM_SPLIT, _STREAM_BLOCKS = 1, 3


@dataclass(frozen=True)
class SplitConfig:
    """The `episodes.split:` mapping, checked."""

    by: str = "log"
    fractions: Mapping[str, float] = field(default_factory=lambda: dict(_DEFAULT_FRACTIONS))
    block_s: float | None = 120.0  # time cuts: block length [s]; None = one contiguous piece per split
    guard_s: float | None = None  # time cuts: gap between blocks of different splits [s]; None = the window
    pinned: Mapping[str, tuple[str, ...]] = field(default_factory=dict)  # split -> log names / patterns

    @classmethod
    def from_params(cls, value: object, window_s: float) -> SplitConfig:
        """From params: the legacy `{train: f, val: f, test: f}` (by log) or `{by: ..., ...}`."""
        if value is None:
            value = {}
        if not isinstance(value, Mapping):
            raise ConfigError(f"episodes.split: must be a mapping, got {value!r}")
        value = dict(value)
        if value and set(value) <= set(SPLITS) and all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in value.values()):
            value = {"by": "log", "fractions": value}  # the original form: fractions of logs
        known = {"by", "fractions", "block_s", "guard_s", *SPLITS}
        unknown = sorted(set(value) - known)
        if unknown:
            raise ConfigError(f"episodes.split: unknown key(s) {', '.join(unknown)} (known: {', '.join(sorted(known))})")
        by = value.get("by", "log")
        if by not in MODES:
            raise ConfigError(f"episodes.split.by: must be one of {', '.join(MODES)}, got {by!r}")
        pinned: dict[str, tuple[str, ...]] = {}
        for s in SPLITS:
            if s not in value:
                continue
            if by != "pinned":
                raise ConfigError(f"episodes.split.{s}: log lists are for by: pinned (by is {by!r})")
            v = value[s]
            v = [v] if isinstance(v, str) else v
            if not isinstance(v, list) or not v or not all(isinstance(p, str) and p for p in v):
                raise ConfigError(f"episodes.split.{s}: must be a non-empty list of log names or patterns, got {value[s]!r}")
            pinned[s] = tuple(v)
        if by == "pinned" and set(pinned) != set(SPLITS):
            missing = [s for s in SPLITS if s not in pinned]
            raise ConfigError(f"episodes.split: by: pinned needs logs for {', '.join(missing)} too (name a log in several splits to cut it by time)")
        fractions = value.get("fractions", dict(_DEFAULT_FRACTIONS))
        if not isinstance(fractions, Mapping) or set(fractions) != set(SPLITS):
            raise ConfigError(f"episodes.split.fractions: needs exactly the keys {', '.join(SPLITS)}, got {fractions!r}")
        fr = [fractions[s] for s in SPLITS]
        if any(isinstance(f, bool) or not isinstance(f, (int, float)) or not f > 0 for f in fr) or abs(sum(fr) - 1.0) > 1e-6:
            raise ConfigError(f"episodes.split.fractions: must be > 0 and sum to 1, got {dict(fractions)}")
        block_s = value.get("block_s", 120.0)
        if block_s is not None and (isinstance(block_s, bool) or not isinstance(block_s, (int, float)) or not block_s > 0):
            raise ConfigError(f"episodes.split.block_s: must be > 0 or null, got {block_s!r}")
        guard_s = value.get("guard_s")
        if guard_s is not None:
            if isinstance(guard_s, bool) or not isinstance(guard_s, (int, float)) or not math.isfinite(guard_s):
                raise ConfigError(f"episodes.split.guard_s: must be a number of seconds or null, got {guard_s!r}")
            if guard_s < window_s - 1e-9:
                raise ConfigError(
                    f"episodes.split.guard_s: {guard_s} s is shorter than the evaluation window ({window_s:g} s); "
                    "an evaluation window could then touch training data"
                )
        if block_s is not None and guard_s is not None and block_s <= guard_s:
            raise ConfigError(f"episodes.split.block_s ({block_s} s) must be longer than guard_s ({guard_s} s)")
        return cls(by, {s: float(fractions[s]) for s in SPLITS}, None if block_s is None else float(block_s), guard_s, pinned)

    def guard(self, window_s: float) -> float:
        return float(self.guard_s) if self.guard_s is not None else float(window_s)


def split_logs(logs: Sequence[str], fractions: Mapping[str, float], seed: int) -> dict[str, list[str]]:
    """Assign whole logs to train/val/test: seeded shuffle, every split at least one log.

    Counts follow the fractions by largest remainder after giving each split one
    log. Fewer than 3 logs cannot be split this way: ConfigError.
    """
    logs = sorted(logs)
    if len(logs) < len(SPLITS):
        raise ConfigError(
            f"episodes: {len(logs)} usable log(s) ({', '.join(logs) or 'none'}); splitting by log needs at "
            f"least {len(SPLITS)} so that train, val and test each get one (split: {{by: time}} cuts logs by time, "
            "split: {by: pinned} names the logs of each split)"
        )
    counts = _largest_remainder([float(fractions[s]) for s in SPLITS], len(logs))
    rng = np.random.default_rng([seed, _STREAM_SPLIT])
    order = [logs[i] for i in rng.permutation(len(logs))]
    out, k = {}, 0
    for s, c in zip(SPLITS, counts):
        out[s] = sorted(order[k : k + c])
        k += c
    return out


def _largest_remainder(fractions: Sequence[float], n: int) -> list[int]:
    """n items over len(fractions) bins: one each, the rest by largest remainder (ties: the earlier bin)."""
    total = sum(fractions)
    ideal = np.array(fractions) / total * n
    counts = np.ones(len(fractions), dtype=int)
    for _ in range(n - len(fractions)):
        counts[int(np.argmax(ideal - counts))] += 1
    return counts.tolist()


def assign_logs(logs: Sequence[str], cfg: SplitConfig, seed: int) -> tuple[dict[str, tuple[str, ...]], list[str]]:
    """(log -> the splits it feeds, in SPLITS order; logs no pinned pattern names).

    A log with one split goes there whole; one with several is cut by time.
    """
    logs = sorted(logs)
    if cfg.by == "log":
        by_split = split_logs(logs, cfg.fractions, seed)
        return {log: (s,) for s, ls in by_split.items() for log in ls}, []
    if cfg.by == "time":
        return {log: SPLITS for log in logs}, []
    out: dict[str, tuple[str, ...]] = {}
    unassigned = []
    for log in logs:
        feeds = tuple(s for s in SPLITS if any(log == p or fnmatch.fnmatchcase(log, p) for p in cfg.pinned[s]))
        if feeds:
            out[log] = feeds
        else:
            unassigned.append(log)
    return out, unassigned


def time_labels(t: np.ndarray, splits: tuple[str, ...], cfg: SplitConfig, guard_s: float, seed: int, log: str) -> np.ndarray:
    """Per row of one log (times t, sorted, seconds): index into SPLITS, or GUARD inside a guard gap.

    Blocks count from the log's first row; the shuffle is seeded by `seed` and the log's
    name, so a log's cut does not depend on which other logs are present.
    """
    idx = np.array([SPLITS.index(s) for s in splits])
    if len(idx) == 1 or not len(t):
        return np.full(len(t), idx[0], dtype=np.int64)
    t0, t1 = float(t[0]), float(t[-1])
    duration = t1 - t0
    fr = [cfg.fractions[s] for s in splits]
    if cfg.block_s is None:
        # one contiguous piece per split, in SPLITS order, lengths by the fractions
        edges = t0 + duration * np.cumsum(np.array(fr) / sum(fr))[:-1]
        block_of_row = np.searchsorted(edges, t, side="right")
        block_split = idx
        bounds: np.ndarray = edges
    else:
        n_blocks = max(1, int(math.ceil(duration / cfg.block_s - 1e-9)))
        if n_blocks < len(splits):
            raise ConfigError(
                f"episodes.split: log {log!r} is {duration:.0f} s long, {n_blocks} block(s) of block_s {cfg.block_s:g} s "
                f"cannot feed {len(splits)} splits; lower block_s"
            )
        counts = _largest_remainder(fr, n_blocks)
        deal = np.repeat(idx, counts)
        rng = np.random.default_rng([seed, _STREAM_BLOCKS, zlib.crc32(log.encode())])
        block_split = deal[rng.permutation(n_blocks)]
        block_of_row = np.minimum(((t - t0) / cfg.block_s + 1e-9).astype(np.int64), n_blocks - 1)
        bounds = t0 + cfg.block_s * np.arange(1, n_blocks)
    labels = block_split[block_of_row].astype(np.int64)
    # guard gaps where neighbouring blocks feed different splits
    changes = np.flatnonzero(block_split[1:] != block_split[:-1])
    for b in bounds[changes]:
        labels[np.abs(t - b) < guard_s / 2] = GUARD
    return labels
