"""`ddk report`: the Markdown report (findings, RMSE tables, plots, replay, tracking, ingest quality, provenance)."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from pipeline.cli._common import ParamsOption, app, console, params_file, stage


@app.command()
@stage
def report(
    evaluate: Annotated[Path, typer.Option("--evaluate", help="Output folder of `ddk evaluate`.")],
    out: Annotated[Path, typer.Option("--out", help="Output folder; report.md and its plots go here.")],
    params: ParamsOption = None,
    ingest_report: Annotated[Path | None, typer.Option("--ingest-report", help="The ingest stage's output folder (or its report.json).")] = None,
    models: Annotated[list[Path] | None, typer.Option("--models", help="A folder of model directories (or one model dir); repeatable.")] = None,
    replay: Annotated[
        Path | None, typer.Option("--replay", help="The replay stage's output folder (or its summary.json); absent = the stage did not run.")
    ] = None,
    track: Annotated[
        Path | None, typer.Option("--track", help="The track stage's output folder (or its metrics.json); absent = the stage did not run.")
    ] = None,
) -> None:
    """Write a report a person reads from the evaluation outputs.

    Example: ddk report --evaluate results/evaluate --ingest-report data/ingested/report.json
    --models models --params params.yaml --out results/report
    """
    from pipeline.report import run_report

    path = run_report(evaluate, ingest_report, models, params_file(params), out, replay=replay, track=track)
    console.print(f"wrote {path}")
