"""The replay stage's output: the streaming evaluation's summary.

Folder (docs/contracts.md): `summary.json` (`ReplaySummary`), `manifest.json`.
`ddk replay --out x.json` (a file name) writes only the summary, atomically, as
an export outside the pipeline.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from pipeline.artifacts.folder import AtomicFile, FolderWriter, StageFolder
from pipeline.artifacts.results import Metrics, Record, parse_metrics, validate
from pipeline.errors import InputError

STAGE = "replay"
SUMMARY = "summary.json"


class Percentiles(Record):
    p50: float | None = None
    p99: float | None = None
    max: float | None = None
    mean: float | None = None
    merged_chunks: int | None = None


class Timing(Record):
    mode: str
    speed: float
    wall_s: float | None = None
    frames_per_s: float | None = None
    realtime_factor: float | None = None
    step_time_ms: Percentiles


class Frames(Record):
    read: int = 0
    sent: int = 0
    received: int = 0
    decoded: int = 0
    rejected: dict[str, int] = {}
    dropped: dict[str, int] = {}


class Windows(Record):
    scored: int = 0
    insufficient_history: int = 0
    not_contiguous: int = 0
    incomplete: int = 0


class Settings(Record):
    interface: str
    channel: str | None = None
    speed: float
    clock: str
    split: str | None = None
    horizons: list[int]


class ReplaySummary(Record):
    metrics: dict[str, Any]  # `Metrics` layout, parsed into `ReplayResult.metrics`
    timing: Timing
    latency_ms: Percentiles | None = None
    frames: Frames
    windows: Windows
    interrupted: bool = False
    settings: Settings
    logs: list[dict[str, Any]] = []
    logs_not_in_split: list[str] = []


@dataclass(frozen=True)
class ReplayResult:
    path: Path
    summary: ReplaySummary
    metrics: Metrics


def write_summary(out: str | Path, summary: dict[str, Any]) -> Path:
    """`out` a folder: summary.json sealed in it; `out` ending in .json: that one file, atomically. Returns the summary's
    path. The summary (numpy scalars and arrays as JSON numbers and lists) is refused unless it reads back as a
    `ReplaySummary`, so what is written is what `read_replay` takes."""
    out = Path(out)
    export = out.suffix.lower() == ".json"
    where = out if export else out / SUMMARY
    try:
        text = json.dumps(summary, indent=2, default=_json_default) + "\n"
    except (TypeError, ValueError) as exc:
        raise InputError(where, f"summary not serialisable as JSON ({exc})") from None
    validate(ReplaySummary, json.loads(text), where)
    if export:
        with AtomicFile(out) as tmp:
            tmp.write_text(text)
        return out
    with FolderWriter(out, STAGE) as w:
        w.write_text(SUMMARY, text)
    return where


def _json_default(o: object) -> object:
    if isinstance(o, np.integer):
        return int(o)
    if isinstance(o, np.floating):
        return float(o)
    if isinstance(o, np.ndarray):
        return o.tolist()
    raise TypeError(type(o).__name__)


def read_replay(path: str | Path) -> ReplayResult:
    folder = StageFolder(path, STAGE)
    where = folder.path / SUMMARY
    raw = folder.read_json(SUMMARY)
    summary = validate(ReplaySummary, raw, where)
    return ReplayResult(folder.path, summary, parse_metrics(summary.metrics, where))
