"""Training step time: the step before issue 11 against the current one, same batches, same run.

  before   the default before issue 11: full (B, p + 1, m) windows from `WindowSampler.sample`, the
           full-window forward (every state row moved, normalised and copied; the decoder called
           twice), the paper's decoder, batch 256, 100 x 50 steps
  paper    the current sampler and forward (`WindowSampler.sample_scored`: only the p / loss_stride
           + 1 scored state rows gathered, moved and normalised; one decoder call for both halves)
           with the paper's decoder at the current batch: what the data path alone gains
  round1   the issue-11 round-1 default: the current path with the paper's block-diagonal A over
           the whole latent (model.state_dynamics: diagonal) in the frame as given (canonical_frame
           off); printed when params.yaml's model differs from it
  now      the current default (params.yaml): that path with the configured read-out, operator and batch

Each line times sampling + forward + backward + Adam step, median over the steps, repeats
interleaved so that load from other processes hits both alike. The projection multiplies the
median by the default run's steps and adds its validation passes (measured too).

    python benchmarks/train.py [--steps 20] [--episodes data/episodes] [--params params.yaml] [--threads 2]

Without --episodes the windows come from a synthetic random walk of the right shape (timing only).
"""

from __future__ import annotations

import argparse
import dataclasses
import time
from pathlib import Path
from typing import Any

import numpy as np
import torch
import yaml

from ddk.channels import DT, STATE
from ddk.model import KoopmanNet, ModelConfig
from ddk.normalise import Normalisation
from ddk.train import TrainConfig, evaluate, pick_device, to_tensors, train_step
from ddk.windows import WindowSampler


def episodes_and_norm(path: str | None) -> tuple[list, Normalisation]:
    if path:
        from pipeline.artifacts.episodes import EpisodesFolder
        from pipeline.train import read_episodes

        folder = EpisodesFolder(Path(path))
        return read_episodes(folder, "train"), folder.normalisation
    rng = np.random.default_rng(0)
    eps = []
    for _ in range(6):
        T = 6000
        v = 10 + np.cumsum(rng.normal(0, 0.05, T))
        yaw = np.cumsum(rng.normal(0, 0.002, T))
        x, y = np.cumsum(v * np.cos(yaw) * DT), np.cumsum(v * np.sin(yaw) * DT)
        s = np.column_stack([x, y, yaw, v, rng.normal(0, 0.1, T), np.gradient(yaw) / DT])
        eps.append((s, rng.uniform(-1, 1, (T, 2))))
    norm = Normalisation(STATE, ("steer", "pedal"), np.zeros(6), np.array([23, 23, 1, 7, 1, 0.3]), np.zeros(2), np.ones(2))
    return eps, norm


BEFORE: dict[str, Any] = {"batch_size": 256, "epochs": 100, "steps_per_epoch": 50}  # the issue-3 default
ROUND1_MODEL: dict[str, Any] = {"state_dynamics": "diagonal", "canonical_frame": False}  # the paper's operator, the frame as given


