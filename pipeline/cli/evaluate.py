"""`ddk evaluate`: multi-step prediction RMSE of models on the stored test windows."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer
from rich.progress import Progress

from pipeline.cli._common import app, build_config, console, load_models, load_params, stage
from pipeline.evaluate import EvaluateConfig, horizon_key, run_evaluate


@app.command()
@stage
def evaluate(
    episodes: Annotated[Path, typer.Option("--episodes", help="Episodes folder (windows.parquet, <split>.parquet).")],
    model: Annotated[list[Path], typer.Option("--model", help="A model directory; repeat for several. Name = folder name.")],
    out: Annotated[Path, typer.Option("--out", help="Output folder for metrics, curves and plots.")],
    params: Annotated[Path, typer.Option("--params", help="params.yaml; its `evaluate:` section is used.")] = Path("params.yaml"),
) -> None:
    """Score each model on the stored evaluation windows at 2 s / 4 s / 10 s.

    Example: ddk evaluate --episodes data/episodes --model models/ddk --model models/edmdc --out results/evaluate
    """
    cfg = build_config(EvaluateConfig, load_params(params, "evaluate"), f"{params}: evaluate")
    models = load_models(model, "evaluate")
    with Progress(console=console, transient=True) as bar:
        task = bar.add_task("scoring windows", total=None)
        metrics = run_evaluate(episodes, models, out, cfg, progress=lambda i, n: bar.update(task, completed=i, total=n))
    longest = horizon_key(max(cfg.horizons))
    for name, m in metrics.items():
        cells = "  ".join(f"{ch}={v['rmse']:.4g}" if v["rmse"] is not None else f"{ch}=n/a" for ch, v in m[longest].items())
        console.print(f"{name} @ {longest}: {cells}")
    console.print(f"wrote {out}")
