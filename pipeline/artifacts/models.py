"""Model folders (`models/<name>/`): the ddk model files, sealed by the layer's manifest.

The file format inside (config.json with kind, format_version, config,
normalisation and a checksum over its own content and the weights;
weights.safetensors) belongs to `ddk` (`ddk.modelfile`), which can load a model
folder on its own. The layer adds the folder-level guarantees every pipeline
consumer relies on: the folder is written atomically under a lock, its manifest
lists every file with its sha256, and a model is loaded only from a sealed folder
whose files all match.
"""

from __future__ import annotations

import csv
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ddk.modelfile import CONFIG, WEIGHTS
from ddk.predictor import Predictor
from pipeline.artifacts.folder import AtomicFile, FolderWriter, StageFolder
from pipeline.artifacts.results import Record, validate
from pipeline.errors import ConfigError, InputError

STAGE = "model"  # a model folder is written by the train or the baseline stage
TRAINING_CURVE = "training_curve.csv"  # inside the model folder when the train stage is given no --curve
CURVE_FIRST = ("epoch", "train_loss", "val_loss")  # the columns `dvc plots` reads, first in every row


def writer(out_dir: str | Path, stage: str) -> FolderWriter:
    """A model folder's writer; `stage` is "train" or "baseline" (recorded in the manifest)."""
    if stage not in ("train", "baseline"):
        raise ValueError(f"a model folder is written by train or baseline, not {stage!r}")
    return FolderWriter(out_dir, stage)


def save_model(predictor: Any, out_dir: str | Path, stage: str) -> None:
    """`predictor.save(dir)` into a sealed model folder."""
    with writer(out_dir, stage) as w:
        predictor.save(w.path)


def open_model(directory: str | Path) -> StageFolder:
    """A sealed model folder with every listed file checked against its sha256, and ddk's own checksum
    (config.json's content, normalisation included, and the weights) checked too."""
    from ddk.modelfile import read_config

    folder = StageFolder(directory, STAGE)
    for name in folder.names():
        folder.read_bytes(name)
    if not folder.has(CONFIG):
        raise InputError(folder.path, f"no {CONFIG} in the model folder's manifest")
    read_config(folder.path)
    return folder


def load_model(directory: str | Path) -> Predictor:
    """A model from a sealed, intact folder (`ddk.registry.load_model` does the rest of the checks)."""
    from ddk.registry import load_model as ddk_load

    open_model(directory)
    return ddk_load(Path(directory))


def load_models(dirs: Sequence[str | Path], command: str) -> dict[str, Predictor]:
    """Model folders -> {folder name: Predictor}; names must be unique (they key the metrics)."""
    models: dict[str, Predictor] = {}
    for d in map(Path, dirs):
        if d.name in models:
            raise ConfigError(f"{command}: two model directories are named {d.name!r}")
        models[d.name] = load_model(d)
    return models


def seed_dirs(directory: str | Path) -> dict[int, Path]:
    """A model folder's other seeds (train.seeds after the first): seed -> its sealed folder <directory>/seeds/<seed>."""
    root = Path(directory) / "seeds"
    if not root.is_dir():
        return {}
    return {
        int(c.name): c for c in sorted(root.iterdir(), key=lambda c: c.name) if c.is_dir() and c.name.isdigit() and (c / "manifest.json").is_file()
    }


def model_dirs(models: str | Path | Iterable[str | Path] | None) -> dict[str, Path]:
    """Model name (folder name) -> folder: one model folder, a folder of them, or a list.
    Hidden entries (a writer's temporary folders, locks) are never models."""
    if models is None:
        return {}
    paths = [Path(models)] if isinstance(models, (str, Path)) else [Path(p) for p in models]
    out: dict[str, Path] = {}
    for p in paths:
        if (p / CONFIG).is_file() or (p / "manifest.json").is_file():
            out[p.name] = p
        elif p.is_dir():
            out.update({c.name: c for c in sorted(p.iterdir()) if c.is_dir() and not c.name.startswith(".")})
        else:
            raise InputError(p, "not a model directory or a folder of them")
    return out


# ---------------------------------------------------------------- what the report shows of a model


class Check(Record):
    name: str
    value: float | None = None
    expected: str | None = None
    ok: bool


class Plausibility(Record):
    """Is a fitted physical model a car (the physics baseline): its checks and one-line warnings."""

    ok: bool
    checks: list[Check] = []
    warnings: list[str] = []


