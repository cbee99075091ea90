"""Multi-step prediction error of models on the stored evaluation windows.

Definitions (all in physical SI units, in the window's vehicle frame, i.e. the
frame of the window's stored origin (xo, yo, psio)):

- err[w, k, j] = predicted - true value of channel j at step k of window w,
  k = 0 .. H_max; the prediction starts from the true state at step 0 (and the
  c - 1 true states before it for models with history c) and is rolled out
  open loop with the recorded controls u_0 .. u_{k-1}. err[w, 0] is the
  reconstruction error and is not part of any RMSE below.
- RMSE of window w at horizon H: rmse[w, H, j] = sqrt(mean_{k=1..H} err[w, k, j]^2).
- metrics at horizon H (metrics.json, model -> horizon -> channel):
    rmse        = mean over windows of rmse[w, H, j]   (the paper's Table VI number)
    rmse_pooled = sqrt(mean over windows and steps 1..H of err^2)
    max_abs     = max over windows and steps 1..H of |err|
  A value is null when a model produced a non-finite prediction in any window
  (counted in summary.json), never a number over a subset.
- per-step curve (curves/<model>.csv): sqrt(mean over windows of err[w, k, j]^2), k = 0 .. H_max.
- horizon curve (plot): mean over windows of rmse[w, H, j] for H = 1 .. H_max;
  it passes through the metrics' `rmse` at the reported horizons.

`score_window` (one window) and `score_windows` (a batch) are the scorer; a
streaming replay calling `score_window` per window gets the numbers this stage
gets with `batch_size: 1` (larger batches only change float rounding inside a
model).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import numpy as np

from ddk.config import Bool, NonNegativeInt, PositiveInt, config
from ddk.frames import to_vehicle_frame
from ddk.predictor import PoseViews, Predictor, Spectral, subsystem_of
from pipeline import plots
from pipeline.artifacts import evaluation
from pipeline.artifacts.episodes import WINDOWS, EpisodesFolder
from pipeline.channels import DT, STATE
from pipeline.errors import ConfigError, InputError

SUBSYSTEM_SUFFIX = "-subsystem"
LATENT_POSE_SUFFIX = "-latent_pose"  # a kinematic-pose model scored with the paper's pose read from z
STATS: tuple[str, ...] = ("rmse", "rmse_pooled", "max_abs")


@config(section="evaluate")
class EvaluateConfig:
    """The `evaluate:` section of params.yaml."""

    split: Literal["val", "test"] = "test"  # which stored windows to score
    horizons: tuple[PositiveInt, ...] = (100, 200, 500)  # steps; 2 s, 4 s, 10 s at 20 ms
    batch_size: PositiveInt = 64  # windows per predict call
    subsystem: Bool = True  # also score predict_subsystem where a model has it
    latent_pose: Bool = True  # also score a kinematic-pose model with the pose read from z (<name>-latent_pose)
    plot_windows: NonNegativeInt = 3  # test windows drawn as predicted-vs-true figures
    plots: Bool = True

    def __post_init__(self) -> None:
        hs = tuple(sorted(self.horizons))
        if not hs or len(set(hs)) != len(hs):
            raise ConfigError(f"evaluate.horizons: distinct step counts >= 1 needed, got {list(self.horizons)}")
        object.__setattr__(self, "horizons", hs)


def horizon_key(steps: int) -> str:
    """metrics.json key of a horizon: its duration, '2s', '4s', '10s'."""
    return f"{steps * DT:g}s"


# ---------------------------------------------------------------- the scorer


def score_windows(
    true_states: np.ndarray,
    controls: np.ndarray,
    origins: np.ndarray,
    predictor: Predictor,
    history: np.ndarray | None = None,
    subsystem: bool = False,
) -> np.ndarray:
    """Prediction errors of a batch of windows.

    true_states: (B, H+1, 6) true s_0 .. s_H in the ingested local (absolute) frame.
    controls:    (B, H, n)   recorded u_0 .. u_{H-1}.
    origins:     (B, 3)      (xo, yo, psio) of each window's vehicle frame.
    history:     (B, >= c-1, 6) true states before s_0, absolute, oldest first; the
                 last c - 1 are used (None when the predictor has history 1).
    returns:     (B, H+1, 6) predicted - true, in the vehicle frame.
    """
    true_states = np.asarray(true_states, dtype=np.float64)
    b, h1, _ = true_states.shape
    c = int(predictor.history)
    local_true = to_vehicle_frame(true_states, origins)  # (B, H+1, 6)
    if c > 1:
        if history is None or history.shape[1] < c - 1:
            got = 0 if history is None else history.shape[1]
            raise ValueError(f"predictor {predictor.kind!r} needs {c - 1} history frame(s), got {got}")
        past = to_vehicle_frame(np.asarray(history, dtype=np.float64)[:, history.shape[1] - (c - 1) :], origins)
        inputs = np.concatenate([past, local_true[:, :1]], axis=1)  # (B, c, 6)
    else:
        inputs = local_true[:, :1]
    if subsystem:
        sub = subsystem_of(predictor)
        if sub is None:
            raise ValueError(f"model {predictor.kind!r} has no interpretable subsystem to score")
        fn = sub.predict_subsystem
    else:
        fn = predictor.predict
    pred = np.asarray(fn(inputs, np.asarray(controls, dtype=np.float64)), dtype=np.float64)
    if pred.shape != (b, h1, 6):
        raise InputError(f"model {predictor.kind!r}", f"predict returned shape {pred.shape}, expected {(b, h1, 6)}")
    return pred - local_true


def score_window(
    true_states: np.ndarray,
    controls: np.ndarray,
    origin: np.ndarray,
    predictor: Predictor,
    history: np.ndarray | None = None,
    subsystem: bool = False,
) -> np.ndarray:
    """`score_windows` for one window: (H+1, 6), (H, n), (3,), history (>= c-1, 6) -> errors (H+1, 6)."""
    hist = None if history is None else np.asarray(history)[None]
    return score_windows(np.asarray(true_states)[None], np.asarray(controls)[None], np.asarray(origin)[None], predictor, hist, subsystem)[0]


def window_rmse(errors: np.ndarray, horizon: int) -> np.ndarray:
    """(W, H_max+1, 6) errors -> (W, 6) per-window RMSE over steps 1..horizon."""
    return np.sqrt(np.mean(errors[:, 1 : horizon + 1] ** 2, axis=1))


def horizon_curve(errors: np.ndarray) -> np.ndarray:
    """(W, H_max+1, 6) -> (H_max, 6): mean over windows of the RMSE at H = 1 .. H_max."""
    cum = np.cumsum(errors[:, 1:] ** 2, axis=1) / np.arange(1, errors.shape[1])[None, :, None]
    return np.sqrt(cum).mean(axis=0)


def step_curve(errors: np.ndarray) -> np.ndarray:
    """(W, H_max+1, 6) -> (H_max+1, 6): RMSE over windows at each step k."""
    return np.sqrt(np.mean(errors**2, axis=0))


def _num(v: float) -> float | None:
    return float(v) if math.isfinite(v) else None


def aggregate(errors: np.ndarray, horizons: Sequence[int]) -> dict[str, dict[str, dict[str, float | None]]]:
    """errors (W, H_max+1, 6) -> {horizon key: {channel: {rmse, rmse_pooled, max_abs}}} (module docstring)."""
    if errors.shape[0] == 0:
        raise ValueError("no windows to aggregate")
    out: dict[str, dict[str, dict[str, float | None]]] = {}
    with np.errstate(over="ignore", invalid="ignore"):
        for h in horizons:
            seg = errors[:, 1 : h + 1]
            per_window = window_rmse(errors, h).mean(axis=0)
            pooled = np.sqrt(np.mean(seg**2, axis=(0, 1)))
            mx = np.abs(seg).max(axis=(0, 1))
            out[horizon_key(h)] = {
                ch: {"rmse": _num(per_window[j]), "rmse_pooled": _num(pooled[j]), "max_abs": _num(mx[j])} for j, ch in enumerate(STATE)
            }
    return out


# ---------------------------------------------------------------- the stage


@dataclass(frozen=True)
class WindowSet:
    """The scored windows as arrays (absolute frame), with their table rows."""

    ids: np.ndarray  # (W,) window ids
    episodes: np.ndarray  # (W,)
    starts: np.ndarray  # (W,)
    true_states: np.ndarray  # (W, H+1, 6)
    controls: np.ndarray  # (W, H, n)
    origins: np.ndarray  # (W, 3)
    history: np.ndarray  # (W, P, 6) the P rows before each start
    skipped_insufficient_history: int


def load_windows(episodes_dir: str | Path, split: str, horizon: int, history_rows: int) -> WindowSet:
    """The stored `split` windows cut to `horizon` steps, with `history_rows` rows before each.

    Read through the artifacts layer, so the episodes and windows pass the shared validity
    rule (contiguous 20 ms rows, finite values, windows inside their episodes) first.
    Windows starting fewer than `history_rows` rows into their episode are skipped (counted).
    """
    ep = EpisodesFolder(episodes_dir)
    sel = ep.windows(split)
    wpath = ep.path / WINDOWS
    if sel.empty:
        raise InputError(wpath, f"no {split} windows stored")
    short = int((sel["length"] < horizon + 1).sum())
    if short:
        raise ConfigError(
            f"evaluate.horizons: {horizon} steps exceed the stored windows ({int(sel['length'].min()) - 1} steps); raise episodes.window_steps"
        )
    df = ep.split(split)
    spans = ep.spans(split)
    states = df[list(STATE)].to_numpy(np.float64)
    ctrl = df[list(ep.controls(split))].to_numpy(np.float64)
    keep = sel["start"].to_numpy() >= history_rows
    sel_k = sel[keep]
    n = len(sel_k)
    true = np.empty((n, horizon + 1, 6))
    u = np.empty((n, horizon, ctrl.shape[1]))
    hist = np.empty((n, history_rows, 6))
    for i, (e, start) in enumerate(zip(sel_k["episode"], sel_k["start"])):
        a = spans[int(e)][0] + int(start)
        true[i] = states[a : a + horizon + 1]
        u[i] = ctrl[a : a + horizon]
        hist[i] = states[a - history_rows : a]
    return WindowSet(
        ids=sel_k["window"].to_numpy(),
        episodes=sel_k["episode"].to_numpy(),
        starts=sel_k["start"].to_numpy(),
        true_states=true,
        controls=u,
        origins=sel_k[["xo", "yo", "psio"]].to_numpy(np.float64),
        history=hist,
        skipped_insufficient_history=int((~keep).sum()),
    )


def _scored_models(models: Mapping[str, Predictor], subsystem: bool, latent_pose: bool = False) -> list[tuple[str, Predictor, bool]]:
    out: list[tuple[str, Predictor, bool]] = []
    for name, p in models.items():  # each model, its latent-pose view, then its interpretable subsystem
        out.append((name, p, False))
        if latent_pose and isinstance(p, PoseViews) and p.pose == "kinematic":
            out.append((name + LATENT_POSE_SUFFIX, p.with_pose("latent"), False))
        if subsystem and subsystem_of(p) is not None:
            out.append((name + SUBSYSTEM_SUFFIX, p, True))
    names = [n for n, _, _ in out]
    if len(set(names)) != len(names):
        raise ConfigError(f"evaluate: model names collide ({', '.join(names)}); rename a model directory")
    return out


def run_evaluate(
    episodes_dir: str | Path,
    models: Mapping[str, Predictor],
    out_dir: str | Path,
    cfg: EvaluateConfig,
    progress: Callable[[int, int], None] | None = None,
) -> dict:
    """Score every model on the stored windows; write metrics, curves, CSVs, plots. Returns metrics.json's dict."""
    if not models:
        raise ConfigError("evaluate: no models given")
    hmax = max(cfg.horizons)
    need = max(int(p.history) for p in models.values()) - 1
    ws = load_windows(episodes_dir, cfg.split, hmax, need)
    if len(ws.ids) == 0:
        raise InputError(
            Path(episodes_dir) / "windows.parquet",
            f"all {ws.skipped_insufficient_history} {cfg.split} windows start before the {need} history rows a model needs",
        )
    scored = _scored_models(models, cfg.subsystem, cfg.latent_pose)
    n = len(ws.ids)
    batches = [(i, min(i + cfg.batch_size, n)) for i in range(0, n, cfg.batch_size)]
    total, done = len(batches) * len(scored), 0
    errors: dict[str, np.ndarray] = {}
    for name, pred, sub in scored:
        parts = []
        for a, b in batches:
            parts.append(score_windows(ws.true_states[a:b], ws.controls[a:b], ws.origins[a:b], pred, ws.history[a:b], sub))
            done += 1
            if progress is not None:
                progress(done, total)
        errors[name] = np.concatenate(parts, axis=0)

    metrics = {name: aggregate(err, cfg.horizons) for name, err in errors.items()}
    eig = {name: np.asarray(p.eigenvalues, dtype=np.complex128).ravel() for name, p in models.items() if isinstance(p, Spectral)}
    horizons = {horizon_key(h): h for h in cfg.horizons}
    summary = {
        "split": cfg.split,
        "horizons": horizons,
        "dt": DT,
        "windows": {
            "scored": n,
            "skipped": {"insufficient_history": ws.skipped_insufficient_history},
        },
        "models": {
            name: {
                "kind": str(p.kind),
                "history": int(p.history),
                "subsystem": sub,
                "non_finite_windows": int((~np.isfinite(errors[name]).all(axis=(1, 2))).sum()),
            }
            for name, p, sub in scored
        },
    }
    with evaluation.writer(out_dir) as w:  # sealed and renamed into place when every file is written
        w.write_json(evaluation.METRICS, metrics)
        for name, err in errors.items():
            evaluation.write_curve(w, name, step_curve(err))
        evaluation.write_horizon_rmse(w, metrics, horizons)
        evaluation.write_windows(w, ws.ids, ws.episodes, ws.starts, {n: {h: window_rmse(e, h) for h in cfg.horizons} for n, e in errors.items()})
        w.write_json(evaluation.EIGENVALUES, evaluation.eigenvalues_json(eig))
        w.write_json(evaluation.SUMMARY, summary)
        if cfg.plots:
            _write_plots(w.path / evaluation.PLOTS, ws, errors, eig, cfg)
    return metrics


