"""The track stage's output: closed-loop runs, the paper's Table IX rows (aggregated once, here), plots.

Folder (docs/contracts.md): `metrics.json` (`Tracking`: references, runs
controller -> "Np|Nc" (or "-") -> reference -> `RunMetrics`, `table_ix` rows, the
read-out fits), `report.md`, `plots/<reference>_{path,errors,controls}.png`, `manifest.json`. A stage that could not
drive its plant (an identified plant the data do not identify) writes the same folder with
`skipped` saying why, no runs and an empty `plots/`, so the pipeline goes on to the report.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from pipeline.artifacts.folder import FolderWriter, StageFolder
from pipeline.artifacts.results import Record, validate

STAGE = "track"
METRICS, REPORT, PLOTS = "metrics.json", "report.md", "plots"
COLUMNS = ("p2p", "lateral", "yaw", "vx", "vy", "yaw_rate")
# pipeline.track.smoothness.METRICS: per control (steer, pedal) the rate RMS [unit/s] and the share of power above 2 Hz
SMOOTHNESS = ("steer_rate_rms", "steer_hf", "pedal_rate_rms", "pedal_hf")


class TimeStats(Record):
    median: float
    p99: float
    max: float


class RunMetrics(Record):
    mean: dict[str, float]
    max: dict[str, float]
    step_ms: TimeStats | None = None  # the whole controller call
    solve_ms: TimeStats | None = None  # QP update + solve only (MPCs)
    smoothness: dict[str, float] = {}  # SMOOTHNESS of the run's controls ({} in metrics written before it)
    steps: int
    completed: bool
    fallbacks: dict[str, int] = {}


class TableRow(Record):
    """One Table IX row: a controller at one Np|Nc over all references."""

    controller: str
    horizon: str
    references: int
    completed: int
    mean: dict[str, float]  # mean of the runs' means
    max: dict[str, float]  # max of the runs' maxes
    fallbacks: int
    # SMOOTHNESS: "mean" and "max" over the runs ({} when a run lacks them)
    smoothness: dict[str, dict[str, float]] = {}
    step_ms: TimeStats | None = None  # median of the runs' medians, max of their p99 and max
    solve_ms: TimeStats | None = None


class NoiseFloor(Record):
    references: dict[str, dict[str, float]]
    mean: dict[str, float]


class ReferenceEnvelope(Record):
    """One reference against the training envelope (pipeline.track.envelope)."""

    share_outside: float  # share of its rows with any quantity outside the box
    outside: bool  # share_outside > max_outside_share
    share_by_quantity: dict[str, float]
    range: dict[str, list[float]]  # [min, max] per quantity


class TrackEnvelope(Record):
    box: dict[str, list[float]]  # [lo, hi] per quantity: the training split's [0.1th, 99.9th] percentiles
    max_outside_share: float
    references: dict[str, ReferenceEnvelope]  # those with logged controls


class Tracking(Record):
    plant: dict[str, Any] | None = None  # what was driven: {kind: suv | identified, name, ...}; None: the synthetic SUV
    references: list[str]
    runs: dict[str, dict[str, dict[str, RunMetrics]]]
    table_ix: list[TableRow]
    readout: list[dict[str, Any]] = []
    # the references' own noise as a floor under each column (pipeline.track.noise): "references" per reference,
    # "mean" their mean (what Table IX's mean rows compare with); None in metrics written before it
    noise_floor: NoiseFloor | None = None
    # the window [s] of the smoothing the logged references were tracked and scored through (track.reference_smoothing_s,
    # pipeline.track.noise.smooth); 0: as logged, and in metrics written before it
    reference_smoothing_s: float = 0.0
    # each reference against the training data's envelope (pipeline.track.envelope); None without training data
    # and in metrics written before it
    envelope: TrackEnvelope | None = None
    skipped: str | None = None  # why no closed loop ran (no identified plant: the data do not identify the car); runs are then empty
    # the kinematic poses' fitted velocity scales (s_x, s_y) of DDK-MPC (its model's, train.pose_scale) and LTV-MPC
    # (ddk.ltv_mpc.fit_pose_scale; None where it could not be fitted, absent where LTV-MPC did not run); absent where the
    # model has none
    pose_scale: dict[str, list[float] | None] | None = None


def run_dict(m: Mapping[str, Any]) -> dict[str, Any]:
    """A run's metrics as stored: empty time stats (no QP) as null."""
    return {**m, "step_ms": m.get("step_ms") or None, "solve_ms": m.get("solve_ms") or None}


