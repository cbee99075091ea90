"""The evaluate stage's output: metrics, summary, eigenvalues, per-step curves, per-window RMSE, plots.

Folder (docs/contracts.md): `metrics.json` (`Metrics`), `summary.json`
(`EvaluationSummary`), `eigenvalues.json` (name -> {real, imag}), `ratios.json` (`Ratios`: the
paired bootstrap intervals of every ratio of two models' RMSE; absent with `evaluate.bootstrap.resamples: 0`),
`envelope.json` (`Envelope`: the splits' ranges and the RMSE inside and outside the training envelope),
`horizon_rmse.csv`, `windows.csv`, `curves/<model>.csv` (RMSE over windows at
each step k = 0 .. H_max, step 0 = the reconstruction), `plots/*.png`,
`manifest.json`.
"""

from __future__ import annotations

import csv
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from pipeline.artifacts.folder import FolderWriter, StageFolder, rerun
from pipeline.artifacts.results import Envelope, Metrics, Ratios, Record, parse_metrics, parse_ratios, validate
from pipeline.channels import DT, STATE
from pipeline.errors import InputError

STAGE = "evaluate"
METRICS, SUMMARY, EIGENVALUES, RATIOS = "metrics.json", "summary.json", "eigenvalues.json", "ratios.json"
ENVELOPE = "envelope.json"
CURVES, PLOTS = "curves", "plots"
HORIZON_RMSE, WINDOWS = "horizon_rmse.csv", "windows.csv"
CURVE_HEADER = ["step", "t", *STATE]
HORIZON_RMSE_HEADER = ["model", "horizon_s", "steps", "channel", "rmse"]
WINDOWS_HEADER = ["model", "window", "episode", "start", "horizon_s", *STATE]


class WindowCounts(Record):
    scored: int
    skipped: dict[str, int] = {}


class ModelInfo(Record):
    kind: str
    history: int = 1
    subsystem: bool = False
    non_finite_windows: int = 0
    seed_models: int = 1  # models of different seeds behind the rmse_seed_* spread (1: no spread)


class EvaluationSummary(Record):
    split: str
    horizons: dict[str, int]  # horizon key -> steps
    dt: float
    windows: WindowCounts
    models: dict[str, ModelInfo]


def writer(out_dir: str | Path) -> FolderWriter:
    return FolderWriter(out_dir, STAGE)


# ---------------------------------------------------------------- writing the CSV files (each checked before it is written)


def write_curve(w: FolderWriter, model: str, curve: np.ndarray) -> Path:
    """curves/<model>.csv: (H_max + 1, 6) RMSE over windows at steps 0 .. H_max, as `read_curve` reads it."""
    name = f"{CURVES}/{model}.csv"
    curve = np.asarray(curve)
    if curve.ndim != 2 or curve.shape[0] == 0 or curve.shape[1] != len(STATE):
        raise InputError(w.path / name, f"a curve of (steps, {len(STATE)}) values expected, got shape {curve.shape}")
    p = w.file(name)
    with p.open("w", newline="") as f:
        out = csv.writer(f)
        out.writerow(CURVE_HEADER)
        for k, row in enumerate(curve):
            out.writerow([k, f"{k * DT:.2f}", *(f"{v:.9g}" for v in row)])
    return p


def write_horizon_rmse(w: FolderWriter, metrics: Mapping[str, Any], horizons: Mapping[str, int]) -> Path:
    """horizon_rmse.csv, long form of metrics.json's RMSE: one row per model, horizon (key -> steps, as in
    summary.json) and channel; an empty cell where the RMSE is null. Every model must hold every horizon."""
    where = w.path / HORIZON_RMSE
    parse_metrics(metrics, where)  # every horizon it holds has every channel
    for name, by_h in metrics.items():
        missing = [k for k in horizons if k not in by_h]
        if missing:
            raise InputError(where, f"{name}: no metrics at horizon {', '.join(missing)}")
    p = w.file(HORIZON_RMSE)
    with p.open("w", newline="") as f:
        out = csv.writer(f)
        out.writerow(HORIZON_RMSE_HEADER)
        for name, m in metrics.items():
            for key, h in horizons.items():
                for ch in STATE:
                    v = m[key][ch]["rmse"]
                    out.writerow([name, f"{h * DT:g}", h, ch, "" if v is None else f"{v:.9g}"])
    return p


def write_envelope(w: FolderWriter, envelope: Mapping[str, Any]) -> Path:
    """envelope.json, checked as `read_evaluation` checks it before it is written."""
    validate(Envelope, envelope, w.path / ENVELOPE)
    return w.write_json(ENVELOPE, envelope)


