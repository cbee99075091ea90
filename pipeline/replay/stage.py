"""The replay stage: replay CAN logs onto a bus (`pipeline.replay.bus`) and evaluate models on the stream.

With an episodes folder only the logs of one split are replayed and its stored
windows scored, so the streaming metrics compare with the evaluate stage's.
"""

from __future__ import annotations

import threading
from collections import defaultdict
from collections.abc import Callable, Iterable, Mapping, Sequence
from pathlib import Path

import numpy as np

from ddk.predictor import Predictor, subsystem_of
from pipeline import readers
from pipeline.artifacts.episodes import EpisodesFolder
from pipeline.channels import DT
from pipeline.decode.plan import compile_plan, load_dbc
from pipeline.errors import ConfigError, InputError
from pipeline.evaluate import SUBSYSTEM_SUFFIX, aggregate
from pipeline.ingest.drive import Drive
from pipeline.ingest.sources import drive_tables
from pipeline.ingest.stage import find_inputs
from pipeline.profile.dbc import check_against_dbc
from pipeline.profile.load import load_profile
from pipeline.readers import kind_of, log_stem
from pipeline.replay.bus import ReplayProgress, ctrl_c_sets, run_replay
from pipeline.replay.config import ReplayConfig
from pipeline.replay.stream import LatencyRecorder, StreamEvaluator, WindowCounts, WindowScorer, windows_from_episodes


def can_logs(paths: Iterable[str | Path]) -> list[Path]:
    """The CAN logs to replay: files as given, folders searched as ingest searches them (`pipeline.readers.find_logs`,
    subfolders included), keeping the CAN logs (a drive folder's table sources stay off the bus)."""
    out: list[Path] = []
    given = [Path(p) for p in paths]
    for p in given:
        if p.is_file():
            if kind_of(p) != "can":
                raise InputError(p, "not a CAN log (replay puts CAN frames on a bus)")
            out.append(p)
        elif p.is_dir():
            out += [f for f in readers.find_logs(p) if kind_of(f) == "can"]
        else:
            raise InputError(p, "log file or folder not found")
    if not out:
        raise InputError(", ".join(map(str, given)), "no CAN logs found")
    return out


def _clean(o: object) -> object:
    """JSON-safe: NaN/inf -> None (DVC metrics and strict JSON readers reject NaN)."""
    if isinstance(o, dict):
        return {k: _clean(v) for k, v in o.items()}
    if isinstance(o, (list, tuple)):
        return [_clean(v) for v in o]
    if isinstance(o, (float, np.floating)):
        return float(o) if np.isfinite(o) else None
    if isinstance(o, np.integer):
        return int(o)
    return o


TIMING_DEFINITIONS = {
    "chunk": "frames processed in one go: every 20 ms step (of bus time) the receiver had complete when it took the frames "
    "queued on the bus; 1 step when it keeps up (real time), many when frames were queued (as fast as possible)",
    "step_time_ms": "per-step processing time = chunk wall time / steps in the chunk (screen + decode + resample + scoring), percentiles over steps",
    "latency_ms": "per-step latency = wall time from the receiver taking a step's closing frame off the bus to that step's rows "
    "being scored (the chunk time, for each step of the chunk); time a frame queued before that is not in it, so it is "
    "reported only with real-time pacing (speed > 0), null as fast as possible; merged_chunks > 0 means the receiver fell behind",
    "frames_per_s": "frames received / replay wall time (reading the log, sending, receiving and the evaluation)",
    "realtime_factor": "grid points (20 ms each) evaluated per second of wall time x 0.02 s",
}


def timing_summary(latency: LatencyRecorder, speed: float, wall_s: float, frames: int, rows: int, grid_points: int) -> dict:
    """The summary's `timing` section (definitions in TIMING_DEFINITIONS)."""
    per_s = (lambda n: n / wall_s) if wall_s > 0 else (lambda n: float("nan"))
    return {
        "mode": "real_time" if speed > 0 else "as_fast_as_possible",
        "speed": float(speed),
        "wall_s": wall_s,
        "frames_per_s": per_s(frames),
        "grid_rows_per_s": per_s(rows),
        "realtime_factor": per_s(grid_points * DT),
        "step_time_ms": latency.step_time_ms(),
        "definitions": TIMING_DEFINITIONS,
    }


