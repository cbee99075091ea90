"""Tiny real model folders (untrained, seeded, sealed as the train stage seals them) for tests that need a model file, not a good model."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np


def tiny_koopman(
    directory: Path,
    kind: str = "ddk",
    seed: int = 0,
    pose_weights: np.ndarray | None = None,
    input_lag_s: tuple[float, ...] | None = None,
    pose_scale: tuple[float, float] | None = None,
) -> Path:
    """An untrained Koopman model of variant `kind` (ddk, ddk_paper, wddk, deepedmd, lran) saved by ddk.model.save;
    pose kinematic, or with `pose_weights` pose auto with that per-step read-out (ddk.pose_readout); the actuators'
    lag model.input_lag_s's default unless `input_lag_s` is given (() = none); `pose_scale`: the kinematic pose's
    velocity scale (train.pose_scale)."""
    import torch

    from ddk.model import KoopmanNet, ModelConfig, save
    from ddk.normalise import Normalisation
    from pipeline.artifacts.models import writer
    from pipeline.channels import STATE

    torch.manual_seed(seed)
    cfg = ModelConfig(K=8, encoder_hidden=(8,), decoder_hidden=(8,), pose="kinematic" if pose_weights is None else "auto")
    if input_lag_s is not None:
        cfg = dataclasses.replace(cfg, input_lag_s=tuple(input_lag_s))
    norm = Normalisation(tuple(STATE), ("steer", "pedal"), np.zeros(6), np.ones(6), np.zeros(2), np.ones(2))
    with writer(Path(directory), "train") as w:
        save(KoopmanNet(cfg, kind=kind), norm, w.path, pose_weights=pose_weights, pose_scale=None if pose_scale is None else np.array(pose_scale))
    return Path(directory)


def tiny_mean(directory: Path, members: int = 2, input_lag_s: tuple[float, ...] | None = None) -> Path:
    """A mean of `members` untrained DDKs (train.members; ddk.seed_mean) laid out as the train stage lays it out: the
    first member's folder (seed 0) with the others in members/<j> (seed 1000 j), the first's training summary listing
    them, the whole sealed again."""
    import json

    from ddk.modelfile import write_config
    from tests.helpers.artifacts import seal

    directory = Path(directory)
    tiny_koopman(directory, input_lag_s=input_lag_s)
    for j in range(1, members):
        tiny_koopman(directory / "members" / str(j), seed=1000 * j, input_lag_s=input_lag_s)
    cfg = json.loads((directory / "config.json").read_text())
    cfg["training"] = {
        **cfg.get("training", {}),
        "members": {
            "train_minutes": 2.4,
            "below_minutes": 30.0,
            "members": members,
            "seeds": [1000 * j for j in range(members)],
            "folders": [f"members/{j}" for j in range(1, members)],
        },
    }
    (directory / "manifest.json").unlink()  # sealed again below, after config.json's checksums
    write_config(directory, cfg)
    return seal(directory, "train")