def write_windows(w: FolderWriter, ids: np.ndarray, episodes: np.ndarray, starts: np.ndarray, rmse: Mapping[str, Mapping[int, np.ndarray]]) -> Path:
    """windows.csv: per model, window and horizon (steps) the window's RMSE per channel; `rmse[model][steps]` is
    (W, 6), rows in window order, the window's id, episode and start row beside it."""
    where = w.path / WINDOWS
    n = len(ids)
    if len(episodes) != n or len(starts) != n:
        raise InputError(where, f"{n} window ids but {len(episodes)} episodes and {len(starts)} starts")
    for name, per_h in rmse.items():
        for h, arr in per_h.items():
            if np.shape(arr) != (n, len(STATE)):
                raise InputError(where, f"{name} at {h} steps: ({n}, {len(STATE)}) values expected, got shape {np.shape(arr)}")
    p = w.file(WINDOWS)
    with p.open("w", newline="") as f:
        out = csv.writer(f)
        out.writerow(WINDOWS_HEADER)
        for name, per_h in rmse.items():
            for i in range(n):
                for h, arr in per_h.items():
                    out.writerow([name, int(ids[i]), int(episodes[i]), int(starts[i]), f"{h * DT:g}", *(f"{v:.9g}" for v in arr[i])])
    return p


@dataclass(frozen=True)
class Evaluation:
    """A sealed evaluate folder, read whole and typed."""

    path: Path
    metrics: Metrics
    summary: EvaluationSummary
    eigenvalues: dict[str, np.ndarray]
    curves: dict[str, np.ndarray]  # model -> (H_max + 1, 6) RMSE over windows at steps 0 .. H_max
    plots: list[str] = field(default_factory=list)  # PNG names under plots/
    folder: StageFolder | None = None
    ratios: Ratios | None = None  # the paired ratio intervals; None where evaluate computed none
    envelope: Envelope | None = None  # the training envelope; None in a folder written before evaluate had it

    @property
    def horizons(self) -> list[str]:
        return sorted({h for by_h in self.metrics.values() for h in by_h}, key=lambda k: float(k.rstrip("s")))

    def plot(self, name: str) -> Path:
        """The checked path of one of its plots."""
        assert self.folder is not None
        return self.folder.verified_path(f"{PLOTS}/{name}")


def read_evaluation(path: str | Path) -> Evaluation:
    folder = StageFolder(path, STAGE)
    where = folder.path
    metrics = parse_metrics(folder.read_json(METRICS), where / METRICS)
    if not metrics:
        raise InputError(where / METRICS, f"holds no models; {rerun(STAGE)}")
    summary = validate(EvaluationSummary, folder.read_json(SUMMARY), where / SUMMARY)
    eig_raw = folder.read_json(EIGENVALUES)
    if not isinstance(eig_raw, dict):
        raise InputError(where / EIGENVALUES, "not a JSON object")
    eigs = {}
    for name, v in eig_raw.items():
        try:
            eigs[name] = np.asarray(v["real"], dtype=np.float64) + 1j * np.asarray(v["imag"], dtype=np.float64)
        except (KeyError, TypeError, ValueError):
            raise InputError(where / EIGENVALUES, f"{name}: {{real: [...], imag: [...]}} expected") from None
    curves = {}
    for name in folder.names(".csv", under=CURVES):
        model = Path(name).stem
        curves[model] = read_curve(folder, name)
    plots = [Path(n).name for n in folder.names(".png", under=PLOTS)]
    ratios = parse_ratios(folder.read_json(RATIOS), where / RATIOS) if folder.has(RATIOS) else None
    envelope = validate(Envelope, folder.read_json(ENVELOPE), where / ENVELOPE) if folder.has(ENVELOPE) else None
    return Evaluation(where, metrics, summary, eigs, curves, plots, folder, ratios, envelope)


def read_curve(folder: StageFolder, name: str) -> np.ndarray:
    """curves/<model>.csv -> (H_max + 1, 6), rows step 0, 1, ... (checked consecutive)."""
    rows = list(folder.csv_rows(name))
    where = folder.path / name
    if not rows or rows[0] != CURVE_HEADER:
        raise InputError(where, f"header step, t, {', '.join(STATE)} expected")
    try:
        arr = np.array([[float(x) for x in r[2:]] for r in rows[1:]], dtype=np.float64).reshape(-1, len(STATE))
        steps = [int(r[0]) for r in rows[1:]]
    except ValueError as exc:
        raise InputError(where, f"not a numeric curve ({exc})") from None
    if steps != list(range(len(steps))):
        raise InputError(where, "steps are not 0, 1, 2, ...")
    return arr


def eigenvalues_json(eigs: dict[str, np.ndarray]) -> dict[str, Any]:
    return {k: {"real": v.real.tolist(), "imag": v.imag.tolist()} for k, v in eigs.items()}
