"""`ddk synth`: generate the synthetic SUV's CAN logs, DBC, vehicle profile and ground truth."""

from __future__ import annotations

import time
from pathlib import Path
from typing import Annotated

import typer

from pipeline.cli._common import ParamsOption, app, console, load_params, params_file, stage
from pipeline.cli.progress import StageProgress


@app.command()
@stage
def synth(
    params: ParamsOption = None,
    out: Annotated[Path, typer.Option(help="output folder (logs/, truth/, suv.dbc, suv_profile.yaml, recording.json, manifest.json)")] = Path(
        "data/synth"
    ),
    format: Annotated[str | None, typer.Option("--format", help="log format: blf | asc | log | trc (overrides params)")] = None,
    recording: Annotated[str | None, typer.Option("--recording", help="clean | production (overrides params)")] = None,
) -> None:
    """Simulate the synthetic electric SUV and write real CAN logs with its DBC and profile.

    `production` writes what a real drive logs: two buses with colliding IDs, the ADAS computer's own
    (transmitted) frames, checksums and counters with a few faults, a boot clock, and the INS as a
    separate CSV on its own clock (docs/contracts.md, "Synthetic recordings").

    Example: ddk synth --params params.yaml --out data/synth --format blf --recording production
    """
    from pipeline.config import build_section
    from pipeline.synth.stage import SynthConfig, run_synth

    path = params_file(params)
    config = build_section(SynthConfig, path, "synth", {"format": format, "recording": recording})
    _check_logs_are_ours(path, out)
    start = time.perf_counter()
    # Two phases of one bar: simulating the episodes (0-50 %), writing the logs (50-100 %).
    with StageProgress("synth", total=100, unit="%", console=console) as bar:
        phase = {"simulate": (0, f"simulating {config.episodes} episodes"), "write": (50, f"writing {config.format} logs")}

        def step(what: str, fraction: float) -> None:
            base, text = phase[what]
            bar.update(round(base + 50 * fraction), detail=text)

        wrote = run_synth(config, out, progress=step)
    elapsed = time.perf_counter() - start
    frames = sum(wrote["frames"].values())
    console.print(
        f"synth ({config.recording}): {len(wrote['episodes'])} episodes, {wrote['total_km']:.1f} km, "
        f"{wrote['total_duration_s'] / 60:.1f} min driven, {frames:,} frames -> {out} ({elapsed:.1f} s)"
    )


def _check_logs_are_ours(params: Path | None, out: Path) -> None:
    """Under `dvc repro` (a params file with a pipeline: section), synth runs only for the logs it writes; by hand it
    writes wherever --out says."""
    from pipeline.errors import ConfigError
    from pipeline.plan import check_stage

    if check_stage(params) is None:
        return
    logs = Path(str(load_params(params, "ingest").get("logs", "")))
    try:
        logs.resolve().relative_to(out.resolve())
    except ValueError:
        raise ConfigError(
            f"{params}: pipeline.synth is [suv] but ingest.logs ({logs}) are not the synthetic SUV's (under {out}); "
            "set pipeline.synth: [] (`ddk init` writes the pipeline section for a dataset)"
        ) from None
