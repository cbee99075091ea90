"""`ddk track`: closed-loop P2P tracking on the synthetic SUV, DDK-MPC against LTV-MPC and Pure Pursuit."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from pipeline.cli._common import ParamsOption, app, console, load_models, params_file, stage
from pipeline.cli.progress import StageProgress
from pipeline.errors import ModelFileError


@app.command()
@stage
def track(
    episodes: Annotated[Path, typer.Option("--episodes", help="Episodes folder (test.parquet, normalisation.json).")],
    out: Annotated[Path, typer.Option("--out", help="Output folder: metrics.json, report.md, plots.")],
    model: Annotated[Path | None, typer.Option("--model", help="DDK model directory (needed for controller 'ddk').")] = None,
    params: ParamsOption = None,
    plant: Annotated[
        str, typer.Option("--plant", help="suv: the synthetic SUV's true plant | identified: the physics model fitted to this car.")
    ] = "suv",
    physics: Annotated[Path | None, typer.Option("--physics", help="The physics baseline's model directory (the identified plant).")] = None,
    profile: Annotated[
        Path | None, typer.Option("--profile", help="The car's vehicle profile (mass, lf, lr, steering ratio, actuator ranges).")
    ] = None,
) -> None:
    """Track test-split references (and, on the synthetic SUV, a hand-made two-bend course) with each controller and horizon.

    Example: ddk track --plant identified --physics models/physics --profile car.yaml --episodes data/episodes --model models/ddk --out results/track
    """
    from ddk.model import KoopmanPredictor
    from ddk.predictor import LatentLinearModel, subsystem_of
    from ddk.seed_mean import SeedMean
    from pipeline.config import build_section
    from pipeline.errors import ConfigError
    from pipeline.plan import check_stage
    from pipeline.synth.stage import SynthConfig
    from pipeline.track import (
        TrackConfig,
        hand_made_course,
        load_test_references,
        load_training_segments,
        run_track,
        summary_table,
        write_outputs,
        write_skipped,
    )
    from pipeline.track.car import PlantNotIdentified, tracked_car
    from pipeline.track.envelope import training_box
    from pipeline.track.sensors import SensorView

    path = params_file(params)
    cfg = build_section(TrackConfig, path, "track")
    declared = check_stage(path)  # under `dvc repro`: the declared plant is the one driven
    if declared is not None and declared.track != plant:
        raise ConfigError(f"{path}: pipeline.track is {[declared.track] if declared.track else []} but track runs with --plant {plant}")
    # the SUV's controllers see it through the sensors its recording logged (params `synth`); none where all are off
    sensors = SensorView.from_synth(build_section(SynthConfig, path, "synth")) if plant == "suv" else None
    try:
        car = tracked_car(plant, physics, profile, cfg.dt_sim, sensors)
    except PlantNotIdentified as exc:
        # The data do not identify the car: an outcome of the data, not a fault of the run. Recorded as the
        # stage's output (the report says it), so `dvc repro` still reaches the report of what did run.
        write_skipped(out, {"kind": plant, "name": "identified plant (not identified)", "model": str(physics)}, str(exc))
        console.print(f"track skipped: {exc}")
        console.print(f"wrote {out}")
        return
    net: LatentLinearModel | None = None
    if "ddk" in cfg.controllers:
        if model is None:
            raise ModelFileError("--model", "controller 'ddk' needs a model directory")
        loaded = load_models([model], "track")[model.name]
        if not isinstance(loaded, LatentLinearModel):  # DDK-MPC needs a latent LTI model: A, B and encode
            raise ModelFileError(model, f"a {loaded.kind!r} model has no latent linear model (A, B, encoder) for DDK-MPC")
        if cfg.output == "paper" and subsystem_of(loaded) is None:
            raise ModelFileError(model, f"track.output: paper needs the state inside the latent; {loaded.kind!r} has none")
        net = loaded
    refs, norm = load_test_references(episodes, cfg)
    # a model in curvature coordinates (model.coordinates) carries its own normalisation: DDK-MPC plans in it
    model_norm = net.normalisation if isinstance(net, (KoopmanPredictor, SeedMean)) and not net.normalisation.affine else None
    needs_readout = "ddk" in cfg.controllers and (cfg.output == "least_squares" or cfg.compare_outputs)
    training = load_training_segments(episodes)  # the read-out's data, and the envelope the references are placed in
    segments = training if needs_readout else None
    if cfg.hand_made and car.kind == "suv":  # the course is driven open loop on the SUV itself
        refs.append(car.seen(hand_made_course(dt_sim=cfg.dt_sim, preview_steps=max(cfg.horizons))))
    console.print(f"track on the {car.name}: {len(refs)} reference(s)")
    with StageProgress("track", unit="runs (controller x horizon x reference)", console=console) as bar:
        metrics, traces = run_track(
            refs,
            cfg,
            model=net,
            normalisation=model_norm or norm,
            ltv_normalisation=norm if model_norm is not None else None,
            readout_data=segments,
            car=car,
            envelope=training_box(training, norm.control_names[1]) if training else None,
            train_segments=training,
            progress=lambda done, total, what: bar.update(done, total=total, detail=f"now {what}"),
        )
    write_outputs(out, metrics, traces, refs)
    console.print(summary_table(metrics))
    console.print(f"wrote {out}")
