"""The synth stage's output: the synthetic SUV's CAN logs, DBC, profile, ground truth and recording.

Folder (docs/contracts.md, "Synthetic recordings"): `logs/` (clean: `<episode>.<format>`;
production: `<episode>/<episode>.<format>` and `<episode>_ins.csv`), the DBC and
profile of the recording, `truth/<episode>.parquet` (oracle only), `recording.json`
(`SynthRecording`: the config, the car and per episode what was written, the
tests' oracle), `manifest.json` (the layer's seal, as for every stage).

The logs are the CAN logs' own formats (pipeline/synth/logs.py); ingest reads them
as it reads any car's logs, by path.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pyarrow as pa
import pyarrow.parquet as pq

from pipeline.artifacts.folder import FolderWriter, StageFolder
from pipeline.artifacts.results import Record, validate
from pipeline.channels import STATE
from pipeline.errors import InputError

STAGE = "synth"
RECORDING = "recording.json"
LOGS, TRUTH = "logs", "truth"
TRUTH_COLUMNS = ("t", *STATE, "steer", "pedal")


class SynthEpisode(Record):
    """One drive as written; the production fields are absent from a clean recording."""

    name: str
    log: str
    truth: str
    t_start: float
    duration_s: float
    km: float
    v_max: float
    frames: dict[str, int]
    frames_total: int
    drive: str | None = None
    ins: str | None = None
    clock: str | None = None
    streams: list[dict[str, Any]] | None = None
    faults: list[dict[str, Any]] | None = None
    rejects: dict[str, dict[str, int]] | None = None
    ins_export: dict[str, Any] | None = None
    ins_clock_offset_s: float | None = None
    sensor_errors: dict[str, Any] | None = None  # production: the drive's drawn sensor errors (pipeline/synth/sensor_errors.py)


class SynthRecording(Record):
    config: dict[str, Any]
    vehicle: dict[str, Any]
    dbc: str
    profile: str
    format: str
    seed: int
    episodes: list[SynthEpisode]
    total_km: float
    total_duration_s: float
    frames: dict[str, int]


def writer(out_dir: str | Path) -> FolderWriter:
    """The synth output folder's writer: logs and truth are written into its `path` (by worker processes too)."""
    return FolderWriter(out_dir, STAGE)


def write_truth(table: pa.Table, path: Path) -> None:
    """One episode's ground truth (called inside the writer's temporary folder): the columns `TRUTH_COLUMNS`,
    float64. Written without page checksums, as it always was (its bytes are part of the recording)."""
    names = tuple(table.column_names)
    if names != TRUTH_COLUMNS:
        raise InputError(path, f"truth columns {', '.join(TRUTH_COLUMNS)} expected, got {', '.join(names)}")
    bad = [f.name for f in table.schema if f.type != pa.float64()]
    if bad:
        raise InputError(path, f"truth columns must be float64: {', '.join(bad)}")
    pq.write_table(table, path)


def write_recording(w: FolderWriter, recording: dict[str, Any]) -> Path:
    """recording.json, written after the logs: refused unless it has `SynthRecording`'s shape and every file it
    names (DBC, profile, logs, INS exports, truth) was written."""
    where = w.path / RECORDING
    rec = validate(SynthRecording, recording, where)
    named = [rec.dbc, rec.profile] + [p for e in rec.episodes for p in (e.log, e.truth, e.ins) if p is not None]
    missing = [p for p in named if not (w.path / p).is_file()]
    if missing:
        raise InputError(where, f"names files that were not written: {', '.join(missing)}")
    return w.write_text(RECORDING, json.dumps(recording, indent=2, sort_keys=False) + "\n")


@dataclass(frozen=True)
class SynthFolder:
    """A sealed synth folder: its recording, and its files checked through the manifest."""

    path: Path
    recording: SynthRecording
    folder: StageFolder

    def file(self, name: str) -> Path:
        """The checked path of a listed file (a log, the DBC, the profile, an INS export)."""
        return self.folder.verified_path(name)

    def truth(self, episode: SynthEpisode) -> pa.Table:
        return self.folder.read_parquet(episode.truth)


def read_synth(path: str | Path) -> SynthFolder:
    folder = StageFolder(path, STAGE)
    recording = validate(SynthRecording, folder.read_json(RECORDING), folder.path / RECORDING)
    return SynthFolder(folder.path, recording, folder)