def step_ms(how: str, model_cfg: ModelConfig, cfg: TrainConfig, sampler: WindowSampler, steps: int, device: torch.device) -> float:
    torch.manual_seed(cfg.seed)
    mc = dataclasses.replace(model_cfg, readout="paper") if how in ("before", "paper") else model_cfg
    if how in ("before", "paper", "round1"):
        mc = dataclasses.replace(mc, **ROUND1_MODEL)
    if how == "before":
        cfg = dataclasses.replace(cfg, **BEFORE)
    net = KoopmanNet(mc, "ddk").to(device)
    opt = torch.optim.Adam(net.parameters(), lr=cfg.lr)
    rng = np.random.default_rng(cfg.seed)
    times = []
    for i in range(steps + 2):  # two warm-up steps
        t = time.perf_counter()
        batch = sampler.sample(cfg.batch_size, rng) if how == "before" else sampler.sample_scored(cfg.batch_size, rng, cfg.loss_stride)
        states, controls = to_tensors(batch, device)
        train_step(net, opt, states, controls, cfg.weights, cfg.grad_clip, stride=cfg.loss_stride)
        if device.type == "cuda":
            torch.cuda.synchronize()
        if i >= 2:
            times.append(time.perf_counter() - t)
    return float(np.median(times)) * 1e3


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--steps", type=int, default=20)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--episodes", help="episodes folder (train split); default: synthetic windows")
    ap.add_argument("--params", default="params.yaml")
    ap.add_argument("--threads", type=int, default=0, help="torch threads (0: train.threads, else torch's default)")
    ap.add_argument("--device", default="cpu")
    a = ap.parse_args()
    P = yaml.safe_load(Path(a.params).read_text())
    train_p = {k: v for k, v in P["train"].items() if k != "variants"}
    cfg = TrainConfig(**train_p)
    threads = a.threads or cfg.threads
    if threads:
        torch.set_num_threads(threads)
    eps, norm = episodes_and_norm(a.episodes)
    model_cfg = ModelConfig(**{**P["model"], "m": norm.m, "n": norm.n})
    device = pick_device(a.device)
    sampler = WindowSampler(eps, model_cfg.c, cfg.p, norm, cfg.offsets, cfg.vehicle_frame)
    res: dict[str, list[float]] = {"before": [], "paper": [], "now": []}
    if any(getattr(model_cfg, k) != v for k, v in ROUND1_MODEL.items()):
        res = {"before": [], "paper": [], "round1": [], "now": []}
    for _ in range(a.repeats):
        for how in res:
            res[how].append(step_ms(how, model_cfg, cfg, sampler, a.steps, device))
    best = {how: min(v) for how, v in res.items()}
    before, paper, now = best["before"], best["paper"], best["now"]
    # the validation pass of every epoch, as training runs it
    val = sampler.fixed(cfg.val_windows, np.random.default_rng(1), cfg.loss_stride)
    net = KoopmanNet(model_cfg, "ddk").to(device)
    t = time.perf_counter()
    evaluate(net, val, cfg.weights, device, stride=cfg.loss_stride)
    val_s = time.perf_counter() - t
    print(
        f"device {device}, threads {torch.get_num_threads()}, K={model_cfg.K}, p={cfg.p}, loss_stride {cfg.loss_stride}, "
        f"batch {cfg.batch_size}, read-out {model_cfg.readout}, {a.steps} steps x {a.repeats} repeats (best median)"
    )
    print(f"  before (full windows, paper decoder, batch 256): {before:7.1f} ms/step")
    print(f"  paper  (scored rows, paper decoder, batch {cfg.batch_size}): {paper:7.1f} ms/step")
    if "round1" in best:
        print(f"  round1 (scored rows, {model_cfg.readout}, diagonal A, batch {cfg.batch_size}):  {best['round1']:7.1f} ms/step")
    dyn = f", {model_cfg.state_dynamics} A" + (", canonical frame" if model_cfg.canonical_frame else "")
    print(f"  now    (scored rows, {model_cfg.readout}{dyn}, batch {cfg.batch_size}):  {now:7.1f} ms/step")
    print(f"  validation pass ({cfg.val_windows} windows): {val_s * 1e3:.0f} ms per epoch")
    runs = {"before": (before, BEFORE["epochs"], BEFORE["steps_per_epoch"]), "now": (now, cfg.epochs, cfg.steps_per_epoch)}
    if "round1" in best:
        runs = {"before": runs["before"], "round1": (best["round1"], cfg.epochs, cfg.steps_per_epoch), "now": runs["now"]}
    proj = {name: epochs * spe * ms / 1e3 + epochs * val_s for name, (ms, epochs, spe) in runs.items()}
    for name, (_ms, epochs, spe) in runs.items():
        print(f"  default run {name:6s} ({epochs} epochs x {spe} steps) projected: {proj[name]:6.0f} s = {proj[name] / 60:.1f} min")
    if "round1" in proj:
        print(f"  ratio now/round1 (whole run): {proj['now'] / proj['round1']:.2f}x")
    print(f"  ratio before/now (whole run): {proj['before'] / proj['now']:.2f}x; goal <= 5 min: {'met' if proj['now'] <= 300 else 'NOT met'}")


if __name__ == "__main__":
    main()
