"""`ddk synth`: generate the synthetic SUV's CAN logs, DBC, vehicle profile and ground truth."""

from __future__ import annotations

import time
from pathlib import Path
from typing import Annotated

import typer
from rich.progress import BarColumn, Progress, TaskProgressColumn, TextColumn, TimeElapsedColumn

from pipeline.cli._common import app, build_config, console, load_params, stage


@app.command()
@stage
def synth(
    params: Annotated[Path, typer.Option(help="params.yaml; its `synth` section configures the run")] = Path("params.yaml"),
    out: Annotated[Path, typer.Option(help="output folder (logs/, truth/, suv.dbc, suv_profile.yaml, manifest.json)")] = Path("data/synth"),
    format: Annotated[str | None, typer.Option("--format", help="log format: blf | asc | log | trc (overrides params)")] = None,
) -> None:
    """Simulate the synthetic electric SUV and write real CAN logs with its DBC and profile.

    Example: ddk synth --params params.yaml --out data/synth --format blf
    """
    from pipeline.synth.stage import SynthConfig, run_synth

    mapping = dict(load_params(params, "synth"))
    if format is not None:
        mapping["format"] = format
    config = build_config(SynthConfig, mapping, f"{params}: synth")
    start = time.perf_counter()
    with Progress(TextColumn("{task.description}"), BarColumn(), TaskProgressColumn(), TimeElapsedColumn(), console=console) as bar:
        tasks = {
            "simulate": bar.add_task(f"simulating {config.episodes} episodes", total=1.0),
            "write": bar.add_task(f"writing {config.format} logs", total=1.0),
        }
        manifest = run_synth(config, out, progress=lambda what, f: bar.update(tasks[what], completed=f))
    elapsed = time.perf_counter() - start
    frames = sum(manifest["frames"].values())
    console.print(
        f"synth: {len(manifest['episodes'])} episodes, {manifest['total_km']:.1f} km, "
        f"{manifest['total_duration_s'] / 60:.1f} min driven, {frames:,} frames -> {out} ({elapsed:.1f} s)"
    )
