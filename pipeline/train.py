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
from typing import TYPE_CHECKING

import numpy as np

from ddk.channels import DT
from ddk.model import VARIANTS, ModelConfig, variant_config
from ddk.model_config import resolve_coordinates
from ddk.normalise import Normalisation
from ddk.seed_mean import MEMBERS, member_seeds
from ddk.train import TrainConfig, TrainResult, train
from pipeline.artifacts import models
from pipeline.artifacts.episodes import EpisodesFolder
from pipeline.errors import ConfigError, InputError

if TYPE_CHECKING:
    from ddk.baselines.physics import BicycleModel


def read_episodes(episodes: EpisodesFolder, split: str) -> list[tuple[np.ndarray, np.ndarray]]:
    """One split as a list of (states (T, 6), controls (T, 2)) arrays, physical, episode order (checked by the layer)."""
    return [(e.states, e.controls) for e in episodes.episodes(split)]


SEEDS = "seeds"  # a model folder's other seeds: <model>/seeds/<seed>/, each a sealed model folder


def run_seeds(cfg: TrainConfig) -> tuple[int, ...]:
    """The seeds the stage trains: train.seeds; a params file that sets only the older train.seed (not 0)
    trains that one seed, and one that sets both must agree on the first."""
    if cfg.seed and cfg.seeds == (0,):
        return (cfg.seed,)
    if cfg.seed and cfg.seed != cfg.seeds[0]:
        raise ConfigError(f"train.seed {cfg.seed} and train.seeds {list(cfg.seeds)} disagree: give train.seeds only")
    return cfg.seeds


def seed_dir(out_dir: Path, seed: int) -> Path:
    """Where the model of a seed after the first goes: inside the first's folder, so `dvc repro` tracks it with it."""
    return Path(out_dir) / SEEDS / str(seed)


def physics_start(
    train_episodes: list[tuple[np.ndarray, np.ndarray]],
    model_cfg: ModelConfig,
    train_cfg: TrainConfig,
    variant: str,
    physics: Path | None,
    norm: Normalisation,
) -> tuple[tuple[np.ndarray, np.ndarray] | None, dict, BicycleModel | None]:
    """train.physics_start_minutes: with less training data than that, DDK's state block starts at the
    fitted bicycle's linearisation (`ddk.physics_prior`). Returns (A, B) or None, the decision as
    the model file records it (`training.physics_start`), and the bicycle it loaded (None when not used), so
    that the caller does not read the model file again."""
    minutes = sum(len(s) for s, _ in train_episodes) * DT / 60
    rule = {"train_minutes": round(minutes, 3), "below_minutes": train_cfg.physics_start_minutes}
    if train_cfg.physics_start_minutes <= 0:
        return None, rule | {"used": False, "why": "off (train.physics_start_minutes 0)"}, None
    if not minutes < train_cfg.physics_start_minutes:
        return None, rule | {"used": False, "why": "enough training data"}, None
    if variant_config(model_cfg, variant).state_dynamics != "coupled" or not VARIANTS[variant].concat_state:
        return None, rule | {"used": False, "why": f"{variant} has no coupled state block"}, None
    if resolve_coordinates(variant_config(model_cfg, variant), minutes)[0].coordinates != "velocities":
        return None, rule | {"used": False, "why": "the bicycle's linearisation is in velocities, the model in curvature coordinates"}, None
    if physics is None:
        return None, rule | {"used": False, "why": "no physics model given (ddk train --physics)"}, None
    from ddk.baselines.physics import load
    from ddk.physics_prior import state_block, velocity_rows

    bicycle = load(physics)  # a bad file: its ModelFileError names it (exit 2 at the CLI)
    ident = bicycle.summary.get("identification", {})
    if not ident.get("identified", True):
        return None, rule | {"used": False, "why": f"the physics model does not identify the car ({ident.get('why')})"}, None
    try:
        block = state_block(bicycle, norm)
    except ValueError as exc:
        raise InputError(physics, str(exc)) from None
    # the velocity rows only; the pose rows start as a fresh net's (velocity_rows says why)
    return (
        velocity_rows(block),
        rule
        | {
            "used": True,
            "physics": str(physics),
            "vx_ref": block.vx_ref,
            "pedal_trim": block.pedal_trim,
            "pull_weight": train_cfg.physics_weight,
        },
        bicycle,
    )