class PoseChoice(Record):
    chosen: str  # kinematic | latent (one read-out for every step) | per_step (pose_readout's weights)
    position_rmse_m: dict[str, float] | None = None  # validation position RMSE of each pose read-out
    reason: str | None = None  # when there was nothing to compare
    rule: str | None = None  # per_step: how the weights were fitted (ddk.pose_readout)
    velocity_scale_not_fitted: str | None = None  # train.pose_scale on, but the windows could not tell it: why


class PoseReadout(Record):
    """A Koopman model file's per-step pose read-out (model.pose auto): the kinematic pose's weight at steps 0..H."""

    kinematic_weight: list[float]
    velocity_scale: list[float] | None = None  # train.pose_scale: (s_x, s_y) on the velocities in the kinematic pose


class Training(Record):
    seconds: float | None = None  # Koopman training
    fit_seconds_total: float | None = None  # baselines: the whole fit
    epochs_run: int | None = None
    steps: int | None = None
    pairs: int | None = None  # EDMDc least-squares pairs
    samples: int | None = None  # physics fit samples
    stopped_by: str | None = None
    best_epoch: int | None = None
    best_val_loss: float | None = None
    plausibility: Plausibility | None = None  # physics baseline
    pose: PoseChoice | None = None  # Koopman model.pose auto: what training chose, and why
    train_minutes: float | None = None  # Koopman: the training split's length
    train_windows: int | None = None  # Koopman: the training windows it was sampled from
    physics_start: dict[str, Any] | None = None  # Koopman: whether the state block started at the fitted bicycle (pipeline.train)
    pose_scale: dict[str, Any] | None = None  # physics `pose_scale: true`: the fit of the pose's velocity scale
    members: dict[str, Any] | None = None  # Koopman train.members: the mean of these trainings (pipeline.train.members)


class ModelFile(Record):
    kind: str
    format_version: int
    model: dict[str, Any] | None = None  # Koopman ModelConfig
    dictionary_size: int | None = None  # EDMDc
    parameters: dict[str, Any] | None = None  # physics: fitted physical parameters
    eigenvalues: dict[str, Any] | None = None
    training: Training = Training()
    pose_readout: PoseReadout | None = None
    pose_scale: list[float] | None = None  # physics `pose_scale: true`: (s_x, s_y) on the velocities in its pose
    normalisation: dict[str, Any] | None = None  # a Koopman model's (ddk.normalise), its coordinates included


@dataclass(frozen=True)
class ModelSummary:
    """One model folder summarised for the report's Models table."""

    name: str
    kind: str
    lifted: int | None  # latent / dictionary size
    parameters: int | None  # trained numbers
    seconds: float | None
    epochs: int | None
    steps: int | None
    samples: int | None
    stopped_by: str | None
    best_epoch: int | None
    best_val_loss: float | None
    eigenvalues: np.ndarray | None
    plausibility: Plausibility | None = None
    pose: str | None = None  # a Koopman model's pose read-out (model.pose)
    pose_choice: PoseChoice | None = None
    pose_weights: tuple[float, ...] | None = None  # pose auto: the kinematic weight at steps 0..H (ddk.pose_readout)
    pose_scale: tuple[float, ...] | None = None  # (s_x, s_y) on the velocities in the kinematic pose, where fitted
    pose_scale_not_fitted: str | None = None  # asked for, but the windows could not tell it: why (DDK's or the bicycle's)
    train_minutes: float | None = None
    train_windows: int | None = None
    physics_start: Mapping[str, Any] | None = None
    input_lag_s: tuple[float, ...] = ()  # a Koopman model's actuator lag per control (model.input_lag_s); () none
    # a Koopman model's coordinates (model.coordinates; None: velocities, every file before them) and, in curvature,
    # the speed its slip and curvature are weighted at (model.coordinate_speed)
    coordinates: str | None = None
    coordinate_speed: float | None = None
    # a Koopman model that is the mean of several trainings (train.members): their seeds, and the rule that chose it
    members: tuple[int, ...] | None = None
    members_below_minutes: float | None = None


def _count(v: Any) -> int:
    if isinstance(v, Mapping):
        return sum(_count(x) for x in v.values())
    return int(isinstance(v, (int, float)) and not isinstance(v, bool) and np.isfinite(v))


