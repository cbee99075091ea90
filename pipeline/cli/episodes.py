"""`ddk episodes`: ingested logs -> train/val/test episodes, normalisation, evaluation windows."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from pipeline.cli._common import ParamsOption, app, console, params_file, stage
from pipeline.cli.progress import StageProgress


@app.command()
@stage
def episodes(
    ingested: Annotated[Path, typer.Option("--ingested", help="Folder of ingested <log>.parquet files.")],
    out: Annotated[Path, typer.Option("--out", help="Output folder for the episodes.")],
    params: ParamsOption = None,
) -> None:
    """Split logs into train/val/test episodes (by log, by time or pinned), fit the normalisation, draw evaluation windows.

    Example: ddk episodes --ingested data/ingested --out data/episodes --params params.yaml
    """
    from pipeline.config import build_section
    from pipeline.episodes.biases import biases_line
    from pipeline.episodes.stage import SPLITS, EpisodesConfig, run_episodes

    path = params_file(params)
    cfg = build_section(EpisodesConfig, path, "episodes")
    with StageProgress("episodes", unit="logs read", console=console) as bar:
        report = run_episodes(ingested, out, cfg, progress=lambda i, n: bar.update(i, total=n))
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
    if "sensor_biases" in report:
        console.print(biases_line(report["sensor_biases"]))
    if report["logs_not_in_any_split"]:
        console.print(f"[yellow]logs in no split (episodes.split names none of them): {', '.join(report['logs_not_in_any_split'])}[/]")
    console.print(f"wrote {out}")
