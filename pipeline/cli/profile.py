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
# What a dropped table row's reason means to someone reading the check (ingest's report.json has the counts)
_WHY = {"garbage_line": " (no number as its time, or not a row)", "bad_timestamp": " (time not a finite number)"}


@profile_app.command("init")
@stage
def init(
    csv: Annotated[Path | None, typer.Option("--csv", help="A CSV export of the car: its header and columns are read.")] = None,
    dbc: Annotated[Path | None, typer.Option("--dbc", help="The car's DBC: its messages and signals are read.")] = None,
    log: Annotated[
        Path | None, typer.Option("--log", help="With --dbc: a CAN log of the car (its buses; a CSV export beside it is a second source).")
    ] = None,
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
    if log is not None and dbc is None:
        raise ConfigError("profile init: --log is a CAN log read with --dbc (a CSV export is drafted with --csv)")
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
        draft = draft_from_dbc(dbc, name, log)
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
    log: Annotated[
        Path, typer.Argument(help="What `ddk ingest` takes: a log (CSV, or CAN with --dbc), a folder of logs, a drive folder, a folder of drives.")
    ],
    dbc: Annotated[Path | None, typer.Option("--dbc", help="The DBC, for CAN logs.")] = None,
) -> None:
    """Validate a profile as ingest reads it: per drive, coverage per channel and per source, each table source's
    clock offset, the rows dropped (bad times among them), and every yaw jump over 0.5 rad in one 20 ms step.

    Exit 1 when a yaw jumps (a wrapped heading the profile does not unwrap).

    Example: ddk profile check car.yaml logs/lap_a.csv; ddk profile check car.yaml drives/ --dbc car.dbc
    """
    from pipeline.profile.draft import YAW_JUMP
    from pipeline.profile.draft import check as run_check

    results = run_check(profile, log, dbc)
    jumped = False
    for res in results:
        print(
            f"{res.drive} ({res.log}): {res.rows} rows on the 20 ms grid, {res.report['segments']} segment(s), "
            f"{res.time_covered:.1%} of its span ({res.span_points} grid points)"
        )
        for src in res.sources:
            print(f"  source {src.name} ({src.kind}: {', '.join(Path(f).name for f in src.files)})")
            if src.method == "reference":
                print("    clock: the reference (every table source is put on it)")
            elif src.offset_s is not None:
                how = f"estimated against {src.reference}, correlation {src.correlation:.3f}" if src.method == "estimated" else src.method
                covers = f"; covers {src.covers:.1%} of the reference's span" if src.covers is not None else ""
                print(f"    clock offset {src.offset_s:+.6f} s ({how}){covers}")
            if src.rows is not None:
                print(f"    rows: {src.rows} in the file, {src.rows_kept} kept")
            unit = "frames" if src.kind == "can" else "rows"
            dropped = ", ".join(f"{n} {why}{_WHY.get(why, '')}" for why, n in src.dropped.items())
            print(f"    {unit} dropped: {dropped or 'none'}")
            for ch, cov in src.coverage.items():
                flag = "" if cov >= 0.99 else "   <- low"
                print(f"    {ch:9s} coverage {cov:7.2%}{flag}")
        if res.yaw_jumps:
            jumped = True
            print(f"  yaw: {len(res.yaw_jumps)} jump(s) over {YAW_JUMP} rad in one step (a wrapped heading? transform: unwrap_rad | unwrap_deg):")
            for t, j in res.yaw_jumps[:10]:
                print(f"    t = {t:9.2f} s  jump {j:+.3f} rad")
            if len(res.yaw_jumps) > 10:
                print(f"    ... {len(res.yaw_jumps) - 10} more")
        else:
            print("  yaw: no jumps")
    if len(results) > 1:
        worst = {ch: min(r.coverage.get(ch, 0.0) for r in results) for ch in results[0].coverage}
        print(f"{len(results)} drives; lowest coverage per channel: " + ", ".join(f"{c} {v:.2%}" for c, v in worst.items()))
    if jumped:
        raise typer.Exit(1)
