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
- rmse_lo, rmse_hi: the percentile bootstrap interval of `rmse` over the windows (`bootstrap_intervals`);
  ratios.json: the paired interval of every ratio of two models' RMSE, per channel and channel group.
- envelope.json: the train and scored split's ranges, the share of scored windows outside the training
  envelope (pipeline.episodes.envelope), and `rmse` (with its interval) over the windows inside and outside it.
- rmse_seed_mean, rmse_seed_std, rmse_seed_min, rmse_seed_max: `rmse` over the models of every seed
  (train.seeds; models/<name>/seeds/<seed>), only where a model has more than one.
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
from typing import Annotated, Any, Literal

import numpy as np
from pydantic import Field, Strict

from ddk.config import Bool, NonNegativeInt, PositiveInt, config
from ddk.frames import to_vehicle_frame
from ddk.predictor import PoseViews, Predictor, Spectral, subsystem_of
from pipeline import plots
from pipeline.artifacts import evaluation
from pipeline.artifacts.episodes import WINDOWS, EpisodesFolder
from pipeline.channels import DT, GROUPS, STATE
from pipeline.episodes import envelope
from pipeline.errors import ConfigError, InputError

SUBSYSTEM_SUFFIX = "-subsystem"
LATENT_POSE_SUFFIX = "-latent_pose"  # a kinematic-pose model scored with the paper's pose read from z
STATS: tuple[str, ...] = ("rmse", "rmse_pooled", "max_abs")


@config
class BootstrapSettings:
    """`evaluate.bootstrap`: the percentile bootstrap over the scored windows (`bootstrap_intervals`)."""

    resamples: NonNegativeInt = 2000  # 0: no intervals
    level: Annotated[float, Strict(), Field(gt=0, lt=1)] = 0.95
    seed: NonNegativeInt = 0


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
    bootstrap: BootstrapSettings = BootstrapSettings()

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


# ---------------------------------------------------------------- the spread over windows


def resample_counts(windows: int, resamples: int, rng: np.random.Generator) -> np.ndarray:
    """(B, W): how often each of `windows` windows is drawn in each of `resamples` resamples of W draws with replacement."""
    return counts_of(rng.integers(0, windows, size=(resamples, windows)), windows)


def counts_of(indices: np.ndarray, windows: int) -> np.ndarray:
    """(B, W) window indices of B resamples -> (B, W) draw counts (a resample as a weight per window)."""
    b = indices.shape[0]
    flat = (np.asarray(indices) + windows * np.arange(b)[:, None]).ravel()
    return np.bincount(flat, minlength=b * windows).reshape(b, windows)


def resampled_means(values: np.ndarray, counts: np.ndarray) -> np.ndarray:
    """values (W, ...) per window, counts (B, W) -> (B, ...) the mean over each resample's windows."""
    w = values.shape[0]
    with np.errstate(over="ignore", invalid="ignore"):
        return np.tensordot(counts.astype(np.float64), values, axes=(1, 0)) / w


def percentile_interval(replicates: np.ndarray, level: float) -> tuple[np.ndarray, np.ndarray]:
    """(B, ...) bootstrap replicates -> the (lo, hi) quantiles at (1 -+ level) / 2 (numpy's linear interpolation);
    NaN where any replicate is not finite (a model that diverged in a window has no interval, as it has no RMSE)."""
    reps = np.where(np.isfinite(replicates).all(axis=0), replicates, np.nan)
    lo, hi = np.quantile(reps, [(1 - level) / 2, (1 + level) / 2], axis=0)
    return lo, hi


def _scores(per_window_means: np.ndarray) -> np.ndarray:
    """(..., 6) mean per-window RMSE per channel -> (..., 6 + groups): the channels, then each GROUPS score
    (the geometric mean of its channels, as the report ranks models)."""
    with np.errstate(divide="ignore", invalid="ignore"):
        logs = np.log(per_window_means)
        groups = [np.exp(logs[..., [STATE.index(c) for c in chs]].mean(axis=-1)) for chs in GROUPS.values()]
    return np.concatenate([per_window_means, np.stack(groups, axis=-1)], axis=-1)


SCORES: tuple[str, ...] = (*STATE, *GROUPS)  # ratios.json's score keys: the channels, then the groups


