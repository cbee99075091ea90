"""The train stage: episodes (docs/contracts.md) -> a Koopman model directory and its training curve.

Reads `train.parquet`, `val.parquet` and `normalisation.json` from the
episodes folder, turns each episode into (states, controls) arrays in the
ingested local frame (the window sampler moves them into vehicle frames), and
hands them to `ddk.train.train`.
"""

from __future__ import annotations

import csv
import dataclasses
import json
import os
from collections.abc import Callable
from pathlib import Path

import numpy as np

from ddk.model import VARIANTS, ModelConfig
from ddk.normalise import Normalisation
from ddk.train import TrainConfig, TrainResult, train
from pipeline.channels import DT, STATE
from pipeline.episodes import control_columns, read_split
from pipeline.errors import ConfigError, InputError

CURVE_NAME = "training_curve.csv"


def read_episodes(episodes_dir: Path, split: str, normalisation: Normalisation) -> list[tuple[np.ndarray, np.ndarray]]:
    """One split as a list of (states (T, 6), controls (T, 2)) arrays, physical, episode order."""
    df = read_split(episodes_dir, split)
    path = Path(episodes_dir) / f"{split}.parquet"
    controls = control_columns(df)
    if tuple(normalisation.control_names) != tuple(controls) or tuple(normalisation.state_names) != STATE:
        raise InputError(
            path,
            f"channels {STATE + controls} differ from normalisation.json's {tuple(normalisation.state_names) + tuple(normalisation.control_names)}",
        )
    out = []
    for ep, g in df.groupby("episode", sort=True):
        t = g["t"].to_numpy(np.float64)
        if len(t) > 1 and not np.allclose(np.diff(t), DT, atol=1e-4):
            raise InputError(path, f"episode {ep}: rows are not consecutive {DT * 1000:.0f} ms steps")
        s, u = g[list(STATE)].to_numpy(np.float64), g[list(controls)].to_numpy(np.float64)
        if not (np.isfinite(s).all() and np.isfinite(u).all()):
            raise InputError(path, f"episode {ep}: non-finite values (the episodes stage writes none)")
        out.append((s, u))
    return out


def read_normalisation(episodes_dir: Path) -> Normalisation:
    path = Path(episodes_dir) / "normalisation.json"
    try:
        return Normalisation.load(path)
    except FileNotFoundError:
        raise InputError(path, "normalisation file not found (run the episodes stage)") from None
    except (json.JSONDecodeError, KeyError, TypeError, ValueError) as exc:
        raise InputError(path, f"not a normalisation file ({exc})") from None


def write_curve(history: list[dict[str, float]], path: Path) -> None:
    """The training curve for `dvc plots`: one row per epoch, epoch, train_loss, val_loss first."""
    path.parent.mkdir(parents=True, exist_ok=True)
    first = ["epoch", "train_loss", "val_loss"]
    cols = first + [k for k in (history[0] if history else {}) if k not in first]
    with path.open("w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=cols)
        w.writeheader()
        for row in history:
            w.writerow({k: (f"{v:.8g}" if isinstance(v, float) else v) for k, v in row.items()})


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
    norm = read_normalisation(episodes_dir)
    try:
        model_cfg = dataclasses.replace(model_cfg, m=norm.m, n=norm.n)  # the data fix m and n
    except ValueError as exc:
        raise ConfigError(f"model: {exc}") from None
    splits = {s: read_episodes(episodes_dir, s, norm) for s in ("train", "val")}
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
        result.predictor.save(out_dir)
        write_curve(result.history, Path(curve_path) if curve_path is not None else out_dir / CURVE_NAME)
    return result
