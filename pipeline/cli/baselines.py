"""`ddk baseline NAME`: fit one comparison model (EDMDc, physics, constant velocity) on the train episodes."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from pipeline.cli._common import ParamsOption, app, console, load_params, params_file, stage
from pipeline.cli.progress import StageProgress


@app.command()
@stage
def baseline(
    name: Annotated[str, typer.Argument(help="Baseline name: a key of params.yaml `baselines:` or a kind (edmdc, physics, constant_velocity).")],
    episodes: Annotated[Path, typer.Option("--episodes", help="Episodes folder (train.parquet, normalisation.json).")],
    out: Annotated[Path | None, typer.Option("--out", help="Model folder to write; default models/NAME.")] = None,
    params: ParamsOption = None,
    profile: Annotated[Path | None, typer.Option("--profile", help="The car's vehicle profile (the physics baseline reads the car from it).")] = None,
) -> None:
    """Fit a baseline on the training split and write its model folder (config.json, weights).

    Example: ddk baseline edmdc --episodes data/episodes --out models/edmdc --params params.yaml
    """
    import numpy as np

    from ddk.baselines.physics import BicycleModel
    from ddk.predictor import Spectral, Summarised
    from pipeline.baselines import run_baseline

    entry = load_params(params_file(params), "baselines").get(name) or {}
    out = out if out is not None else Path("models") / name
    with StageProgress(f"baseline {name}", total=100, unit="%", console=console) as bar:
        model = run_baseline(
            name, episodes, out, dict(entry), progress=lambda what, frac: bar.update(round(100 * frac), detail=what), profile=profile
        )
    summary = model.summary if isinstance(model, Summarised) else {}
    seconds = summary.get("fit_seconds_total")
    console.print(f"{name} ({model.kind}): fitted" + (f" in {seconds:.2f} s" if seconds is not None else ""))
    if isinstance(model, BicycleModel):  # the one baseline with named physical parameters
        console.print("  parameters: " + ", ".join(f"{k}={v:.5g}" for k, v in model.params.as_dict().items()))
    for key in ("one_step_rmse_normalised", "residual_rms", "physical_groups"):
        if summary.get(key):
            console.print(f"  {key}: " + ", ".join(f"{k}={v:.4g}" for k, v in summary[key].items()))
    for warning in (summary.get("plausibility") or {}).get("warnings", []):
        console.print(f"[yellow]warning: {warning}[/]")
    if isinstance(model, Spectral):
        eig = model.eigenvalues
        console.print(f"  eigenvalue moduli: max {np.abs(eig).max():.6f}, min {np.abs(eig).min():.6f} ({len(eig)})")
    console.print(f"wrote {out}")
