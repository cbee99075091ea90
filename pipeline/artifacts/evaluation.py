"""The evaluate stage's output: metrics, summary, eigenvalues, per-step curves, per-window RMSE, plots.

Folder (docs/contracts.md): `metrics.json` (`Metrics`), `summary.json`
(`EvaluationSummary`), `eigenvalues.json` (name -> {real, imag}),
`horizon_rmse.csv`, `windows.csv`, `curves/<model>.csv` (RMSE over windows at
each step k = 0 .. H_max, step 0 = the reconstruction), `plots/*.png`,
`manifest.json`.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from pipeline.artifacts.folder import FolderWriter, StageFolder, rerun
from pipeline.artifacts.results import Metrics, Record, parse_metrics, validate
from pipeline.channels import STATE
from pipeline.errors import InputError

STAGE = "evaluate"
METRICS, SUMMARY, EIGENVALUES = "metrics.json", "summary.json", "eigenvalues.json"
CURVES, PLOTS = "curves", "plots"


class WindowCounts(Record):
    scored: int
    skipped: dict[str, int] = {}


class ModelInfo(Record):
    kind: str
    history: int = 1
    subsystem: bool = False
    non_finite_windows: int = 0


class EvaluationSummary(Record):
    split: str
    horizons: dict[str, int]  # horizon key -> steps
    dt: float
    windows: WindowCounts
    models: dict[str, ModelInfo]


def writer(out_dir: str | Path) -> FolderWriter:
    return FolderWriter(out_dir, STAGE)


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
    return Evaluation(where, metrics, summary, eigs, curves, plots, folder)


def read_curve(folder: StageFolder, name: str) -> np.ndarray:
    """curves/<model>.csv -> (H_max + 1, 6), rows step 0, 1, ... (checked consecutive)."""
    rows = list(folder.csv_rows(name))
    where = folder.path / name
    if not rows or rows[0] != ["step", "t", *STATE]:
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