def model_summary(directory: str | Path) -> ModelSummary:
    folder = open_model(directory)
    where = folder.path / CONFIG
    cfg = validate(ModelFile, folder.read_json(CONFIG), where)
    params: int | None
    if folder.has(WEIGHTS):
        from safetensors import SafetensorError, safe_open

        try:
            with safe_open(str(folder.path / WEIGHTS), framework="numpy") as f:
                params = int(sum(int(np.prod(f.get_slice(k).get_shape())) for k in f.keys()))
        except (SafetensorError, OSError, ValueError) as exc:
            raise InputError(folder.path / WEIGHTS, f"not a safetensors file ({exc})") from None
    elif cfg.parameters is not None:
        params = _count(cfg.parameters)
    else:
        params = 0 if cfg.kind == "constant_velocity" else None
    tr = cfg.training
    mu = None
    if cfg.eigenvalues is not None and "real" in cfg.eigenvalues:
        mu = np.asarray(cfg.eigenvalues["real"], dtype=np.float64) + 1j * np.asarray(cfg.eigenvalues.get("imag", 0.0), dtype=np.float64)
    lifted = (cfg.model or {}).get("K") or cfg.dictionary_size
    # what the model computes in is its normalisation's (a file without the key: velocities), not the setting alone
    coordinates = ((cfg.normalisation or {}).get("coordinates") or {}).get("kind", "velocities") if cfg.normalisation else None
    return ModelSummary(
        name=Path(directory).name,
        kind=cfg.kind,
        lifted=int(lifted) if lifted else None,
        parameters=params,
        seconds=tr.seconds if tr.seconds is not None else tr.fit_seconds_total,
        epochs=tr.epochs_run,
        steps=tr.steps,
        samples=tr.pairs if tr.pairs is not None else tr.samples,
        stopped_by=tr.stopped_by,
        best_epoch=tr.best_epoch,
        best_val_loss=tr.best_val_loss,
        eigenvalues=mu,
        plausibility=tr.plausibility,
        pose=(cfg.model or {}).get("pose"),
        pose_choice=tr.pose,
        pose_weights=tuple(cfg.pose_readout.kinematic_weight) if cfg.pose_readout is not None else None,
        pose_scale=_pose_scale(cfg),
        pose_scale_not_fitted=(tr.pose.velocity_scale_not_fitted if tr.pose is not None else None) or (tr.pose_scale or {}).get("not_fitted"),
        train_minutes=tr.train_minutes,
        train_windows=tr.train_windows,
        physics_start=tr.physics_start,
        input_lag_s=tuple(float(t) for t in (cfg.model or {}).get("input_lag_s") or ()),
        coordinates=coordinates,
        coordinate_speed=(cfg.model or {}).get("coordinate_speed") if coordinates == "curvature" else None,
        members=tuple(int(k) for k in tr.members.get("seeds", ())) if tr.members else None,
        members_below_minutes=tr.members.get("below_minutes") if tr.members else None,
    )


def _pose_scale(cfg: ModelFile) -> tuple[float, ...] | None:
    """The velocity scale a model's kinematic pose integrates with: a Koopman file's pose read-out's, a physics file's own."""
    scale = cfg.pose_readout.velocity_scale if cfg.pose_readout is not None and cfg.pose_readout.velocity_scale is not None else cfg.pose_scale
    return None if scale is None else tuple(float(v) for v in scale)


def write_training_curve(history: Sequence[Mapping[str, float]], path: Path) -> None:
    """The training curve for `dvc plots`: one row per epoch, epoch, train_loss, val_loss first, then what else the
    loop recorded (written atomically). Refused: a row without the first three, or an epoch column that does not count
    1, 2, ... (a curve whose plot would lie about the training); a NaN loss is written as recorded."""
    for i, row in enumerate(history):
        missing = [k for k in CURVE_FIRST if k not in row]
        if missing:
            raise InputError(path, f"epoch row {i + 1} lacks {', '.join(missing)}")
        if row["epoch"] != i + 1:
            raise InputError(path, f"row {i + 1} is epoch {row['epoch']}: the epochs must count 1, 2, ...")
    cols = list(CURVE_FIRST) + [k for k in (history[0] if history else {}) if k not in CURVE_FIRST]
    with AtomicFile(path) as tmp, tmp.open("w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=cols)
        w.writeheader()
        for row in history:
            w.writerow({k: (f"{v:.8g}" if isinstance(v, float) else v) for k, v in row.items()})
