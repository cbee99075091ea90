"""`ddk replay`: replay CAN logs onto a bus and evaluate a model on the live frame stream."""

from __future__ import annotations

import math
import threading
import time
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any

import typer

from pipeline.cli._common import ParamsOption, app, console, interrupted, load_models, params_file, stage
from pipeline.cli.progress import StageProgress

if TYPE_CHECKING:
    from rich.console import Group
    from rich.live import Live

    from pipeline.replay.stream import LatencyRecorder, StreamSnapshot


def _ms(v: float) -> str:
    return "n/a" if not math.isfinite(v) else f"{v:.2f}"


def _display(
    snap: StreamSnapshot, log: str, progress: tuple[int, int, int], latency: LatencyRecorder, controls: tuple[str, ...], speed: float
) -> Group:
    from rich.console import Group
    from rich.markup import escape
    from rich.table import Table

    from pipeline.channels import STATE, UNITS
    from pipeline.evaluate import horizon_key

    sent, total, received = progress
    head = Table.grid(padding=(0, 2))
    head.add_column(style="bold")
    head.add_column()
    pct = 100.0 * sent / total if total else 0.0
    head.add_row("log", f"{Path(log).name}   frames {received:,} received / {sent:,} sent / {total:,} ({pct:.0f}%)")
    head.add_row(
        "stream",
        f"t = {snap.t - snap.t_first:.2f} s since the first row   segment {snap.segment}   {snap.rows:,} grid rows   {snap.scored} windows scored",
    )
    steps = max(snap.last_steps, 1)
    if speed > 0:
        lat = latency.latency_ms()
        head.add_row(
            "latency / 20 ms step",
            f"last {_ms(snap.last_latency_s * 1e3)} ms   p50 {_ms(lat['p50'])}   p99 {_ms(lat['p99'])}   max {_ms(lat['max'])} ms"
            f"   ({lat['merged_chunks']} chunks held > 1 step)",
        )
    else:
        st = latency.step_time_ms()
        head.add_row(
            "processing / step",
            f"last chunk {_ms(snap.last_latency_s * 1e3)} ms for {steps} steps = {_ms(snap.last_latency_s * 1e3 / steps)} ms/step"
            f"   p50 {_ms(st['p50'])}   p99 {_ms(st['p99'])} ms/step   (as fast as possible: no latency)",
        )
    state = Table(title="current state", title_justify="left", show_header=True, header_style="bold")
    names = (*STATE, *controls)
    for n in names:
        state.add_column(escape(f"{n} [{UNITS.get(n, '')}]"), justify="right")
    state.add_row(*(f"{v:.3f}" if math.isfinite(v) else "-" for v in snap.state[: len(names)]))
    err = Table(title="latest prediction error (RMSE over the window's steps, vehicle frame)", title_justify="left", header_style="bold")
    err.add_column("model")
    err.add_column("window", justify="right", min_width=17)
    err.add_column("horizon", justify="right")
    for n in STATE:
        err.add_column(escape(f"{n} [{UNITS.get(n, '')}]"), justify="right")
    if not snap.latest:
        err.add_row("-", "-", "-", *("-" for _ in STATE))
    for name, (wid, t0, by_h) in snap.latest.items():
        for i, (h, v) in enumerate(by_h.items()):
            where = f"{wid} (t = {t0 - snap.t_first:.1f} s)" if i == 0 else ""
            err.add_row(name if i == 0 else "", where, horizon_key(h), *(f"{x:.4g}" for x in v))
    return Group(head, state, err)


