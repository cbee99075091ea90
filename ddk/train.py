"""The training loop (paper Algorithm 1), on arrays: plain PyTorch, Adam, early stopping.

Each step draws a batch of p + c step windows from the training episodes, each
in a freshly sampled vehicle frame, normalises them, encodes all p + 1 states
at once, rolls z_0 out p steps in closed form and minimises eq. (15) (with
`loss_stride` s > 1 only at steps 0, s, .., p: a deviation from the paper that
makes p = 500, the 10 s evaluation horizon, affordable). After
every epoch the loss on a fixed, seeded set of validation windows decides
early stopping and which weights are kept.

Deterministic on CPU for a given seed (torch seed, numpy Generator, torch's
deterministic algorithms), unless the wall-clock cap `max_minutes` ends the
run: that depends on the machine, and the summary says when it happened.
"""

from __future__ import annotations

import copy
import dataclasses
import math
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from typing import Annotated, Any, Literal

import numpy as np
import torch
from pydantic import Field, Strict

from ddk.channels import DT, STATE
from ddk.config import Bool, FrameOffsets, NonNegativeFloat, NonNegativeInt, PositiveFloat, PositiveInt, config
from ddk.distributed import World, leave, local_device, world_from_env, wrap
from ddk.errors import ConfigError
from ddk.kinematics import integrate_pose
from ddk.losses import TERMS, LossWeights, koopman_loss
from ddk.model import KoopmanNet, KoopmanPredictor, ModelConfig, variant_config
from ddk.model_config import resolve_coordinates
from ddk.normalise import Normalisation, in_curvature
from ddk.pose_readout import POSE_RULE, Rule, fit_velocity_scale, fit_weights, read_pose, switches
from ddk.windows import Batch, WindowSampler

Episode = tuple[np.ndarray, np.ndarray]  # states (T, m) physical, controls (T, n) physical


Fraction = Annotated[float, Strict(), Field(gt=0, le=1)]  # (0, 1]


