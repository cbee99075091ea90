"""`ddk train`: episodes -> a DDK (or comparison variant) model directory and its training curve."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from pipeline.cli._common import ParamsOption, app, console, load_params, params_file, stage
from pipeline.cli.progress import StageProgress


@app.command()
@stage
def train(
    episodes: Annotated[Path, typer.Option("--episodes", help="Episodes folder (train/val Parquet, normalisation.json).")],
    out: Annotated[Path, typer.Option("--out", help="Model directory to write.")],
    params: ParamsOption = None,
    variant: Annotated[str, typer.Option("--variant", help="ddk | wddk | deepedmd | lran")] = "ddk",
    curve: Annotated[Path | None, typer.Option("--curve", help="Training-curve CSV (default: inside the model directory).")] = None,
    max_minutes: Annotated[float | None, typer.Option("--max-minutes", help="Override train.max_minutes (e.g. shorter runs for variants).")] = None,
    physics: Annotated[
        Path | None,
        typer.Option("--physics", help="Fitted physics baseline: DDK's state block starts there on little data (train.physics_start_minutes)."),
    ] = None,
) -> None:
    """Train a Koopman model on the training episodes, early-stopped on the validation episodes.

    Example: ddk train --episodes data/episodes --out models/ddk --params params.yaml --curve results/train/ddk.csv
    """
    from ddk.model import ModelConfig
    from ddk.train import TrainConfig
    from pipeline.config import build_section
    from pipeline.train import run_train

    path = params_file(params)
    model_cfg = build_section(ModelConfig, path, "model")
    train_params = load_params(path, "train")
    variant_params = (train_params.pop("variants", None) or {}).get(variant, {}) or {}  # the variant's keys over the section's
    train_cfg = build_section(TrainConfig, path, "train", {"max_minutes": max_minutes}, mapping={**train_params, **variant_params})
    with StageProgress(f"train {variant}", total=train_cfg.epochs, unit="epochs", console=console, left="upper") as bar:

        def epoch_done(row: dict[str, float]) -> None:
            member = f"member {int(row['member'])}/{int(row['members'])}, " if "member" in row else ""  # train.members
            bar.update(
                row["epoch"],
                total=int(row.get("epochs_total", train_cfg.epochs)),
                detail=f"{member}train loss {row['train_loss']:.4g}, val loss {row['val_loss']:.4g}",
            )

        result = run_train(episodes, out, model_cfg, train_cfg, variant, progress=epoch_done, curve_path=curve, physics=physics)
    s = result.summary
    best = s["best_val_loss"] if s["best_val_loss"] is not None else float("nan")
    mod = abs(result.predictor.eigenvalues)
    console.print(
        f"{variant}: {s['epochs_run']} epochs, {s['steps']} steps in {s['seconds']:.0f} s on {s['device']} "
        f"(stopped by {s['stopped_by']}); best val loss {best:.4g} at epoch {s['best_epoch']}; "
        f"max |mu| {mod.max():.5f}"
    )
    ps = s["physics_start"]
    console.print(
        f"training data: {ps['train_minutes']:.1f} min, {s['train_windows']} windows; state block started at the fitted bicycle: "
        + ("yes" if ps["used"] else f"no ({ps['why']})")
    )
    if "members" in s:  # train.members: the model is the mean of several trainings (ddk.seed_mean)
        mem = s["members"]
        console.print(
            f"{variant} is the mean of {len(mem['seeds'])} trainings (seeds {', '.join(map(str, mem['seeds']))}): less than "
            f"train.members_below_minutes {mem['below_minutes']:g} of training data; the line above is the first's"
        )
    console.print(f"wrote {out}" + (f" and {curve}" if curve else ""))