@app.command()
@stage
def replay(
    logs: Annotated[list[Path], typer.Argument(help="CAN log file(s) or folder(s) of logs.")],
    dbc: Annotated[Path, typer.Option("--dbc", help="The car's DBC.")],
    profile: Annotated[Path, typer.Option("--profile", help="The vehicle profile (YAML).")],
    model: Annotated[list[Path], typer.Option("--model", help="A model directory; repeat for several. Name = folder name.")],
    out: Annotated[
        Path,
        typer.Option("--out", help="Output folder (summary.json, manifest.json), or a .json file name for the summary alone; written on Ctrl-C too."),
    ],
    episodes: Annotated[
        Path | None,
        typer.Option("--episodes", help="Episodes folder: score its stored windows of --split (logs not in the split are skipped)."),
    ] = None,
    split: Annotated[str, typer.Option("--split", help="Split whose stored windows are scored (with --episodes).")] = "test",
    interface: Annotated[str | None, typer.Option("--interface", help="python-can interface (default: params, virtual).")] = None,
    channel: Annotated[str | None, typer.Option("--channel", help="Bus channel, e.g. vcan0.")] = None,
    speed: Annotated[float | None, typer.Option("--speed", help="Multiple of real time; 0 = as fast as possible.")] = None,
    live: Annotated[bool, typer.Option("--live/--no-live", help="Show the live display.")] = True,
    params: ParamsOption = None,
) -> None:
    """Replay logs onto a CAN bus with their recorded timing and evaluate the model(s) on the stream.

    Example: ddk replay data/synth/logs --dbc data/synth/suv.dbc --profile data/synth/suv_profile.yaml
    --model models/ddk --episodes data/episodes --split test --speed 0 --out results/replay

    Example (a real virtual CAN device, real time): ddk replay drive.blf --dbc car.dbc --profile car.yaml
    --model models/ddk --interface socketcan --channel vcan0 --speed 1 --out replay.json
    """
    from rich.live import Live

    from pipeline.config import build_section
    from pipeline.replay import ReplayConfig, replay_logs

    path = params_file(params)
    settings = build_section(ReplayConfig, path, "replay", {"interface": interface, "channel": channel, "speed": speed})
    models = load_models(model, "replay")

    stop = threading.Event()
    live_view: Live | None = None
    last_draw = [0.0]
    done_before: list[int] = [0]  # frames received in the logs before the current one
    current: list[str] = [""]  # the log now replayed

    def on_live(log: str, sent: int, total: int, received: int, snap: StreamSnapshot, latency: LatencyRecorder, controls: tuple) -> None:
        now = time.perf_counter()
        if live_view is None or now - last_draw[0] < 0.1:
            return
        last_draw[0] = now
        live_view.update(_display(snap, log, (sent, total, received), latency, controls, settings.speed))

    def on_plain(bar: StageProgress, log: str, sent: int, total: int, received: int, snap: StreamSnapshot, *_: Any) -> None:
        if log != current[0]:
            done_before[0] = int(bar.completed)
            current[0] = log
        pct = 100.0 * sent / total if total else 0.0
        bar.update(done_before[0] + received, detail=f"{Path(log).name} {pct:.0f}% sent, {snap.scored} windows scored")

    def run(on_progress: Any) -> dict:
        return replay_logs(logs, dbc, profile, models, settings, episodes_dir=episodes, split=split, stop=stop, on_progress=on_progress)

    from pipeline.artifacts.replay import write_summary
    from pipeline.replay.bus import ctrl_c_sets

    summary: dict
    # From here on (the models are loaded: the replay has started) a Ctrl-C only sets `stop`: the replay ends
    # early and its summary of what was replayed until then is still written, whatever the moment.
    with ctrl_c_sets(stop):
        if live:
            try:
                live_view = Live(console=console, refresh_per_second=10, transient=False)
                live_view.start()
                summary = run(on_live)
            finally:
                if live_view is not None:  # None: Live() itself failed
                    live_view.stop()
        else:
            with StageProgress("replay", unit="frames received", console=console) as bar:
                summary = run(lambda *a: on_plain(bar, *a))
        written = write_summary(out, summary)
    _print_summary(summary)
    console.print(f"wrote {written}")
    if summary.get("interrupted") or stop.is_set():  # a Ctrl-C after the last frame: the summary is whole, the exit still 130
        interrupted(f"interrupted: {out} covers what was replayed until then")


def _f(v: object, spec: str = ".3f") -> str:
    return format(v, spec) if isinstance(v, (int, float)) and math.isfinite(v) else "n/a"


def _print_summary(summary: dict) -> None:
    tm = summary["timing"]
    st = tm["step_time_ms"]
    console.print(
        f"replayed {len(summary['logs'])} log(s): {summary['frames']['received']:,} frames in {_f(tm['wall_s'], '.1f')} s "
        f"({_f(tm['frames_per_s'], ',.0f')} frames/s, {_f(tm['realtime_factor'], '.1f')}x real time), {summary['windows']['scored']} windows"
    )
    console.print(
        f"processing per 20 ms step: p50 {_f(st['p50'])} ms, p99 {_f(st['p99'])} ms, max {_f(st['max'])} ms "
        f"({st['steps']} steps in {st['chunks']} chunks)"
    )
    lat = summary.get("latency_ms")
    if lat:
        console.print(
            f"latency per step (real time): p50 {_f(lat['p50'])} ms, p99 {_f(lat['p99'])} ms, max {_f(lat['max'])} ms; "
            f"{lat['merged_chunks']} chunk(s) held more than one step"
        )
    for name, m in (summary.get("metrics") or {}).items():
        if not m:
            continue
        longest = max(m, key=lambda k: float(k.rstrip("s")))
        cells = "  ".join(f"{ch}={_f(v['rmse'], '.4g')}" for ch, v in m[longest].items())
        console.print(f"{name} @ {longest}: {cells}")