@config(section="train")
class TrainConfig:
    """The `train:` section of params.yaml (defaults: the shipped params.yaml; the paper's values are noted)."""

    seed: NonNegativeInt = 0  # the seed of one run (the train stage runs each of `seeds`)
    seeds: tuple[NonNegativeInt, ...] = (0,)  # the train stage: one model per seed (pipeline.train.run_seeds)
    p: PositiveInt = 500  # steps of the multi-step losses (paper: 80 for the real SUV)
    batch_size: PositiveInt = 128  # paper: 256
    lr: PositiveFloat = 3e-3  # paper: 1e-4
    lr_decay: Fraction = 1.0  # exponential schedule: lr multiplied by this after every epoch (1 = constant)
    lr_schedule: Literal["exponential", "cosine"] = "cosine"  # exponential (per epoch, lr_decay) | cosine (per step, lr -> lr * lr_final)
    lr_final: Fraction = 0.01  # cosine: final lr as a fraction of lr
    loss_stride: PositiveInt = 20  # score the losses at every loss_stride-th step of p only (1 = every step, the paper)
    loss_head: Bool = True  # and at every step before the first loss_stride-th (the short horizons an MPC plans over)
    # model.pose auto: the kinematic pose's velocity scale (s_x, s_y) fitted on validation before its weights
    # (ddk.pose_readout.fit_velocity_scale): logged velocities that read off what moves the logged pose
    pose_scale: Bool = True
    epochs: PositiveInt = 150
    steps_per_epoch: PositiveInt = 50
    val_windows: PositiveInt = 1024
    patience: PositiveInt = 30  # epochs without a better validation loss before stopping (2x the default curve's longest wait, docs/tuning.md)
    min_delta: Annotated[float, Strict(), Field(ge=0, lt=1)] = 0.0  # "better": below the best by more than this fraction of it
    threads: NonNegativeInt = 1  # torch intra-op threads while training (0: leave torch's setting); make repro trains two at a time
    max_minutes: NonNegativeFloat = 0.0  # wall-clock cap on the training loop (0 = none; a capped run is not reproducible)
    grad_clip: NonNegativeFloat = 1.0  # max global gradient norm (0 = off)
    alpha_r: NonNegativeFloat = 50.0  # paper: 1
    alpha_l: NonNegativeFloat = 1.0
    alpha_mr: NonNegativeFloat = 1.0
    alpha_l2: NonNegativeFloat = 1e-6
    horizon_gamma: NonNegativeFloat = 1.5  # L_mr weight of scored step i ~ i^-gamma (0: the paper's plain sum)
    offsets: FrameOffsets = FrameOffsets()  # frame-origin offsets, uniform in [-d, d] (paper)
    vehicle_frame: Bool = True  # False: windows stay in the episodes' frame (systems without SE(2) symmetry)
    device: Literal["auto", "cpu", "cuda"] = "auto"
    physics_start_minutes: NonNegativeFloat = 0.0  # fewer training minutes: the state block starts at the fitted bicycle (0 = never)
    physics_steer_gain: NonNegativeFloat = 0.0  # with that start: also train on the bicycle driven with steer x this (0 = off)
    physics_weight: NonNegativeFloat = 0.0  # with that start: pull of the state block towards it (train.state_pull; 0 = a start only)
    # with less than members_below_minutes of training data, `ddk` is the mean of `members` trainings (seeds
    # seed + 1000 j; ddk.seed_mean): on little data a training's error is its seed's as much as the model's
    members: PositiveInt = 4
    members_below_minutes: NonNegativeFloat = 30.0

    def __post_init__(self) -> None:
        if not self.seeds or len(set(self.seeds)) != len(self.seeds):
            raise ConfigError(f"train.seeds: one or more distinct seeds needed, got {list(self.seeds)}")
        if self.p % self.loss_stride:
            raise ConfigError(f"train.loss_stride: must divide train.p={self.p}, got {self.loss_stride}")

    @property
    def head(self) -> int:
        """Steps scored one by one before the first stride-th (`ddk.koopman.scored_steps`)."""
        return self.loss_stride - 1 if self.loss_head else 0

    @property
    def weights(self) -> LossWeights:
        return LossWeights(self.alpha_r, self.alpha_l, self.alpha_mr, self.alpha_l2, self.horizon_gamma)


@dataclass
class TrainResult:
    predictor: KoopmanPredictor
    history: list[dict[str, float]] = field(default_factory=list)  # one row per epoch
    summary: dict = field(default_factory=dict)


def pick_device(name: str) -> torch.device:
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    return torch.device(name)


def to_tensors(batch: Batch, device: torch.device) -> tuple[torch.Tensor, torch.Tensor]:
    return torch.from_numpy(batch.states).to(device), torch.from_numpy(batch.controls).to(device)


def adam(params: Iterable[torch.nn.Parameter], lr: float) -> torch.optim.Adam:
    """The training's optimiser: Adam with its fused kernel (one pass over every parameter tensor
    instead of a dozen small ops per tensor; the same update up to float rounding, deterministic)."""
    return torch.optim.Adam(params, lr=lr, fused=True)


def train_step(
    net: KoopmanNet,
    opt: torch.optim.Optimizer,
    states: torch.Tensor,
    controls: torch.Tensor,
    weights: LossWeights,
    grad_clip: float = 0.0,
    stepwise: bool = False,
    stride: int = 1,
    head: int = 0,
    forward: torch.nn.Module | None = None,
    penalty: Callable[[], torch.Tensor] | None = None,
) -> tuple[float, dict[str, float]]:
    """One Adam step on one batch; `stepwise` swaps the closed-form rollout for the step-by-step one.

    `forward`: the module to run the batch through, when it wraps `net` (DistributedDataParallel,
    whose hooks average the gradients over ranks); the l2 term always reads `net`'s parameters.
    `penalty`: a term added to the loss (the pull of the state block towards its start, `state_pull`).
    """
    out = (forward or net)(states, controls, stepwise=stepwise, stride=stride, head=head)
    loss, terms = koopman_loss(out, net, weights)
    if penalty is not None:
        loss = loss + penalty()
    opt.zero_grad(set_to_none=True)
    loss.backward()
    if grad_clip > 0:
        torch.nn.utils.clip_grad_norm_(net.parameters(), grad_clip)
    opt.step()
    return float(loss.detach()), terms


