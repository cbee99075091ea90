"""`ddk train`: episodes -> a DDK (or comparison variant) model directory and its training curve."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

from ddk.model import ModelConfig
from ddk.train import TrainConfig
from pipeline.cli._common import app, build_config, console, load_params, stage
from pipeline.train import run_train


@app.command()
@stage
def train(
    episodes: Annotated[Path, typer.Option("--episodes", help="Episodes folder (train/val Parquet, normalisation.json).")],
    out: Annotated[Path, typer.Option("--out", help="Model directory to write.")],
    params: Annotated[Path, typer.Option("--params", help="params.yaml; its `model:` and `train:` sections are used.")] = Path("params.yaml"),
    variant: Annotated[str, typer.Option("--variant", help="ddk | wddk | deepedmd | lran")] = "ddk",
    curve: Annotated[Path | None, typer.Option("--curve", help="Training-curve CSV (default: inside the model directory).")] = None,
    max_minutes: Annotated[float | None, typer.Option("--max-minutes", help="Override train.max_minutes (e.g. shorter runs for variants).")] = None,
) -> None:
    """Train a Koopman model on the training episodes, early-stopped on the validation episodes.

    Example: ddk train --episodes data/episodes --out models/ddk --params params.yaml --curve results/train/ddk.csv
    """
    model_cfg = build_config(ModelConfig, load_params(params, "model"), f"{params}: model")
    train_params = dict(load_params(params, "train"))
    overrides = (train_params.pop("variants", None) or {}).get(variant, {}) or {}
    train_params.update(overrides)
    if max_minutes is not None:
        train_params = {**train_params, "max_minutes": max_minutes}
    train_cfg = build_config(TrainConfig, train_params, f"{params}: train")
    columns = (
        TextColumn("[bold]{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TextColumn("train {task.fields[train]:.4g}  val {task.fields[val]:.4g}"),
        TimeElapsedColumn(),
    )
    with Progress(*columns, console=console, transient=True) as bar:
        task = bar.add_task(f"training {variant}", total=train_cfg.epochs, train=float("nan"), val=float("nan"))
        result = run_train(
            episodes,
            out,
            model_cfg,
            train_cfg,
            variant,
            progress=lambda row: bar.update(task, completed=row["epoch"], train=row["train_loss"], val=row["val_loss"]),
            curve_path=curve,
        )
    s = result.summary
    best = s["best_val_loss"] if s["best_val_loss"] is not None else float("nan")
    mod = abs(result.predictor.eigenvalues)
    console.print(
        f"{variant}: {s['epochs_run']} epochs, {s['steps']} steps in {s['seconds']:.0f} s on {s['device']} "
        f"(stopped by {s['stopped_by']}); best val loss {best:.4g} at epoch {s['best_epoch']}; "
        f"max |mu| {mod.max():.5f}"
    )
    console.print(f"wrote {out}" + (f" and {curve}" if curve else ""))
