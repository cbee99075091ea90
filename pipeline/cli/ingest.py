"""`ddk ingest`: CAN/CSV logs + DBC + vehicle profile -> Parquet on the 20 ms grid + report.json."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Annotated

import typer

from pipeline.cli._common import ParamsOption, app, console, params_file, stage
from pipeline.cli.progress import StageProgress

if TYPE_CHECKING:
    from rich.table import Table

    from pipeline.ingest.stage import LogReport


MESSAGE_ROWS = 30  # rows of the per-message reject table on the terminal (report.json has every message)


@app.command()
@stage
def ingest(
    logs: Annotated[
        list[Path] | None,
        typer.Option(
            help="A log file or a folder of logs (of drive folders, for a profile of several sources); give --logs several times for several "
            "(default: params ingest.logs)."
        ),
    ] = None,
    dbc: Annotated[Path | None, typer.Option(help="The car's DBC (default: params ingest.dbc).")] = None,
    profile: Annotated[Path | None, typer.Option(help="The vehicle profile YAML (default: params ingest.profile).")] = None,
    out: Annotated[Path | None, typer.Option(help="Output folder for <log>.parquet and report.json (default: params ingest.out).")] = None,
    workers: Annotated[int | None, typer.Option(help="Processes for the map over logs (default: params ingest.workers).")] = None,
    params: ParamsOption = None,
) -> None:
    """Decode and resample logs onto the 20 ms grid.

    Example: ddk ingest --logs data/synth/logs --dbc data/synth/suv.dbc --profile data/synth/suv_profile.yaml --out data/ingested --workers 2
    """
    from pipeline.config import build_section
    from pipeline.ingest.stage import IngestConfig, find_inputs, run_ingest

    path = params_file(params)
    overrides = {"logs": [str(p) for p in logs] if logs else None, "dbc": dbc, "profile": profile, "out": out, "workers": workers}
    cfg: IngestConfig = build_section(IngestConfig, path, "ingest", {k: (str(v) if isinstance(v, Path) else v) for k, v in overrides.items()})
    from pipeline.plan import check_stage, dvc_stage

    if dvc_stage() is not None:  # under `dvc repro`: the pipeline: section (which stages run) against these logs
        from pipeline.ingest.stage import find_all_logs

        check_stage(path, find_all_logs(cfg.log_paths))
    # log files, or drive folders for a profile of several sources (on_bad_log skip: a broken folder is one failed drive)
    drives = find_inputs(cfg.log_paths, cfg.profile, cfg.on_bad_log == "skip")
    frames = [0]
    with StageProgress("ingest", total=len(drives), unit="drives", console=console) as bar:

        def step(rep: LogReport) -> None:
            frames[0] += int(rep.frames_read or 0)
            bar.update(advance=1, detail=f"{frames[0]:,} frames read, last {rep.drive or Path(rep.log).name}")

        report = run_ingest(drives, cfg.dbc, cfg.profile, cfg.out, cfg, progress=step)
    print_table(report, cfg.out)


def print_table(report: dict, out: str | Path) -> None:
    """The per-log table (frames, rejects by reason, segments, rows, coverage) on stdout."""
    from rich.console import Console
    from rich.table import Table

    table: Table = Table(title=f"ingest -> {out}")
    for col in ("log", "frames", "decoded", "rejected", "segments", "rows", "min coverage"):
        table.add_column(col, justify="left" if col == "log" else "right")
    for r in report["logs"]:
        if r["error"]:
            table.add_row(Path(r["log"]).name, "-", "-", "-", "-", "-", f"error: {r['error']}")
            continue
        table.add_row(
            Path(r["log"]).name,
            str(r["frames_read"]),
            str(r["frames_decoded"]),
            ", ".join(f"{k} {v}" for k, v in r["rejected"].items() if v) or "0",
            str(r["segments"]),
            str(r["rows"]),
            f"{min(r['coverage'].values(), default=0.0):.3f}",
        )
    tot = report["total"]
    table.add_row(
        "total",
        str(tot["frames_read"]),
        str(tot["frames_decoded"]),
        ", ".join(f"{k} {v}" for k, v in tot["rejected"].items() if v) or "0",
        str(tot["segments"]),
        str(tot["rows"]),
        f"{min(tot['coverage'].values(), default=0.0):.3f}",
        style="bold",
    )
    Console().print(table)
    by_msg = tot.get("rejected_by_message", {})
    if by_msg:
        reasons = sorted({r for per in by_msg.values() for r in per})
        detail = Table(title="rejected frames (and long_payload: decoded from the prefix) per message x reason")
        detail.add_column("message")
        for r in reasons:
            detail.add_column(r, justify="right")
        ranked = sorted(by_msg.items(), key=lambda kv: -sum(kv[1].values()))
        for m, per in ranked[:MESSAGE_ROWS]:
            detail.add_row(m, *(str(per.get(r, "")) for r in reasons))
        Console().print(detail)
        rest = ranked[MESSAGE_ROWS:]
        if rest:  # a cut table says so, and where the whole of it is
            frames = sum(sum(per.values()) for _, per in rest)
            Console().print(
                f"(the {MESSAGE_ROWS} of {len(ranked)} messages with the most rejects; {len(rest)} more, {frames:,} frames, "
                f"in {Path(out) / 'report.json'} under total.rejected_by_message)",
                soft_wrap=True,
                highlight=False,
            )


__all__ = ["ingest"]