def state_pull(net: KoopmanNet, start: tuple[np.ndarray, np.ndarray], weight: float) -> Callable[[], torch.Tensor]:
    """weight x |[A_m B_m] - [A_0 B_0]|_F^2 (normalised units) over the rows the start sets (its NaN
    rows are free): the state block held near where it started (the fitted bicycle), so that few
    windows move it only as far as they can tell."""
    both = np.concatenate(start, axis=1)
    rows = torch.as_tensor(np.flatnonzero(np.isfinite(both).all(axis=1)), device=net.B.device)
    ref = torch.as_tensor(both, dtype=torch.float32, device=net.B.device)[rows]

    def pull() -> torch.Tensor:
        A_m, B_m = net.subsystem()
        return weight * (torch.cat([A_m, B_m], dim=1)[rows] - ref).pow(2).sum()

    return pull


@torch.no_grad()
def evaluate(
    net: KoopmanNet, batch: Batch, weights: LossWeights, device: torch.device, chunk: int = 512, stride: int = 1, head: int = 0
) -> tuple[float, dict[str, float]]:
    """Loss on a fixed batch, computed in chunks, averaged per window."""
    net.eval()
    n = batch.states.shape[0]
    total, terms = 0.0, dict.fromkeys(TERMS, 0.0)
    for s in range(0, n, chunk):
        part = Batch(batch.states[s : s + chunk], batch.controls[s : s + chunk])
        loss, t = koopman_loss(net(*to_tensors(part, device), stride=stride, head=head), net, weights)
        k = part.states.shape[0] / n
        total += float(loss) * k
        for name in TERMS:
            terms[name] += t[name] * k
    net.train()
    return total, terms


def _late_gain(history: list[dict[str, float]], fraction: float = 0.2) -> float | None:
    """How much the best validation loss still fell over the last `fraction` of the epochs run, as a
    fraction of it (a flat curve gives ~0; the issue-11 check that a run converged in its budget)."""
    vals = [r["val_loss"] for r in history if math.isfinite(r["val_loss"])]
    if len(vals) < 5:
        return None
    cut = max(1, int(round(len(vals) * (1 - fraction))))
    before, end = min(vals[:cut]), min(vals)
    return round((before - end) / before, 6) if before > 0 else None


def train(
    model_cfg: ModelConfig,
    cfg: TrainConfig,
    train_episodes: Sequence[Episode],
    val_episodes: Sequence[Episode],
    normalisation: Normalisation,
    kind: str = "ddk",
    progress: Callable[[dict[str, float]], None] | None = None,
    state_start: tuple[np.ndarray, np.ndarray] | None = None,
) -> TrainResult:
    """Train a Koopman model of variant `kind`; returns the best-validation predictor and the curve.

    `progress`, if given, is called after every epoch with that epoch's row. `state_start` (A (m, m),
    B (m, n), normalised), if given, is where the coupled state block starts (`KoopmanNet.start_state_block`).
    """
    previous_det = torch.are_deterministic_algorithms_enabled()
    previous_threads = torch.get_num_threads()
    torch.use_deterministic_algorithms(True, warn_only=True)
    if cfg.threads:
        torch.set_num_threads(cfg.threads)
    device = local_device(pick_device(cfg.device))
    world = world_from_env(device)
    try:
        return _train(model_cfg, cfg, train_episodes, val_episodes, normalisation, kind, progress, device, world, state_start)
    finally:
        torch.use_deterministic_algorithms(previous_det)
        torch.set_num_threads(previous_threads)
        leave(world)


