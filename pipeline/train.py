"""The train stage: episodes (docs/contracts.md) -> a Koopman model directory and its training curve.

Reads the train and val splits and the normalisation of the episodes folder
(through `pipeline.artifacts.episodes`, which checks them), turns each episode into (states, controls) arrays in the
ingested local frame (the window sampler moves them into vehicle frames), and
hands them to `ddk.train.train`.
"""

from __future__ import annotations

import dataclasses
import os
from collections.abc import Callable
from pathlib import Path

import numpy as np

from ddk.model import VARIANTS, ModelConfig
from ddk.train import TrainConfig, TrainResult, train
from pipeline.artifacts import models
from pipeline.artifacts.episodes import EpisodesFolder
from pipeline.errors import ConfigError, InputError


def read_episodes(episodes: EpisodesFolder, split: str) -> list[tuple[np.ndarray, np.ndarray]]:
    """One split as a list of (states (T, 6), controls (T, 2)) arrays, physical, episode order (checked by the layer)."""
    return [(e.states, e.controls) for e in episodes.episodes(split)]


def run_train(
    episodes_dir: Path,
    out_dir: Path,
    model_cfg: ModelConfig,
    train_cfg: TrainConfig,
    variant: str = "ddk",
    progress: Callable[[dict[str, float]], None] | None = None,
    curve_path: Path | None = None,
) -> TrainResult:
    """Train `variant` on the episodes in `episodes_dir`; write the model to `out_dir`.

    The curve goes to `curve_path`, or into the model directory when none is given
    (dvc.yaml names it separately, as a plot, so that it does not overlap the model output).
    """
    if variant not in VARIANTS:
        raise ConfigError(f"unknown model variant {variant!r} (known: {', '.join(sorted(VARIANTS))})")
    episodes_dir, out_dir = Path(episodes_dir), Path(out_dir)
    episodes = EpisodesFolder(episodes_dir)
    norm = episodes.normalisation
    try:
        model_cfg = dataclasses.replace(model_cfg, m=norm.m, n=norm.n)  # the data fix m and n
    except ValueError as exc:
        raise ConfigError(f"model: {exc}") from None
    splits = {s: read_episodes(episodes, s) for s in ("train", "val")}
    need = model_cfg.c + train_cfg.p
    for s, eps in splits.items():
        if not any(len(e[0]) >= need for e in eps):
            raise InputError(episodes_dir / f"{s}.parquet", f"no episode has the {need} steps one training window needs (c + p)")
    try:
        result = train(model_cfg, train_cfg, splits["train"], splits["val"], norm, variant, progress)
    except ValueError as exc:
        raise ConfigError(f"train: {exc}") from None
    result.summary["episodes"] = {s: len(e) for s, e in splits.items()}
    result.predictor.training = dict(result.summary)
    if int(os.environ.get("RANK", "0")) == 0:  # under torchrun every rank holds the same model; one writes
        with models.writer(out_dir, "train") as w:  # a sealed model folder, renamed into place
            result.predictor.save(w.path)
            if curve_path is None:
                models.write_training_curve(result.history, w.path / models.TRAINING_CURVE)
        if curve_path is not None:
            models.write_training_curve(result.history, Path(curve_path))
    return result
