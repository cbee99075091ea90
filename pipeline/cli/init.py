"""`ddk init`: point params.yaml at a dataset and write the `pipeline:` section its data call for."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Annotated

import typer

from pipeline.cli._common import app, console, stage


@app.command("init")
@stage
def init(
    logs: Annotated[Path, typer.Option("--logs", help="A log file or a folder of logs (CAN or CSV).")],
    profile: Annotated[Path, typer.Option("--profile", help="The vehicle profile (`ddk profile init` drafts one).")],
    dbc: Annotated[Path | None, typer.Option("--dbc", help="The car's DBC (CAN logs only; CSV logs read none).")] = None,
    params: Annotated[Path, typer.Option("--params", help="params.yaml to update (comments and other sections are kept).")] = Path("params.yaml"),
    split: Annotated[str | None, typer.Option("--split", help="episodes.split.by: log | time | pinned.")] = None,
    train: Annotated[list[str] | None, typer.Option("--train", help="by pinned: a log name or pattern of the train split (repeatable).")] = None,
    val: Annotated[list[str] | None, typer.Option("--val", help="by pinned: ... of the val split (a log in several splits is cut by time).")] = None,
    test: Annotated[list[str] | None, typer.Option("--test", help="by pinned: ... of the test split.")] = None,
    block_s: Annotated[float | None, typer.Option("--block-s", help="episodes.split.block_s: time blocks [s] where logs are cut.")] = None,
    min_speed: Annotated[float | None, typer.Option("--min-speed", help="episodes.min_speed [m/s]: trim standstill.")] = None,
    synth_out: Annotated[Path, typer.Option("--synth-out", help="The synth stage's output folder: logs inside it are the synthetic SUV's.")] = Path(
        "data/synth"
    ),
) -> None:
    """Write ingest.logs/dbc/profile and the pipeline section (which stages run) for a dataset.

    Example: ddk init --logs logs/ --profile car_profile.yaml --split pinned --train lap_a --val lap_a --test lap_b
    """
    from pipeline.config_edit import set_keys, update_params
    from pipeline.errors import ConfigError
    from pipeline.plan import derive, explain, log_kind
    from pipeline.profile.load import load_profile
    from pipeline.readers import find_logs, log_stem

    synthetic = _inside(logs, synth_out)
    if synthetic:
        kind = "can"
    else:
        kind = log_kind(find_logs(logs))
    prof = load_profile(profile) if (not synthetic or profile.is_file()) else None
    if prof is not None:
        maps_columns = any(c.from_csv for c in prof.channels.values())
        if maps_columns != (kind == "csv"):
            raise ConfigError(
                f"{profile}: maps {'CSV columns' if maps_columns else 'DBC signals'}, but the logs at {logs} are {'CSV tables' if kind == 'csv' else 'CAN logs'}"
            )
    if kind == "can" and dbc is None:
        raise ConfigError(f"{logs}: CAN logs are decoded with the car's DBC: give --dbc")
    if kind == "csv" and dbc is not None:
        raise ConfigError(f"{dbc}: CSV logs are mapped by column and read no DBC; leave --dbc out (ingest.dbc: null)")
    if (train or val or test) and split not in (None, "pinned"):
        raise ConfigError(f"--train/--val/--test name the logs of each split: they need --split pinned, not {split!r}")
    if split == "pinned" and not (train and val and test):
        raise ConfigError("--split pinned needs --train, --val and --test (a log named in several splits is cut by time)")

    def edit(data: dict) -> None:
        set_keys(data, "ingest", {"logs": str(logs), "dbc": None if dbc is None else str(dbc), "profile": str(profile)})
        baselines = list(((data.get("models") or {}).get("baselines")) or [])
        set_keys(data, "pipeline", derive(kind, synthetic, baselines).as_params())
        ep = data.setdefault("episodes", {})
        if split is not None or block_s is not None:
            sp = ep.get("split") if isinstance(ep.get("split"), dict) else {}
            sp = dict(sp) if sp and "by" in sp else {"by": "log", "fractions": dict(sp) if sp else {"train": 0.7, "val": 0.15, "test": 0.15}}
            for s in ("train", "val", "test"):
                sp.pop(s, None)
            if split is not None:
                sp["by"] = split
            if block_s is not None:
                sp["block_s"] = block_s
            if split == "pinned":
                sp.update({"train": list(train or []), "val": list(val or []), "test": list(test or [])})
            ep["split"] = sp
        if min_speed is not None:
            ep["min_speed"] = min_speed

    _check_edit(params, edit, [log_stem(p) for p in find_logs(logs)], {"train": train, "val": val, "test": test})
    data = update_params(params, edit)
    console.print(f"wrote {params}: {'synthetic SUV' if synthetic else kind.upper()} logs at {logs}")
    for row in explain(data):
        console.print(f"  {'runs' if row['runs'] else 'skips':5s} {row['stage']:22s} {row['why']}")


def _check_edit(params: Path, edit: Callable[[dict], None], logs: list[str], pinned: dict[str, list[str] | None]) -> None:
    """The edited params checked before anything is written: the episodes section by the config the episodes
    stage builds (a bad --split, --block-s or --min-speed is its one-line error), and each pinned log name or
    pattern against the logs found (one that names no log would leave its split empty)."""
    import copy
    import fnmatch

    from pipeline.config import build_section, read_params
    from pipeline.episodes.stage import EpisodesConfig
    from pipeline.errors import ConfigError

    data = copy.deepcopy(read_params(params) if params.is_file() else {})
    edit(data)
    build_section(EpisodesConfig, params, "episodes", mapping=data.get("episodes") or {})
    for split, names in pinned.items():
        for name in names or []:
            if not any(log == name or fnmatch.fnmatchcase(log, name) for log in logs):
                raise ConfigError(f"--{split} {name}: names none of the logs found ({', '.join(sorted(logs)) or 'none'})")


def _inside(path: Path, folder: Path) -> bool:
    try:
        path.resolve().relative_to(folder.resolve())
    except ValueError:
        return False
    return True