def validation_predictions(
    predictor: KoopmanPredictor, sampler: WindowSampler, count: int, rng: np.random.Generator, batch: int = 64
) -> tuple[np.ndarray, np.ndarray]:
    """`count` windows of `sampler` (validation): the predictions with the latent pose (W, p + 1, m) and
    the truth (W, p + 1, m), physical, in the windows' frame."""
    norm = predictor.normalisation
    win = sampler.fixed(count, rng)
    states = norm.denormalise_state(win.states.astype(np.float64))
    controls = norm.denormalise_control(win.controls.astype(np.float64))
    c = predictor.history
    latent = predictor.with_pose("latent")
    pred = np.concatenate([latent.predict(states[a : a + batch, :c], controls[a : a + batch]) for a in range(0, len(states), batch)])
    return pred, states[:, c - 1 :]


def choose_pose(
    predictor: KoopmanPredictor,
    sampler: WindowSampler,
    count: int,
    rng: np.random.Generator,
    batch: int = 64,
    rule: Rule = POSE_RULE,
    scale: bool = False,
) -> dict[str, Any]:
    """model.pose auto: the kinematic pose's weight at each horizon step (`ddk.pose_readout.fit_weights`
    by `rule`) on `count` windows of `sampler` (validation), and the position RMSE (x, y together,
    steps 1..p) of the kinematic, the latent and the per-step read-out. A model whose states are not
    DESIGN.md's six gets "latent" (there is no kinematics to integrate). `scale`: the kinematic pose's
    velocity scale fitted first (train.pose_scale)."""
    norm = predictor.normalisation
    if tuple(norm.state_names) != STATE:
        return {"chosen": "latent", "reason": f"states {list(norm.state_names)} are not {list(STATE)}"}
    pred, true = validation_predictions(predictor, sampler, count, rng, batch)
    return {**pick_pose(pred, true, rule, scale), "windows": len(pred), "horizon_steps": sampler.p}


def pick_pose(latent: np.ndarray, true: np.ndarray, rule: Rule = POSE_RULE, scale: bool = False) -> dict[str, Any]:
    """Predictions with the latent pose (W, H + 1, 6) and the truth (W, H + 1, 6), physical, in one
    frame: the per-step kinematic weights fitted on them ("chosen": "per_step", the weights under
    "kinematic_weight"), and the position RMSE (x, y together, steps 1..H) of the latent pose, the
    kinematic one (integrate_pose of the same predictions) and the per-step read-out. `scale`: the
    velocity scale of the kinematic pose fitted first ("velocity_scale"; `fit_velocity_scale`), the
    weights and the kinematic and per-step RMSE with it, and the kinematic one without it beside them
    ("kinematic_unscaled")."""
    s, why = None, None
    if scale:
        try:
            s = fit_velocity_scale(latent, true)
        except ValueError as exc:  # windows that cannot tell the scale (straight, no lateral velocity): the velocities as they are
            why = str(exc)
    weights = fit_weights(latent, true, rule, s)
    poses = [("latent", latent), ("kinematic", integrate_pose(latent, scale=s)), ("per_step", read_pose(latent, weights, s))]
    rmse = {}
    for pose, p in poses + ([("kinematic_unscaled", integrate_pose(latent))] if scale else []):
        rmse[pose] = float(np.sqrt(np.mean(np.sum((p[:, 1:, :2] - true[:, 1:, :2]) ** 2, axis=-1))))
    out = {"chosen": "per_step", "rule": rule, "position_rmse_m": rmse, "kinematic_weight": weights.tolist()}
    if s is not None:
        out["velocity_scale"] = s.tolist()
    elif why is not None:
        out["velocity_scale_not_fitted"] = why
    # a hard choice's switches are few; a blend's weight moves at every step, so it has none to list
    return out | ({"switch_steps": switches(weights)} if rule == "choose" else {})