def bootstrap_intervals(
    per_window: Mapping[str, Mapping[int, np.ndarray]], counts: np.ndarray, level: float
) -> tuple[dict[str, dict[int, tuple[np.ndarray, np.ndarray]]], dict[int, np.ndarray]]:
    """The spread of the RMSE over the windows, by a percentile bootstrap (Efron & Tibshirani 1993, ch. 13).

    per_window: model -> horizon steps -> (W, 6) per-window RMSE (`window_rmse`); counts: (B, W) the resamples
    (`resample_counts`). Each resample draws W windows with replacement and recomputes the reported statistic,
    the mean over windows of the per-window RMSE (so the interval is that of the number in the table, not of
    the pooled RMSE). Every model is resampled with the same windows (paired), so a ratio of two models'
    RMSE is recomputed per resample and its interval carries the correlation of their errors: two models
    that fail on the same hard windows are compared on the windows, not on the luck of the draw.

    Why a percentile bootstrap over windows: the per-window RMSE is skewed (a few hard windows) and a ratio
    has no closed-form variance, while resampling needs no distribution; B = 2000 puts the 2.5 % quantile
    between the 50th and 51st replicate, and every statistic of every model is one (B, W) @ (W, K) product.
    What it does not cover: windows are taken as exchangeable, but the 10 s windows overlap by half
    (stride 250 of 500 steps) and windows of one drive share its conditions, so the interval is a lower
    bound on the spread over new drives; the spread over training seeds is separate (rmse_seed_*).

    Returns (cells, ratios): cells[model][steps] = (lo, hi) each (6,); ratios[steps] = (point, lo, hi) each
    (M, M, len(SCORES)), [a, b] the ratio of model a's score to model b's, models in `per_window`'s order.
    """
    names = list(per_window)
    steps = list(next(iter(per_window.values()))) if names else []
    cells: dict[str, dict[int, tuple[np.ndarray, np.ndarray]]] = {n: {} for n in names}
    ratios: dict[int, np.ndarray] = {}
    for h in steps:
        x = np.stack([np.asarray(per_window[n][h], dtype=np.float64) for n in names], axis=1)  # (W, M, 6)
        reps = resampled_means(x, counts)  # (B, M, 6)
        lo, hi = percentile_interval(reps, level)
        for i, n in enumerate(names):
            cells[n][h] = (lo[i], hi[i])
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            point = _scores(x.mean(axis=0))  # (M, S)
            rep_s = _scores(reps)  # (B, M, S)
            r_point = point[:, None] / point[None, :]  # (M, M, S)
            r_lo, r_hi = percentile_interval(rep_s[:, :, None] / rep_s[:, None, :], level)
        ratios[h] = np.stack([r_point, r_lo, r_hi])  # (3, M, M, S)
    return cells, ratios


def ratios_json(names: Sequence[str], ratios: Mapping[int, np.ndarray], cfg: BootstrapSettings, windows: int) -> dict[str, Any]:
    """ratios.json: the bootstrap's settings, and horizon key -> score -> model a -> model b -> {ratio, lo, hi}
    (a's RMSE over b's; null where either is not finite)."""
    out: dict[str, Any] = {"resamples": cfg.resamples, "level": cfg.level, "seed": cfg.seed, "windows": windows, "unit": "window"}
    table: dict[str, Any] = {}
    for h, arr in ratios.items():
        table[horizon_key(h)] = {
            score: {
                a: {b: dict(zip(("ratio", "lo", "hi"), (_num(arr[k, i, j, s]) for k in range(3)))) for j, b in enumerate(names) if j != i}
                for i, a in enumerate(names)
            }
            for s, score in enumerate(SCORES)
        }
    out["ratios"] = table
    return out


def seed_spread(values: Sequence[float | None]) -> dict[str, float | None]:
    """`rmse` of one cell over the seeds' models -> mean, std (ddof 1: the spread a new seed would show), min, max;
    all null if any seed's model has no RMSE there."""
    if any(v is None for v in values):
        return dict.fromkeys(("rmse_seed_mean", "rmse_seed_std", "rmse_seed_min", "rmse_seed_max"))
    a = np.asarray(values, dtype=np.float64)
    return {
        "rmse_seed_mean": _num(a.mean()),
        "rmse_seed_std": _num(a.std(ddof=1)),
        "rmse_seed_min": _num(a.min()),
        "rmse_seed_max": _num(a.max()),
    }


# ---------------------------------------------------------------- inside and outside the training envelope

MIN_WINDOWS_FOR_INTERVAL = 5  # fewer windows: a mean, but no bootstrap interval (five draws of a handful say nothing)


