"""`ddk evaluate`: multi-step prediction RMSE of models on the stored test windows."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from pipeline.cli._common import ParamsOption, app, console, load_models, params_file, stage
from pipeline.cli.progress import StageProgress


@app.command()
@stage
def evaluate(
    episodes: Annotated[Path, typer.Option("--episodes", help="Episodes folder (windows.parquet, <split>.parquet).")],
    out: Annotated[Path, typer.Option("--out", help="Output folder for metrics, curves and plots.")],
    model: Annotated[list[Path] | None, typer.Option("--model", help="A model directory; repeat for several. Name = folder name.")] = None,
    models_dir: Annotated[
        Path | None, typer.Option("--models", help="A folder of model directories: scores params.yaml's models: (koopman, then baselines) in it.")
    ] = None,
    params: ParamsOption = None,
) -> None:
    """Score each model on the stored evaluation windows at 2 s / 4 s / 10 s.

    Example: ddk evaluate --episodes data/episodes --model models/ddk --model models/edmdc --out results/evaluate
    (or --models models: the models params.yaml lists)
    """
    from pipeline.config import build_section, model_names
    from pipeline.errors import ConfigError
    from pipeline.evaluate import EvaluateConfig, horizon_key, run_evaluate

    path = params_file(params)
    cfg = build_section(EvaluateConfig, path, "evaluate")
    dirs = list(model or []) + ([models_dir / name for name in model_names(path)] if models_dir is not None else [])
    if not dirs:
        raise ConfigError("evaluate: no models (give --model DIR, or --models FOLDER with params.yaml's models: listing some)")
    from pipeline.artifacts.models import load_model, seed_dirs

    models = load_models(dirs, "evaluate")
    seeds = {d.name: {k: load_model(p) for k, p in seed_dirs(d).items()} for d in dirs if seed_dirs(d)}  # train.seeds after the first
    with StageProgress("evaluate", unit="windows scored", console=console) as bar:
        metrics = run_evaluate(episodes, models, out, cfg, progress=lambda i, n: bar.update(i, total=n), seeds=seeds)
    longest = horizon_key(max(cfg.horizons))
    for name, m in metrics.items():
        cells = "  ".join(f"{ch}={v['rmse']:.4g}" if v["rmse"] is not None else f"{ch}=n/a" for ch, v in m[longest].items())
        console.print(f"{name} @ {longest}: {cells}")
    console.print(f"wrote {out}")