def _train(
    model_cfg: ModelConfig,
    cfg: TrainConfig,
    train_episodes: Sequence[Episode],
    val_episodes: Sequence[Episode],
    normalisation: Normalisation,
    kind: str,
    progress: Callable[[dict[str, float]], None] | None,
    device: torch.device,
    world: World,
    state_start: tuple[np.ndarray, np.ndarray] | None = None,
) -> TrainResult:
    if world.active and cfg.max_minutes > 0:
        raise ConfigError("train.max_minutes must be 0 under distributed training (ranks would stop at different steps)")
    shard = world.shard(cfg.batch_size)
    torch.manual_seed(cfg.seed)
    rng = np.random.default_rng(cfg.seed)
    val_rng = np.random.default_rng([cfg.seed, 1])  # separate stream: the val set does not depend on training length

    # the variants keep the paper's pose, and no scale; nor has a latent pose an integral to scale (model.pose latent: none fitted)
    if cfg.pose_scale and kind == "ddk" and model_cfg.pose == "kinematic":
        raise ConfigError(
            "train.pose_scale: the scale is fitted with the per-step pose read-out, so it needs model.pose auto, not 'kinematic' "
            "(or set train.pose_scale: false)"
        )
    model_cfg = variant_config(model_cfg, kind)  # e.g. ddk_paper keeps the paper's dynamics and frame
    model_cfg, coordinates = resolve_coordinates(model_cfg, sum(len(s) for s, _ in train_episodes) * DT / 60)
    if model_cfg.coordinates == "curvature":  # the model's own normalisation (ddk.normalise.in_curvature), saved with it
        if state_start is not None:
            raise ValueError("a state block start (the bicycle's linearisation) is in velocities; model.coordinates curvature takes none")
        normalisation = in_curvature(normalisation, model_cfg.coordinate_speed, model_cfg.coordinate_vx_weight)
    # A model that predicts in the current state's vehicle frame (canonical_frame) is trained in it.
    offsets = FrameOffsets(dx=0.0, dy=0.0, dpsi_deg=0.0) if model_cfg.canonical_frame else cfg.offsets
    if model_cfg.canonical_frame and not cfg.vehicle_frame:
        raise ValueError("model.canonical_frame needs train.vehicle_frame: true")
    samplers = {
        name: WindowSampler(eps, model_cfg.c, cfg.p, normalisation, offsets, cfg.vehicle_frame)
        for name, eps in (("train", train_episodes), ("val", val_episodes))
    }
    val_batch = samplers["val"].fixed(cfg.val_windows, val_rng, cfg.loss_stride, cfg.head)
    net = KoopmanNet(model_cfg, kind)  # same seed: every rank starts from the same weights
    if state_start is not None:
        net.start_state_block(*state_start)
    net = net.to(device)
    penalty = state_pull(net, state_start, cfg.physics_weight) if state_start is not None and cfg.physics_weight > 0 else None
    forward = wrap(net, world, device)
    opt = adam(net.parameters(), cfg.lr)
    if cfg.lr_schedule == "cosine":
        total = cfg.epochs * cfg.steps_per_epoch
        lam = lambda k: cfg.lr_final + (1 - cfg.lr_final) * 0.5 * (1 + math.cos(math.pi * min(k, total) / total))  # noqa: E731
        step_schedule, schedule = torch.optim.lr_scheduler.LambdaLR(opt, lam), None
    else:
        step_schedule, schedule = None, torch.optim.lr_scheduler.ExponentialLR(opt, gamma=cfg.lr_decay)
    weights = cfg.weights

    history: list[dict[str, float]] = []
    best_val, best_state, best_epoch, bad_epochs = math.inf, copy.deepcopy(net.state_dict()), 0, 0
    stopped_by, steps = "epochs", 0
    t0 = time.monotonic()
    deadline = t0 + cfg.max_minutes * 60 if cfg.max_minutes > 0 else math.inf
    for epoch in range(1, cfg.epochs + 1):
        sums, n_steps = dict.fromkeys(("loss", *TERMS), 0.0), 0
        for _ in range(cfg.steps_per_epoch):
            # Every rank draws the same full batch and trains on its slice: N ranks take the steps one
            # process takes on the whole batch, so the result does not depend on the world size.
            full = samplers["train"].sample_scored(cfg.batch_size, rng, cfg.loss_stride, cfg.head)
            states, controls = to_tensors(Batch(full.states[shard], full.controls[shard]), device)
            loss, terms = train_step(
                net, opt, states, controls, weights, cfg.grad_clip, stride=cfg.loss_stride, head=cfg.head, forward=forward, penalty=penalty
            )
            loss, terms = world.mean(loss), {k: world.mean(v) for k, v in terms.items()}
            if step_schedule is not None:
                step_schedule.step()
            steps += 1
            n_steps += 1
            sums["loss"] += loss
            for k in TERMS:
                sums[k] += terms[k]
            if not math.isfinite(loss):
                stopped_by = "diverged"
                break
            if time.monotonic() > deadline:
                stopped_by = "max_minutes"
                break
        val_loss, val_terms = evaluate(net, val_batch, weights, device, stride=cfg.loss_stride, head=cfg.head)
        row = {"epoch": epoch, "lr": opt.param_groups[0]["lr"], "train_loss": sums["loss"] / n_steps, "val_loss": val_loss}
        if schedule is not None:
            schedule.step()
        row |= {f"train_{k}": sums[k] / n_steps for k in TERMS}
        row |= {f"val_{k}": v for k, v in val_terms.items()}
        row["seconds"] = time.monotonic() - t0
        # What a plain progress line needs: where the run is and an upper bound on what is left
        # (early stopping may end it sooner).
        row["epochs"] = cfg.epochs
        row["eta_s"] = row["seconds"] / epoch * (cfg.epochs - epoch)
        history.append(row)
        if progress is not None:
            progress(row)
        if math.isfinite(val_loss) and val_loss < best_val:
            # a new best is kept whatever its margin; only a real improvement resets the patience
            significant = not math.isfinite(best_val) or val_loss < best_val * (1 - cfg.min_delta)
            best_val, best_epoch = val_loss, epoch
            best_state = copy.deepcopy(net.state_dict())
            bad_epochs = 0 if significant else bad_epochs + 1
        else:
            bad_epochs += 1
        if stopped_by != "epochs":
            break
        if not math.isfinite(val_loss):
            stopped_by = "diverged"
            break
        if bad_epochs >= cfg.patience:
            stopped_by = "patience"
            break

    net.load_state_dict(best_state)
    pose_choice, pose_weights, pose_scale = None, None, None
    if model_cfg.pose == "auto":  # drawn after training, from its own stream: the weights do not depend on it
        pose_choice = choose_pose(
            KoopmanPredictor(copy.deepcopy(net).cpu(), normalisation),
            samplers["val"],
            cfg.val_windows,
            np.random.default_rng([cfg.seed, 2]),
            scale=cfg.pose_scale,
        )
        pose_weights = pose_choice.pop("kinematic_weight", None)  # into the model file's pose_readout, not the summary
        pose_scale = pose_choice.pop("velocity_scale", None)
        if pose_weights is None:
            net.cfg = dataclasses.replace(net.cfg, pose=pose_choice["chosen"])
    summary = {
        "late_gain": _late_gain(history),
        "kind": kind,
        "seed": cfg.seed,
        "epochs_run": len(history),
        "steps": steps,
        "best_epoch": best_epoch,
        "best_val_loss": best_val if math.isfinite(best_val) else None,
        "stopped_by": stopped_by,
        "seconds": round(time.monotonic() - t0, 3),
        "device": str(device),
        "world_size": world.size,
        "batch_per_rank": shard.stop - shard.start,
        "train_windows": samplers["train"].n_windows,
        "val_windows_used": int(val_batch.states.shape[0]),
        "episodes_too_short": {k: s.episodes_short for k, s in samplers.items()},
        "sequences_per_second": round(steps * cfg.batch_size / max(time.monotonic() - t0, 1e-9), 1),
    }
    summary["coordinates"] = coordinates  # model.coordinates and, for "auto", what it chose and why
    if pose_choice is not None:
        summary["pose"] = pose_choice
    return TrainResult(KoopmanPredictor(net.cpu(), normalisation, summary, pose_weights, pose_scale), history, summary)