def table_ix(runs: Mapping[str, Mapping[str, Mapping[str, Mapping[str, Any]]]]) -> list[dict[str, Any]]:
    """Per controller and Np|Nc over all references (paper Table IX): mean of the runs' means, max of their
    maxes; times: median of the runs' medians, max of their p99 and max; fallbacks summed."""
    out = []
    for name, by_h in runs.items():
        for h, by_ref in by_h.items():
            rs = list(by_ref.values())
            row: dict[str, Any] = {
                "controller": name,
                "horizon": h,
                "references": len(rs),
                "completed": sum(bool(r["completed"]) for r in rs),
                "mean": {c: float(np.mean([r["mean"][c] for r in rs])) for c in COLUMNS},
                "max": {c: float(np.max([r["max"][c] for r in rs])) for c in COLUMNS},
                "fallbacks": int(sum(sum(r["fallbacks"].values()) for r in rs)),
                "smoothness": {},
            }
            if all(set(SMOOTHNESS) <= set(r.get("smoothness") or {}) for r in rs):
                row["smoothness"] = {
                    "mean": {c: float(np.mean([r["smoothness"][c] for r in rs])) for c in SMOOTHNESS},
                    "max": {c: float(np.max([r["smoothness"][c] for r in rs])) for c in SMOOTHNESS},
                }
            for key in ("step_ms", "solve_ms"):
                if all(r.get(key) for r in rs):
                    row[key] = {
                        "median": float(np.median([r[key]["median"] for r in rs])),
                        "p99": float(np.max([r[key]["p99"] for r in rs])),
                        "max": float(np.max([r[key]["max"] for r in rs])),
                    }
                else:
                    row[key] = None
            out.append(row)
    return out


def tracking_dict(
    references: list[str],
    runs: Mapping[str, Any],
    readout: list[dict[str, Any]],
    plant: Mapping[str, Any] | None = None,
    noise: Mapping[str, Mapping[str, float]] | None = None,
    smoothing_s: float = 0.0,
    envelope: Mapping[str, Any] | None = None,
) -> dict[str, Any]:
    """metrics.json's content: the runs, and Table IX computed from them (once, here); `noise`: each reference's
    noise floor per column (pipeline.track.noise), stored with their mean; `smoothing_s`: the window the logged
    references were smoothed over (0: none; stored only where > 0); `envelope`: the references against the training
    envelope (pipeline.track.envelope.reference_envelope), stored where given."""
    stored = {n: {h: {r: run_dict(m) for r, m in by_r.items()} for h, by_r in by_h.items()} for n, by_h in runs.items()}
    out: dict[str, Any] = {"references": list(references), "runs": stored, "table_ix": table_ix(stored), "readout": list(readout)}
    if plant is not None:
        out["plant"] = dict(plant)
    if smoothing_s > 0:
        out["reference_smoothing_s"] = float(smoothing_s)
    if envelope is not None:
        out["envelope"] = dict(envelope)
    if noise:
        per = {r: {c: float(noise[r][c]) for c in COLUMNS} for r in references}
        out["noise_floor"] = {"references": per, "mean": {c: float(np.mean([per[r][c] for r in references])) for c in COLUMNS}}
    return out


def writer(out_dir: str | Path) -> FolderWriter:
    return FolderWriter(out_dir, STAGE)


@dataclass(frozen=True)
class TrackingFolder:
    path: Path
    tracking: Tracking
    plots: list[str] = field(default_factory=list)  # PNG names under plots/
    folder: StageFolder | None = None

    def plot(self, name: str) -> Path:
        assert self.folder is not None
        return self.folder.verified_path(f"{PLOTS}/{name}")


def read_tracking(path: str | Path) -> TrackingFolder:
    folder = StageFolder(path, STAGE)
    tracking = validate(Tracking, folder.read_json(METRICS), folder.path / METRICS)
    return TrackingFolder(folder.path, tracking, [Path(n).name for n in folder.names(".png", under=PLOTS)], folder)