def run_train(
    episodes_dir: Path,
    out_dir: Path,
    model_cfg: ModelConfig,
    train_cfg: TrainConfig,
    variant: str = "ddk",
    progress: Callable[[dict[str, float]], None] | None = None,
    curve_path: Path | None = None,
    physics: Path | None = None,
) -> TrainResult:
    """Train `variant` on the episodes in `episodes_dir`, once per seed of `run_seeds`; write the first seed's
    model to `out_dir` (as with one seed) and each other seed's to `seed_dir(out_dir, seed)`. Returns the first's.

    The curve goes to `curve_path`, or into the model directory when none is given
    (dvc.yaml names it separately, as a plot, so that it does not overlap the model output); the other seeds'
    curves go into their own folders.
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
    start, start_record, bicycle = physics_start(splits["train"], model_cfg, train_cfg, variant, physics, norm)
    logged = {s: len(e) for s, e in splits.items()}  # the episodes the data hold (the summary's count)
    if bicycle is not None and train_cfg.physics_steer_gain > 0:
        from ddk.physics_prior import simulated_episodes

        # the bicycle's own driving past the envelope, beside the logged data (issue 26 item 3's experiment)
        sim = simulated_episodes(bicycle, splits["train"], train_cfg.physics_steer_gain, 2 * need)
        splits["train"] = [*splits["train"], *sim]
        start_record["simulated_episodes"] = len(sim)
        start_record["steer_gain"] = train_cfg.physics_steer_gain
    seeds = run_seeds(train_cfg)
    count, member_record = members(start_record["train_minutes"], train_cfg, variant)
    first: TrainResult | None = None
    for k, seed in enumerate(seeds):
        trained: list[TrainResult] = []
        for j, member in enumerate(member_seeds(seed, count) if count > 1 else (seed,)):
            try:
                result = train(
                    model_cfg,
                    dataclasses.replace(train_cfg, seed=member),
                    splits["train"],
                    splits["val"],
                    norm,
                    variant,
                    progress if count == 1 or progress is None else _member_progress(progress, j, count, train_cfg.epochs),
                    start,
                )
            except ValueError as exc:
                raise ConfigError(f"train: {exc}") from None
            result.summary["episodes"] = logged  # simulated ones (physics_steer_gain) are counted under physics_start
            result.summary["train_minutes"] = start_record["train_minutes"]
            result.summary["physics_start"] = start_record
            result.predictor.training = dict(result.summary)
            trained.append(result)
        if count > 1:  # the first member's folder lists the others (ddk.seed_mean.load reads them back as one model)
            trained[0].summary[MEMBERS] = member_record | {
                "seeds": [r.summary["seed"] for r in trained],
                "folders": [f"{MEMBERS}/{j}" for j in range(1, count)],
            }
            trained[0].predictor.training = dict(trained[0].summary)
        if int(os.environ.get("RANK", "0")) == 0:  # under torchrun every rank holds the same model; one writes
            # the first seed's folder is rewritten first: that drops any older run's seeds/ and members/ inside it
            where, curve = (out_dir, curve_path) if k == 0 else (seed_dir(out_dir, seed), None)
            for j, result in enumerate(trained):
                folder = where if j == 0 else where / MEMBERS / str(j)
                with models.writer(folder, "train") as w:  # a sealed model folder, renamed into place
                    result.predictor.save(w.path)
                    if curve is None or j > 0:
                        models.write_training_curve(result.history, w.path / models.TRAINING_CURVE)
            if curve is not None:
                models.write_training_curve(trained[0].history, Path(curve))
        first = first or trained[0]
    assert first is not None  # TrainConfig holds at least one seed
    return first


def _member_progress(progress: Callable[[dict[str, float]], None], j: int, count: int, epochs: int) -> Callable[[dict[str, float]], None]:
    """Member j's epochs as the stage's: counted on from the members before it (each budgeted `epochs`), out of
    count x epochs (`epochs_total`), with `member` (1-based) for the progress line."""
    return lambda row: progress({**row, "epoch": j * epochs + row["epoch"], "epochs_total": count * epochs, "member": j + 1, "members": count})


def members(train_minutes: float, cfg: TrainConfig, variant: str) -> tuple[int, dict]:
    """How many trainings `variant`'s model is the mean of (train.members below train.members_below_minutes of
    training data; 1: one training, the comparison variants always), and the record of the choice."""
    record = {"train_minutes": round(train_minutes, 3), "below_minutes": cfg.members_below_minutes, "members": cfg.members}
    if variant != "ddk" or cfg.members < 2 or not train_minutes < cfg.members_below_minutes:
        return 1, record
    return cfg.members, record