def subset_rmse(per_window: Mapping[str, Mapping[int, np.ndarray]], mask: np.ndarray, boot: BootstrapSettings, stream: int) -> dict[str, Any]:
    """The metrics' `rmse` (mean over windows of the per-window RMSE) over the windows `mask` selects, per model,
    horizon key and channel, with its bootstrap interval over those windows where there are at least
    MIN_WINDOWS_FOR_INTERVAL of them (resampled within the subset; `stream` keeps the subsets' draws apart).
    Null where a model's prediction was not finite in a selected window, as in metrics.json."""
    n = int(mask.sum())
    out: dict[str, Any] = {"windows": n, "models": {}}
    if n == 0:
        return out
    sub = {name: {h: np.asarray(v)[mask] for h, v in by_h.items()} for name, by_h in per_window.items()}
    cells: dict[str, dict[int, tuple[np.ndarray, np.ndarray]]] = {}
    if boot.resamples and n >= MIN_WINDOWS_FOR_INTERVAL:
        counts = resample_counts(n, boot.resamples, np.random.default_rng([boot.seed, stream]))
        cells, _ = bootstrap_intervals(sub, counts, boot.level)
    for name, by_h in sub.items():
        model: dict[str, dict[str, dict[str, float | None]]] = {}
        for h, v in by_h.items():
            with np.errstate(over="ignore", invalid="ignore"):
                mean = v.mean(axis=0)
            lo_hi = cells.get(name, {}).get(h)
            model[horizon_key(h)] = {
                ch: {"rmse": _num(mean[j])} | ({"rmse_lo": _num(lo_hi[0][j]), "rmse_hi": _num(lo_hi[1][j])} if lo_hi is not None else {})
                for j, ch in enumerate(STATE)
            }
        out["models"][name] = model
    return out


def envelope_json(
    ep: EpisodesFolder, split: str, ws: WindowSet, rows: int, per_window: Mapping[str, Mapping[int, np.ndarray]], boot: BootstrapSettings
) -> dict[str, Any]:
    """envelope.json (pipeline.episodes.envelope): the train and scored split's ranges, the training box, each
    scored window's share of rows outside it (its rows: steps 0 .. H_max), and every model's RMSE on the windows
    inside and outside the envelope."""
    tables = {s: ep.split(s) for s in dict.fromkeys(("train", split))}
    lon = envelope.longitudinal_of(tables["train"])
    names = envelope.quantity_names(lon)
    split_ranges = envelope.split_ranges(tables)
    train = envelope.quantities(tables["train"])
    box = envelope.Box.of_training(names, train)
    got = envelope.windows_outside(box, envelope.quantities(tables[split]), ws.first_rows, rows)
    outside = got.outside
    n = len(outside)
    stretches = envelope.stretch_starts(ep.spans("train"), rows)
    train_share = float(envelope.windows_outside(box, train, stretches, rows).outside.mean()) if len(stretches) else None
    return {
        "split": split,
        "quantities": envelope.quantity_info(lon),
        "ranges": {s: envelope.ranges_json(names, r) for s, r in split_ranges.items()},
        "box": {
            "split": "train",
            "low_percentile": envelope.LOW_PERCENTILE,
            "high_percentile": envelope.HIGH_PERCENTILE,
            "lo": dict(zip(names, box.lo.tolist())),
            "hi": dict(zip(names, box.hi.tolist())),
        },
        "max_outside_share": envelope.MAX_OUTSIDE_SHARE,
        "min_windows_for_interval": MIN_WINDOWS_FOR_INTERVAL,
        "windows": {
            "scored": n,
            "outside": int(outside.sum()),
            "share_outside": float(outside.mean()),
            # the same rule on the training split's own stretches of as many rows: what 'outside' means for seen data
            "train_stretches": int(len(stretches)),
            "train_share_outside": train_share,
            # windows that one quantity alone takes outside the envelope: which condition the test exceeds
            "outside_by_quantity": {q: int((got.share_by_quantity[:, i] > envelope.MAX_OUTSIDE_SHARE).sum()) for i, q in enumerate(names)},
        },
        "window_share_outside": {str(int(i)): float(v) for i, v in zip(ws.ids, got.share)},
        "rmse": {"inside": subset_rmse(per_window, ~outside, boot, 1), "outside": subset_rmse(per_window, outside, boot, 2)},
    }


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
    first_rows: np.ndarray  # (W,) the row of each window's step 0 in the split's frame


def load_windows(episodes_dir: str | Path | EpisodesFolder, split: str, horizon: int, history_rows: int) -> WindowSet:
    """The stored `split` windows cut to `horizon` steps, with `history_rows` rows before each.

    Read through the artifacts layer, so the episodes and windows pass the shared validity
    rule (contiguous 20 ms rows, finite values, windows inside their episodes) first.
    Windows starting fewer than `history_rows` rows into their episode are skipped (counted).
    """
    ep = episodes_dir if isinstance(episodes_dir, EpisodesFolder) else EpisodesFolder(episodes_dir)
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
    first = np.empty(n, dtype=np.int64)
    for i, (e, start) in enumerate(zip(sel_k["episode"], sel_k["start"])):
        a = first[i] = spans[int(e)][0] + int(start)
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
        first_rows=first,
    )


