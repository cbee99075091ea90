"""`ddk export onnx|fmu|mpc`: take a trained DDK out of Python (ddk.export; README "Use the model elsewhere")."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Annotated

import typer

from pipeline.cli._common import ParamsOption, app, console, load_models, params_file, stage

if TYPE_CHECKING:  # the model module imports torch: not at CLI start-up (tests/cli/test_startup.py)
    from ddk.model import KoopmanPredictor

export_app = typer.Typer(name="export", help="Export a trained DDK: ONNX graph, FMI co-simulation FMU, DDK-MPC's QP for C.", no_args_is_help=True)
app.add_typer(export_app, name="export")

ModelOption = Annotated[Path, typer.Option("--model", help="The trained Koopman model directory (e.g. models/ddk).")]


def _koopman(model: Path, command: str, carries_lag: bool = False) -> KoopmanPredictor:
    from ddk.model import KoopmanPredictor
    from ddk.seed_mean import SeedMean
    from pipeline.errors import ModelFileError

    loaded = load_models([model], command)[model.name]
    if isinstance(loaded, SeedMean):
        raise ModelFileError(
            model,
            f"{command}: the model is the mean of {len(loaded.members)} trainings (train.members), which the exports do not carry yet; "
            "train it with train.members: 1 to export it",
        )
    if not isinstance(loaded, KoopmanPredictor):
        raise ModelFileError(model, f"a {loaded.kind!r} model is not a Koopman model: only those export")
    if loaded.input_lag is not None and not carries_lag:  # a format that cannot carry the lag's state
        raise ModelFileError(
            model,
            f"{command}: the model's inputs are lagged commands (model.input_lag_s {list(loaded.config.input_lag_s)}), which the ONNX graph and the FMU carry and the C DDK-MPC does not yet",
        )
    if not loaded.normalisation.affine:  # the exports apply center and scale alone
        raise ModelFileError(
            model,
            f"{command}: the model is in {loaded.normalisation.coordinates} coordinates (model.coordinates), whose map from the states "
            "the exports do not carry yet; train it with model.coordinates: velocities to export it",
        )
    return loaded


@export_app.command("onnx")
@stage
def onnx(
    model: ModelOption,
    out: Annotated[Path, typer.Option("--out", help="The .onnx file to write.")],
) -> None:
    """The one-step map (encoder, linear step, read-out, kinematic pose) as ONNX, SI in and out.

    Example: ddk export onnx --model models/ddk --out results/export/ddk.onnx
    """
    from ddk.export.onnx import export_onnx

    loaded = _koopman(model, "export onnx", carries_lag=True)  # the graph carries the actuators' lag in its latent
    if loaded.pose_weights is not None:
        console.print(f"the model's pose read-out is chosen per horizon step; the one-step map carries one: the {loaded.step_pose} pose")
    path = export_onnx(loaded, out)
    console.print(f"wrote {path} ({path.stat().st_size / 1024:.0f} KiB)")


@export_app.command("fmu")
@stage
def fmu(
    model: ModelOption,
    out: Annotated[Path, typer.Option("--out", help="The .fmu file to write.")],
) -> None:
    """An FMI co-simulation FMU (20 ms step) built from generated C.

    Example: ddk export fmu --model models/ddk --out results/export/ddk.fmu
    """
    from ddk.export.fmu import export_fmu

    loaded = _koopman(model, "export fmu", carries_lag=True)  # a sealed folder of a Koopman model, checked as every stage checks it
    if loaded.pose_weights is not None:
        console.print(f"the model's pose read-out is chosen per horizon step; the FMU's step carries one: the {loaded.step_pose} pose")
    path = export_fmu(model, out)
    console.print(f"wrote {path} ({path.stat().st_size / 1024:.0f} KiB)")


@export_app.command("mpc")
@stage
def mpc(
    model: ModelOption,
    episodes: Annotated[
        Path, typer.Option("--episodes", help="Episodes folder: the normalisation and the training segments the read-out is fitted on.")
    ],
    out: Annotated[Path, typer.Option("--out", help="The DDK-MPC file to write (docs/contracts.md).")],
    params: ParamsOption = None,
    horizon: Annotated[int | None, typer.Option("--horizon", help="N_p = N_c; default the first of track.horizons.")] = None,
    plant: Annotated[str, typer.Option("--plant", help="Whose actuator ranges: suv | identified (as ddk track).")] = "suv",
    physics: Annotated[Path | None, typer.Option("--physics", help="The physics baseline's model directory (--plant identified).")] = None,
    profile: Annotated[Path | None, typer.Option("--profile", help="The car's vehicle profile (--plant identified).")] = None,
) -> None:
    """DDK-MPC's fixed condensed QP, weights, bounds, normalisation and encoder for the C step (ddk/export/c).

    The track stage's default (output linearised, pose kinematic) re-linearises every step; the fixed-QP
    form of its least-squares sibling, C_ls with the pose read from z, is exported (it is not the default's
    moves: docs/2026-12-24-chatter-cause.md).

    Example: ddk export mpc --model models/ddk --episodes data/episodes --out results/export/ddk_mpc.bin
    """
    from ddk.export.mpc import export_mpc
    from pipeline.config import build_section
    from pipeline.errors import ConfigError
    from pipeline.track import TrackConfig, load_test_references, load_training_segments
    from pipeline.track.car import tracked_car
    from pipeline.track.controllers import Setup, ddk_tracker

    cfg = build_section(TrackConfig, params_file(params), "track")
    output = cfg.output
    if output == "linearised":
        if cfg.pose != "kinematic":
            raise ConfigError("track.output linearised re-linearises the read-out every step: no fixed QP to export (use least_squares or paper)")
        console.print("track.output linearised re-linearises each step; exporting the fixed-QP form of output least_squares (C_ls)")
        output = "least_squares"
    net = _koopman(model, "export mpc")
    _, norm = load_test_references(episodes, cfg)
    setup = Setup(
        cfg, tracked_car(plant, physics, profile, cfg.dt_sim), norm, net, load_training_segments(episodes) if output == "least_squares" else None
    )
    n_p = horizon if horizon is not None else cfg.horizons[0]
    pose = "latent" if output == "least_squares" else None
    if cfg.output == "least_squares" and cfg.pose == "kinematic":
        console.print("track.pose kinematic re-linearises each step; exporting its fixed-QP form, the pose read from z (ddk_latent_pose)")
    try:
        path = export_mpc(ddk_tracker(setup, n_p, output, pose), net, out)
    except ValueError as exc:
        raise ConfigError(f"export mpc: {exc}") from None
    console.print(f"wrote {path} (N_p = N_c = {n_p}, {path.stat().st_size / 1024:.0f} KiB); run it with ddk/export/c/mpc_step.c")
