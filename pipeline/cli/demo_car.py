"""`ddk demo-car`: CSV logs of a simulated compact car (not the synthetic SUV), exported as a foreign logger would."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from pipeline.cli._common import app, console, stage


@app.command("demo-car")
@stage
def demo_car(
    out: Annotated[Path, typer.Option("--out", help="Folder for <name>.csv per log and truth.json.")],
    logs: Annotated[list[str] | None, typer.Option("--log", help="Log names (repeatable; default lap_a, lap_b).")] = None,
    duration_s: Annotated[float, typer.Option("--duration", help="Seconds per log.")] = 300.0,
    seed: Annotated[int, typer.Option("--seed", help="Seed of the routes and the driver.")] = 5,
) -> None:
    """Write CSV logs of a compact car to try `ddk profile init` and the pipeline on a car that is not the SUV.

    The export: `# `-prefixed header, 25 Hz, heading wrapped to +-pi, road-wheel angle [deg], throttle %, brake kPa.
    truth.json holds the car's real parameters (the pipeline never reads it).

    Example: ddk demo-car --out mycar
    """
    from pipeline.demo_car import write_logs

    paths = write_logs(out, tuple(logs or ("lap_a", "lap_b")), duration_s, seed)
    console.print(f"wrote {', '.join(str(p) for p in paths)} and {out / 'truth.json'}")
