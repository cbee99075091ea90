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
    """Split logs into train/val/test episodes (by log, by time or pinned), fit the normalisation, draw evaluation windows.

    Example: ddk episodes --ingested data/ingested --out data/episodes --params params.yaml
    """
    section = load_params(params, "episodes") if params.exists() else {}  # no params.yaml: the defaults, as ddk ingest
    cfg = build_config(EpisodesConfig, section, f"{params}: episodes")
    with Progress(console=console, transient=True) as bar:
        task = bar.add_task("reading logs", total=None)
        report = run_episodes(ingested, out, cfg, progress=lambda i, n: bar.update(task, completed=i, total=n))
    for s in SPLITS:
        sp = report["splits"][s]
        extra = f", {sp['windows']} windows" if "windows" in sp else ""
        console.print(f"{s:5s}: {len(sp['logs'])} logs, {sp['episodes']} episodes, {sp['duration_s']:.0f} s{extra}")
    dropped = report["dropped_segments"]["shorter_than_min_length"]
    ds = report["dropped_samples"]
    console.print(
        f"split by {report['split']['by']}; dropped {dropped} short segment(s), {ds['non_finite']} non-finite, "
        f"{ds['standstill']} standstill, {ds['guard_gap']} guard-gap sample(s)"
    )
    if report["logs_not_in_any_split"]:
        console.print(f"[yellow]logs in no split (episodes.split names none of them): {', '.join(report['logs_not_in_any_split'])}[/]")
    console.print(f"wrote {out}")
