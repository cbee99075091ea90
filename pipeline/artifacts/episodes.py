"""The episodes stage's output: train/val/test episodes, their normalisation, the evaluation windows.

Folder (docs/contracts.md): `train.parquet`, `val.parquet`, `test.parquet`,
`windows.parquet`, `normalisation.json`, `report.json`, `manifest.json`.
`write_episodes` checks the validity rule (`pipeline.artifacts.validity`) before
it writes; `EpisodesFolder` checks it again on every split and window set it hands
out, so train, baselines, evaluate, replay and track all refuse the same input.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import pyarrow as pa

from ddk.normalise import Normalisation
from pipeline.artifacts.folder import FolderWriter, StageFolder, rerun
from pipeline.artifacts.validity import check_windows, episode_spans
from pipeline.channels import LONGITUDINAL, STATE, STEER, controls_for
from pipeline.episodes.splits import SPLITS
from pipeline.errors import InputError

STAGE = "episodes"
EVAL_SPLITS: tuple[str, ...] = ("val", "test")
EPISODE_KEYS: tuple[str, ...] = ("episode", "log", "segment", "t")
WINDOW_COLUMNS: tuple[str, ...] = ("split", "window", "episode", "start", "length", "xo", "yo", "psio", "dx", "dy", "dpsi")
NORMALISATION = "normalisation.json"
WINDOWS = "windows.parquet"
REPORT = "report.json"


def split_file(split: str) -> str:
    return f"{split}.parquet"


@dataclass(frozen=True)
class Episode:
    """One episode of a split: physical SI values in the ingested local frame, one 20 ms step apart."""

    id: int
    log: str
    segment: int
    t: np.ndarray  # (T,)
    states: np.ndarray  # (T, 6) STATE
    controls: np.ndarray  # (T, 2) steer, pedal|accel


def write_episodes(
    out_dir: str | Path,
    tables: Mapping[str, pd.DataFrame],
    windows: pd.DataFrame,
    normalisation: Normalisation,
    report: Mapping[str, Any],
    metadata: Mapping[str, Any],
) -> None:
    """Write the episodes folder atomically (all or nothing, sealed by its manifest)."""
    out_dir = Path(out_dir)
    spans = {}
    for s in SPLITS:
        df = tables[s]
        controls = controls_for(next(c for c in LONGITUDINAL if c in df.columns))
        spans[s] = episode_spans(df, out_dir / split_file(s), (*STATE, *controls))
    for s in EVAL_SPLITS:
        check_windows(windows[windows["split"] == s], spans[s], out_dir / WINDOWS, s)
    with FolderWriter(out_dir, STAGE) as w:
        for s in SPLITS:
            w.write_parquet(split_file(s), pa.Table.from_pandas(tables[s], preserve_index=False), {**metadata, "split": s})
        w.write_parquet(WINDOWS, pa.Table.from_pandas(windows, preserve_index=False), metadata)
        normalisation.save(w.file(NORMALISATION))
        w.write_json(REPORT, report)


class EpisodesFolder:
    """A sealed episodes folder, read through its manifest; every split and window set checked when first read."""

    def __init__(self, path: str | Path) -> None:
        self.folder = StageFolder(path, STAGE)
        self.path = self.folder.path
        self._splits: dict[str, pd.DataFrame] = {}
        self._spans: dict[str, dict[int, tuple[int, int]]] = {}

    def split(self, split: str) -> pd.DataFrame:
        """One split's rows (columns episode, log, segment, t, STATE, steer, pedal|accel), checked."""
        if split not in SPLITS:
            raise ValueError(f"unknown split {split!r}")
        if split not in self._splits:
            name = split_file(split)
            path = self.path / name
            df = self.folder.read_parquet(name).to_pandas()
            lon = [c for c in LONGITUDINAL if c in df.columns]
            missing = [c for c in (*EPISODE_KEYS, *STATE, STEER) if c not in df.columns]
            if missing or len(lon) != 1:
                raise InputError(path, f"not an episodes file (missing {', '.join(missing) or 'the longitudinal control'}); {rerun(STAGE)}")
            values = (*STATE, *controls_for(lon[0]))
            for c in ("episode", "segment", "t", *values):
                if not pd.api.types.is_numeric_dtype(df[c]):
                    raise InputError(path, f"column {c!r} is not numeric ({df[c].dtype})")
            self._spans[split] = episode_spans(df, path, values)
            self._splits[split] = df
        return self._splits[split]

    def controls(self, split: str = "train") -> tuple[str, str]:
        """(steer, pedal|accel) of a split."""
        df = self.split(split)
        return controls_for(next(c for c in LONGITUDINAL if c in df.columns))

    def episodes(self, split: str) -> list[Episode]:
        """A split's episodes in id order, as arrays."""
        df = self.split(split)
        controls = self.controls(split)
        expected = tuple(self.normalisation.control_names)
        if controls != expected:
            raise InputError(self.path / split_file(split), f"controls {controls} differ from normalisation.json's {expected}; {rerun(STAGE)}")
        t = df["t"].to_numpy(np.float64)
        s = df[list(STATE)].to_numpy(np.float64)
        u = df[list(controls)].to_numpy(np.float64)
        logs, segs = df["log"].astype(str).to_numpy(), df["segment"].to_numpy()
        out = [Episode(e, str(logs[a]), int(segs[a]), t[a:b], s[a:b], u[a:b]) for e, (a, b) in self._spans[split].items()]
        return sorted(out, key=lambda ep: ep.id)

    def spans(self, split: str) -> dict[int, tuple[int, int]]:
        """Episode id -> (first row, end row) of the split's frame."""
        self.split(split)
        return self._spans[split]

    @cached_property
    def normalisation(self) -> Normalisation:
        """normalisation.json, checked to name the pipeline's state and the train split's controls."""
        path = self.path / NORMALISATION
        try:
            norm = Normalisation.from_dict(self.folder.read_json(NORMALISATION))
        except (KeyError, TypeError, ValueError, AttributeError) as exc:
            if isinstance(exc, InputError):
                raise
            raise InputError(path, f"not a normalisation file ({exc})") from None
        controls = self.controls("train")
        if tuple(norm.state_names) != STATE or tuple(norm.control_names) != controls:
            raise InputError(
                path, f"channels {tuple(norm.state_names) + tuple(norm.control_names)} do not match the episodes' {STATE + controls}; {rerun(STAGE)}"
            )
        return norm

    def windows(self, split: str | None = None) -> pd.DataFrame:
        """The stored evaluation windows of `split` (None: all), sorted by window id, each checked to lie inside its episode."""
        df = self._all_windows
        if split is None:
            for s in sorted(set(df["split"].astype(str))):
                if s not in EVAL_SPLITS:
                    raise InputError(self.path / WINDOWS, f"windows of split {s!r}: only {', '.join(EVAL_SPLITS)} hold windows; {rerun(STAGE)}")
                self.windows(s)
            return df.sort_values("window").reset_index(drop=True)
        if split not in EVAL_SPLITS:
            raise ValueError(f"no evaluation windows in split {split!r}")
        sel = df[df["split"] == split].sort_values("window").reset_index(drop=True)
        check_windows(sel, self.spans(split), self.path / WINDOWS, split)
        return sel

    @cached_property
    def _all_windows(self) -> pd.DataFrame:
        df = self.folder.read_parquet(WINDOWS).to_pandas()
        missing = [c for c in WINDOW_COLUMNS if c not in df.columns]
        if missing:
            raise InputError(self.path / WINDOWS, f"missing column(s) {', '.join(missing)}; {rerun(STAGE)}")
        return df

    @cached_property
    def report(self) -> dict[str, Any]:
        rep = self.folder.read_json(REPORT)
        if not isinstance(rep, dict):
            raise InputError(self.path / REPORT, "not a JSON object")
        return rep