def replay_logs(
    logs: Sequence[str | Path],
    dbc: str | Path,
    profile_path: str | Path,
    models: Mapping[str, Predictor],
    settings: ReplayConfig,
    *,
    episodes_dir: str | Path | None = None,
    split: str = "test",
    stop: threading.Event | None = None,
    on_progress: Callable[..., None] | None = None,
) -> dict:
    """Replay each log onto the bus and evaluate every model on the stream; returns the summary.

    With `episodes_dir`, only logs of `split` are replayed and their stored windows
    (windows.parquet) are scored, so the metrics compare with the evaluate stage's;
    without it, windows start every `window_stride` rows of each run.
    """

    if not models:
        raise ConfigError("replay: no models given")
    profile = load_profile(profile_path)
    db = load_dbc(dbc)
    check_against_dbc(profile, db)
    plan = compile_plan(db, profile.can_signals(), profile)
    names: dict[Path, str] = {}  # CAN log -> its drive (= the ingested table's stem)
    tables_of: dict[Path, Drive] = {}  # CAN log -> its drive, for a profile with table sources (streamed beside the frames)
    if len(profile.sources) > 1:
        for d in find_inputs(list(logs), profile):
            can_files = [f for s, fs in d.files.items() if profile.sources[s].kind == "can" for f in fs]
            if len(can_files) != 1:
                raise InputError(d.folder or d.name, f"replay streams one CAN log per drive; drive {d.name} has {len(can_files)}")
            names[can_files[0]], tables_of[can_files[0]] = d.name, d
        files = list(names)
    else:
        files = can_logs(logs)
        names = {f: log_stem(f) for f in files}
    skipped: list[str] = []
    if episodes_dir is not None:
        in_split = set(EpisodesFolder(episodes_dir).split(split)["log"].astype(str))
        skipped = [str(f) for f in files if names[f] not in in_split]
        files = [f for f in files if names[f] in in_split]
        if not files:
            raise InputError(episodes_dir, f"none of the given logs is in the {split} split")
    # as the evaluate stage: each model, then its interpretable subsystem where it has one,
    # and windows skipped by the longest history of all models (so all score the same windows)
    scored_models = []
    for name, p in models.items():
        scored_models.append((name, p, False))
        if settings.subsystem and subsystem_of(p) is not None:  # as evaluate: lran has none
            scored_models.append((name + SUBSYSTEM_SUFFIX, p, True))
    if len({n for n, _, _ in scored_models}) != len(scored_models):
        raise ConfigError(f"replay: model names collide ({', '.join(n for n, _, _ in scored_models)}); rename a model directory")
    min_start = max(int(p.history) for p in models.values()) - 1
    n_controls = len(profile.output_channels) - 6
    per_log: list[dict] = []
    errors: dict[str, list[tuple[int, np.ndarray]]] = {name: [] for name, _, _ in scored_models}
    latency = LatencyRecorder()
    wall, grid_rows, grid_points = 0.0, 0, 0
    interrupted = False
    totals = {"read": 0, "sent": 0, "received": 0, "decoded": 0}
    rejected: dict[str, int] = defaultdict(int)
    dropped: dict[str, int] = defaultdict(int)
    # every count present from the start (0 where nothing was replayed: a Ctrl-C before the first log)
    wcounts: dict[str, dict[str, int]] = {name: defaultdict(int, WindowCounts().to_dict()) for name, _, _ in scored_models}
    offset = 0
    stop = stop if stop is not None else threading.Event()
    with ctrl_c_sets(stop):  # one handler for all logs: a Ctrl-C between two logs also stops cleanly
        for f in files:
            if stop.is_set():
                interrupted = True
                break
            windows = windows_from_episodes(episodes_dir, split, names[f]) if episodes_dir is not None else None
            scorers = {
                name: WindowScorer(
                    p, settings.horizons, n_controls, windows, settings.window_stride, settings.first_row, subsystem=sub, min_start_row=min_start
                )
                for name, p, sub in scored_models
            }
            tables = drive_tables(tables_of[f], dbc, profile_path, settings.backjump_s)[0] if f in tables_of else None
            ev = StreamEvaluator(profile, plan, scorers, settings.chunk_frames, settings.backjump_s, tables=tables)

            def progress(p: ReplayProgress, _f: Path = f, _ev: StreamEvaluator = ev) -> None:
                if on_progress is not None:
                    on_progress(str(_f), p.sent, p.total, p.received, _ev.snapshot, _ev.latency, profile.output_channels[6:])

            run = run_replay(f, ev, settings, stop=stop, on_progress=progress, time_zone=profile.time_zone_name)
            s = ev.summary()
            per_log.append({**run.to_dict(), **s})
            latency.extend(ev.latency)
            wall += run.wall_s
            grid_rows += ev.rows
            grid_points += s["grid"]["grid_points"]
            totals["read"] += run.frames_read
            totals["sent"] += run.frames_sent
            totals["received"] += run.frames_received
            totals["decoded"] += s["frames"]["decoded"]
            for r, n in s["frames"]["rejected"].items():
                rejected[r] += n
            for r, n in run.dropped.items():
                dropped[r] += n
            for name, sc in scorers.items():
                for k, v in sc.counts.to_dict().items():
                    wcounts[name][k] += v
                # window ids: the stored ones, or numbered on across logs
                errors[name] += [(w.window if windows is not None else offset + w.window, w.errors) for w in sc.scored]
            offset += max((sc.next_id for sc in scorers.values()), default=0)
            if run.interrupted:
                interrupted = True
                break
    metrics = {}
    for name, errs in errors.items():
        if errs:
            errs.sort(key=lambda x: x[0])
            metrics[name] = aggregate(np.stack([e for _, e in errs]), settings.horizons)
    first = next(iter(wcounts))
    summary = {
        "metrics": metrics,
        "timing": timing_summary(latency, settings.speed, wall, totals["received"], grid_rows, grid_points),
        "latency_ms": latency.latency_ms() if settings.speed > 0 else None,
        "frames": {**totals, "rejected": dict(rejected), "dropped": dict(dropped)},
        "windows": {**dict(wcounts[first]), "by_model": {k: dict(v) for k, v in wcounts.items()}},
        "interrupted": interrupted,
        "settings": {
            "interface": settings.interface,
            "channel": settings.channel,
            "speed": settings.speed,
            "clock": settings.clock,
            "split": split if episodes_dir is not None else None,
            "horizons": list(settings.horizons),
        },
        "logs": per_log,
        "logs_not_in_split": skipped,
    }
    return _clean(summary)  # type: ignore[return-value]
