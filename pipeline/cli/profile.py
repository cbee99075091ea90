"""`ddk profile init|check`: draft a vehicle profile from a CSV export or a DBC; check one against a log."""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Annotated

import typer

from pipeline.cli._common import app, console, stage

profile_app = typer.Typer(name="profile", help="Draft a vehicle profile (init) or check one against a log (check).", no_args_is_help=True)
app.add_typer(profile_app, name="profile")

VEHICLE_KEYS = ("mass", "lf", "lr", "steering_ratio", "steer_range")


@profile_app.command("init")
@stage
def init(
    csv: Annotated[Path | None, typer.Option("--csv", help="A CSV export of the car: its header and columns are read.")] = None,
    dbc: Annotated[Path | None, typer.Option("--dbc", help="The car's DBC: its messages and signals are read.")] = None,
    out: Annotated[Path | None, typer.Option("--out", help="Where to write the draft (default: print it).")] = None,
    name: Annotated[str | None, typer.Option("--name", help="The profile's name (default: the file's stem).")] = None,
    vehicle: Annotated[
        list[str] | None,
        typer.Option("--vehicle", help="KEY=VALUE of the vehicle block, repeatable: mass, lf, lr, steering_ratio, steer_range (|max| rad)."),
    ] = None,
) -> None:
    """Draft a profile: columns or signals with units, best-guess channel mappings marked `# guess`, every key present.

    Example: ddk profile init --csv logs/lap_a.csv --vehicle mass=1350 --vehicle lf=1.02 --vehicle lr=1.58 --out car.yaml
    """
    from pipeline.errors import ConfigError
    from pipeline.profile.draft import draft_from_csv, draft_from_dbc, to_yaml

    if (csv is None) == (dbc is None):
        raise ConfigError("profile init: give exactly one of --csv FILE or --dbc FILE")
    values: dict[str, float] = {}
    for item in vehicle or []:
        key, sep, val = item.partition("=")
        if not sep or key not in VEHICLE_KEYS:
            raise ConfigError(f"--vehicle {item!r}: expected KEY=VALUE with KEY one of {', '.join(VEHICLE_KEYS)}")
        try:
            values[key] = float(val)
        except ValueError:
            raise ConfigError(f"--vehicle {item!r}: {val!r} is not a number") from None
    if csv is not None:
        draft = draft_from_csv(csv, name)
    else:
        assert dbc is not None  # exactly one of the two (checked above)
        draft = draft_from_dbc(dbc, name)
    text = to_yaml(draft, values)
    if out is None:
        sys.stdout.write(text)
        return
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(text)
    guesses = sum("# guess" in line for line in text.splitlines())
    fill = sum("fill in" in line for line in text.splitlines())
    console.print(f"wrote {out}: {guesses} guess(es) to check, {fill} key(s) to fill in")


@profile_app.command("check")
@stage
def check(
    profile: Annotated[Path, typer.Argument(help="The vehicle profile YAML.")],
    log: Annotated[Path, typer.Argument(help="One log (CSV, or CAN with --dbc).")],
    dbc: Annotated[Path | None, typer.Option("--dbc", help="The DBC, for a CAN log.")] = None,
) -> None:
    """Validate a profile against a log: coverage per channel and every yaw jump over 0.5 rad in one 20 ms step.

    Example: ddk profile check car.yaml logs/lap_a.csv
    """
    from pipeline.profile.draft import YAW_JUMP
    from pipeline.profile.draft import check as run_check

    res = run_check(profile, log, dbc)
    print(f"{log}: {res.rows} rows on the 20 ms grid, {res.report['segments']} segment(s)")
    for ch, cov in res.coverage.items():
        flag = "" if cov >= 0.99 else "   <- low"
        print(f"  {ch:9s} coverage {cov:7.2%}{flag}")
    if res.yaw_jumps:
        print(f"  yaw: {len(res.yaw_jumps)} jump(s) over {YAW_JUMP} rad in one step (a wrapped heading? transform: unwrap_rad | unwrap_deg):")
        for t, j in res.yaw_jumps[:10]:
            print(f"    t = {t:9.2f} s  jump {j:+.3f} rad")
        raise typer.Exit(1)
    print("  yaw: no jumps")
