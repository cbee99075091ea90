"""`ddk episodes`: ingested logs -> train/val/test episodes, normalisation, evaluation windows."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer
from rich.progress import Progress

from pipeline.cli._common import app, build_config, console, load_params, stage
from pipeline.episodes import SPLITS, EpisodesConfig, run_episodes


@app.command()
@stage
def episodes(
    ingested: Annotated[Path, typer.Option("--ingested", help="Folder of ingested <log>.parquet files.")],
    out: Annotated[Path, typer.Option("--out", help="Output folder for the episodes.")],
    params: Annotated[Path, typer.Option("--params", help="params.yaml; its `episodes:` section is used.")] = Path("params.yaml"),
) -> None:
    """Split logs into train/val/test episodes (by log), fit the normalisation, draw evaluation windows.

    Example: ddk episodes --ingested data/ingested --out data/episodes --params params.yaml
    """
    cfg = build_config(EpisodesConfig, load_params(params, "episodes"), f"{params}: episodes")
    with Progress(console=console, transient=True) as bar:
        task = bar.add_task("reading logs", total=None)
        report = run_episodes(ingested, out, cfg, progress=lambda i, n: bar.update(task, completed=i, total=n))
    for s in SPLITS:
        sp = report["splits"][s]
        extra = f", {sp['windows']} windows" if "windows" in sp else ""
        console.print(f"{s:5s}: {len(sp['logs'])} logs, {sp['episodes']} episodes, {sp['duration_s']:.0f} s{extra}")
    dropped = report["dropped_segments"]["shorter_than_min_length"]
    console.print(f"dropped {dropped} short segment(s), {report['dropped_samples']['non_finite']} non-finite sample(s)")
    console.print(f"wrote {out}")
