"""`ddk replay`: replay CAN logs onto a bus and evaluate a model on the live frame stream."""

from __future__ import annotations

import json
import threading
import time
from pathlib import Path
from typing import Annotated, Optional

import numpy as np
import typer
from rich.console import Group
from rich.live import Live
from rich.table import Table

from ddk.registry import ModelLoadError, load_model
from pipeline.channels import STATE, UNITS
from pipeline.cli._common import app, build_config, console, load_params, stage
from pipeline.errors import ConfigError, ModelFileError
from pipeline.evaluate import horizon_key
from pipeline.replay import ReplayConfig, ReplaySettings, replay_logs
from pipeline.stream import StreamSnapshot


def _display(snap: StreamSnapshot, log: str, progress: tuple[int, int, int], latency: dict, controls: tuple[str, ...]) -> Group:
    sent, total, received = progress
    head = Table.grid(padding=(0, 2))
    head.add_row("log", log, "frames", f"{received}/{sent} received of {total}")
    head.add_row("t", f"{snap.t:.2f} s", "segment", str(snap.segment))
    head.add_row(
        "latency/step",
        f"last {snap.last_latency_s * 1e3:.2f} ms",
        "p50 / p99 / max",
        f"{latency.get('p50', float('nan')):.2f} / {latency.get('p99', float('nan')):.2f} / {latency.get('max', float('nan')):.2f} ms",
    )
    state = Table(title="current state", show_header=True)
    names = (*STATE, *controls)
    for n in names:
        state.add_column(f"{n} [{UNITS.get(n, '')}]", justify="right")
    state.add_row(*(f"{v:.3f}" for v in snap.state[: len(names)]))
    err = Table(title=f"latest prediction error (window {snap.latest_window})", show_header=True)
    err.add_column("horizon")
    for n in STATE:
        err.add_column(f"{n} RMSE", justify="right")
    for h, v in (snap.latest_rmse or {}).items():
        err.add_row(horizon_key(h), *(f"{x:.4g}" for x in v))
    return Group(head, state, err)


@app.command()
@stage
def replay(
    logs: Annotated[list[Path], typer.Argument(help="CAN log file(s) or folder(s) of logs.")],
    dbc: Annotated[Path, typer.Option("--dbc", help="The car's DBC.")],
    profile: Annotated[Path, typer.Option("--profile", help="The vehicle profile (YAML).")],
    model: Annotated[list[Path], typer.Option("--model", help="A model directory; repeat for several. Name = folder name.")],
    out: Annotated[Path, typer.Option("--out", help="Summary JSON to write (also written on Ctrl-C).")],
    episodes: Annotated[
        Optional[Path],
        typer.Option("--episodes", help="Episodes folder: score its stored windows of --split (logs not in the split are skipped)."),
    ] = None,
    split: Annotated[str, typer.Option("--split", help="Split whose stored windows are scored (with --episodes).")] = "test",
    interface: Annotated[Optional[str], typer.Option("--interface", help="python-can interface (default: params, virtual).")] = None,
    channel: Annotated[Optional[str], typer.Option("--channel", help="Bus channel, e.g. vcan0.")] = None,
    speed: Annotated[Optional[float], typer.Option("--speed", help="Multiple of real time; 0 = as fast as possible.")] = None,
    live: Annotated[bool, typer.Option("--live/--no-live", help="Show the live display.")] = True,
    params: Annotated[Path, typer.Option("--params", help="params.yaml; its `replay:` section is used.")] = Path("params.yaml"),
) -> None:
    """Replay logs onto a CAN bus with their recorded timing and evaluate the model(s) on the stream.

    Example: ddk replay data/synth/logs --dbc data/synth/suv.dbc --profile data/synth/suv_profile.yaml
    --model models/ddk --episodes data/episodes --split test --speed 0 --out results/replay/summary.json

    Example (a real virtual CAN device, real time): ddk replay drive.blf --dbc car.dbc --profile car.yaml
    --model models/ddk --interface socketcan --channel vcan0 --speed 1 --out replay.json
    """
    mapping = dict(load_params(params, "replay"))
    if "horizons" in mapping and isinstance(mapping["horizons"], list):
        mapping["horizons"] = tuple(mapping["horizons"])
    for key, value in (("interface", interface), ("channel", channel), ("speed", speed)):
        if value is not None:
            mapping[key] = value
    settings = build_config(ReplaySettings, mapping, f"{params}: replay")
    models = {}
    for d in model:
        if d.name in models:
            raise ConfigError(f"replay: two model directories are named {d.name!r}")
        try:
            models[d.name] = load_model(d)
        except ModelLoadError as exc:
            raise ModelFileError(d, str(exc)) from None

    stop = threading.Event()
    state: dict = {"log": "", "progress": (0, 0, 0)}
    live_view: Live | None = None
    last_draw = [0.0]

    def on_progress(log: str, sent: int, total: int, received: int, snap: StreamSnapshot, latency: dict, controls: tuple) -> None:
        now = time.perf_counter()
        if live_view is None or now - last_draw[0] < 0.1:
            return
        last_draw[0] = now
        live_view.update(_display(snap, log, (sent, total, received), latency, controls))

    summary: dict
    try:
        if live:
            live_view = Live(console=console, refresh_per_second=10, transient=False)
            live_view.start()
        summary = replay_logs(
            logs, dbc, profile, models, settings,
            episodes_dir=episodes, split=split, stop=stop, on_progress=on_progress if live else None,
        )
    finally:
        if live_view is not None:
            live_view.stop()
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(summary, indent=2, default=_json_default) + "\n")
    lat = summary["latency_ms"]
    console.print(
        f"replayed {len(summary['logs'])} log(s): {summary['frames']['received']} frames, "
        f"{summary['windows']['scored']} windows; latency/step p50 {lat['p50']:.3f} ms, p99 {lat['p99']:.3f} ms, max {lat['max']:.3f} ms"
    )
    for name, m in (summary.get("metrics") or {}).items():
        longest = max(m, key=lambda k: float(k.rstrip("s")))
        cells = "  ".join(f"{ch}={v['rmse']:.4g}" if v["rmse"] is not None else f"{ch}=n/a" for ch, v in m[longest].items())
        console.print(f"{name} @ {longest}: {cells}")
    console.print(f"wrote {out}")
    if summary.get("interrupted"):
        raise typer.Exit(130)


def _json_default(o: object) -> object:
    if isinstance(o, (np.integer,)):
        return int(o)
    if isinstance(o, (np.floating,)):
        return float(o)
    if isinstance(o, np.ndarray):
        return o.tolist()
    raise TypeError(type(o).__name__)