def _write_plots(plot_dir: Path, ws: WindowSet, errors: Mapping[str, np.ndarray], eig: Mapping[str, np.ndarray], cfg: EvaluateConfig) -> None:
    plot_dir.mkdir(parents=True, exist_ok=True)
    with np.errstate(over="ignore", invalid="ignore"):
        curves = {name: horizon_curve(err) for name, err in errors.items()}
    plots.rmse_vs_horizon(curves, DT, cfg.horizons, plot_dir / "rmse_vs_horizon.png")
    with np.errstate(over="ignore", invalid="ignore"):
        steps = {name: step_curve(err) for name, err in errors.items()}
    plots.step_error(steps, DT, plot_dir / "step_error.png")
    n = len(ws.ids)
    picks = sorted(set(np.linspace(0, n - 1, min(cfg.plot_windows, n)).round().astype(int).tolist())) if cfg.plot_windows else []
    for i in picks:
        true = to_vehicle_frame(ws.true_states[i], ws.origins[i])
        preds = {name: err[i] + true for name, err in errors.items()}
        plots.window_prediction(
            DT * np.arange(len(true)),
            true,
            preds,
            plot_dir / f"window_{int(ws.ids[i])}.png",
            title=f"{cfg.split} window {int(ws.ids[i])} (episode {int(ws.episodes[i])}, row {int(ws.starts[i])})",
        )
    if eig:
        plots.eigenvalues(eig, plot_dir / "eigenvalues.png")