def _scored_models(models: Mapping[str, Predictor], subsystem: bool, latent_pose: bool = False) -> list[tuple[str, Predictor, bool]]:
    out: list[tuple[str, Predictor, bool]] = []
    for name, p in models.items():  # each model, its latent-pose view, then its interpretable subsystem
        out.append((name, p, False))
        if latent_pose and isinstance(p, PoseViews) and p.pose != "latent":  # kinematic, or chosen per step (auto)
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
    seeds: Mapping[str, Mapping[int, Predictor]] | None = None,
) -> dict:
    """Score every model on the stored windows; write metrics, curves, CSVs, plots. Returns metrics.json's dict.

    seeds: model name -> {seed: the model trained with that seed} for a model's other seeds (train.seeds
    after the first); their RMSE gives each cell's rmse_seed_* (module docstring), nothing else.
    """
    if not models:
        raise ConfigError("evaluate: no models given")
    hmax = max(cfg.horizons)
    need = max(int(p.history) for p in models.values()) - 1
    ep = EpisodesFolder(episodes_dir)
    ws = load_windows(ep, cfg.split, hmax, need)
    if len(ws.ids) == 0:
        raise InputError(
            Path(episodes_dir) / "windows.parquet",
            f"all {ws.skipped_insufficient_history} {cfg.split} windows start before the {need} history rows a model needs",
        )
    scored = _scored_models(models, cfg.subsystem, cfg.latent_pose)
    seeds = {name: dict(by_seed) for name, by_seed in (seeds or {}).items() if by_seed}
    unknown = sorted(set(seeds) - set(models))
    if unknown:
        raise ConfigError(f"evaluate: seed models of {', '.join(unknown)}, which is not evaluated")
    seed_scored = [_scored_models({name: p}, cfg.subsystem, cfg.latent_pose) for name, by_seed in seeds.items() for p in by_seed.values()]
    n = len(ws.ids)
    batches = [(i, min(i + cfg.batch_size, n)) for i in range(0, n, cfg.batch_size)]
    total, done = len(batches) * (len(scored) + sum(map(len, seed_scored))), 0

    def score_all(pred: Predictor, sub: bool) -> np.ndarray:
        nonlocal done
        parts = []
        for a, b in batches:
            parts.append(score_windows(ws.true_states[a:b], ws.controls[a:b], ws.origins[a:b], pred, ws.history[a:b], sub))
            done += 1
            if progress is not None:
                progress(done, total)
        return np.concatenate(parts, axis=0)

    errors = {name: score_all(pred, sub) for name, pred, sub in scored}
    seed_rmse: dict[str, list[dict[str, dict[str, dict[str, float | None]]]]] = {}  # scored name -> the other seeds' metrics
    for views in seed_scored:
        for name, pred, sub in views:
            seed_rmse.setdefault(name, []).append(aggregate(score_all(pred, sub), cfg.horizons))

    metrics = {name: aggregate(err, cfg.horizons) for name, err in errors.items()}
    per_window = {name: {h: window_rmse(e, h) for h in cfg.horizons} for name, e in errors.items()}
    boot = cfg.bootstrap
    ratios: dict[int, np.ndarray] = {}
    if boot.resamples:
        counts = resample_counts(n, boot.resamples, np.random.default_rng(boot.seed))
        cells, ratios = bootstrap_intervals(per_window, counts, boot.level)
        for name, by_h in cells.items():
            for h, (lo, hi) in by_h.items():
                for j, ch in enumerate(STATE):
                    metrics[name][horizon_key(h)][ch] |= {"rmse_lo": _num(lo[j]), "rmse_hi": _num(hi[j])}
    for name, others in seed_rmse.items():
        for key in metrics[name]:
            for ch in STATE:
                cell = metrics[name][key][ch]
                cell |= seed_spread([cell["rmse"], *(o[key][ch]["rmse"] for o in others)])
    env = envelope_json(ep, cfg.split, ws, hmax + 1, per_window, boot)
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
            | ({"seed_models": 1 + len(seed_rmse[name])} if name in seed_rmse else {})
            for name, p, sub in scored
        },
    }
    if boot.resamples:
        summary["bootstrap"] = {"resamples": boot.resamples, "level": boot.level, "seed": boot.seed, "unit": "window"}
    with evaluation.writer(out_dir) as w:  # sealed and renamed into place when every file is written
        w.write_json(evaluation.METRICS, metrics)
        for name, err in errors.items():
            evaluation.write_curve(w, name, step_curve(err))
        evaluation.write_horizon_rmse(w, metrics, horizons)
        evaluation.write_windows(w, ws.ids, ws.episodes, ws.starts, per_window)
        if ratios:
            w.write_json(evaluation.RATIOS, ratios_json(list(errors), ratios, boot, n), indent=None)
        evaluation.write_envelope(w, env)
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
