"""Test RMSE of a trained Koopman model's pose read-outs: kinematic, latent, and the per-step ones
fitted on validation (ddk.pose_readout, rules choose and blend), at the evaluate stage's horizons.

No training: the model's network is read once, the weights are fitted on the validation windows
model.pose auto draws (train.val_windows, seed [train seed, 2]), and each read-out is scored on
the stored test windows exactly as the evaluate stage scores them.

    python benchmarks/pose_readout.py --model models/ddk --episodes data/episodes
"""

from __future__ import annotations

import argparse
import copy
import dataclasses
from pathlib import Path

import numpy as np
import torch

from ddk.model import KoopmanPredictor, load
from ddk.pose_readout import RULES, fit_weights, readout_at, switches
from ddk.train import TrainConfig, validation_predictions
from ddk.windows import WindowSampler
from pipeline.artifacts.episodes import EpisodesFolder
from pipeline.evaluate import load_windows, resample_counts, resampled_means, score_windows
from pipeline.train import read_episodes


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--model", type=Path, required=True)
    ap.add_argument("--episodes", type=Path, required=True)
    ap.add_argument("--horizons", type=int, nargs="+", default=[100, 200, 500])
    args = ap.parse_args()
    torch.set_num_threads(1)
    base = load(args.model)
    cfg = TrainConfig()
    seed = int(base.training.get("seed", 0))
    ep = EpisodesFolder(args.episodes)
    sampler = WindowSampler(read_episodes(ep, "val"), base.history, cfg.p, ep.normalisation, cfg.offsets, cfg.vehicle_frame)
    pred, true = validation_predictions(base, sampler, cfg.val_windows, np.random.default_rng([seed, 2]))
    auto = copy.deepcopy(base.net)
    auto.cfg = dataclasses.replace(auto.cfg, pose="auto")
    views: dict[str, KoopmanPredictor] = {"kinematic": base.with_pose("kinematic"), "latent": base.with_pose("latent")}
    fitted = {}
    for rule in RULES:
        w = fitted[rule] = fit_weights(pred, true, rule)
        views[f"per_step_{rule}"] = KoopmanPredictor(auto, base.normalisation, base.training, w)
    hmax = max(args.horizons)
    ws = load_windows(ep, "test", hmax, base.history - 1)
    out: dict[str, dict[str, dict[str, float]]] = {}
    pos: dict[str, dict[int, np.ndarray]] = {}  # per-window position RMSE (x, y together) at each horizon
    for name, p in views.items():
        err = np.concatenate(
            [
                score_windows(ws.true_states[a : a + 64], ws.controls[a : a + 64], ws.origins[a : a + 64], p, ws.history[a : a + 64])
                for a in range(0, len(ws.ids), 64)
            ]
        )
        # the evaluate stage's rmse: per-window RMSE over steps 1..h, averaged over windows
        out[name] = {
            f"{h * 0.02:g}s": {ch: float(np.mean(np.sqrt(np.mean(err[:, 1 : h + 1, j] ** 2, axis=1)))) for j, ch in enumerate(("x", "y", "yaw"))}
            for h in args.horizons
        }
        pos[name] = {h: np.sqrt(np.mean(np.sum(err[:, 1 : h + 1, :2] ** 2, axis=-1), axis=1)) for h in args.horizons}
    print(f"test windows {len(ws.ids)}; validation windows {len(pred)}")
    print("| read-out | " + " | ".join(f"{h * 0.02:g} s x / y / yaw" for h in args.horizons) + " |")
    for name, by_h in out.items():
        print(f"| {name} | " + " | ".join(f"{c['x']:.4g} / {c['y']:.4g} / {c['yaw']:.4g}" for c in by_h.values()) + " |")
    for rule, w in fitted.items():
        at = ", ".join(f"{h * 0.02:g} s {readout_at(w, h)}" for h in args.horizons)
        sw = f"switches at steps {switches(w)}" if rule == "choose" else f"weight {w[1:].min():.3f} to {w[1:].max():.3f}"
        print(f"{rule}: {at}; {sw}")
    # the per-step read-outs against the kinematic one on the same windows: ratio of mean position RMSE, 95 %
    # interval over 2000 window resamples (as the evaluate stage's intervals, unit = window)
    counts = resample_counts(len(ws.ids), 2000, np.random.default_rng(0))
    for name in (n for n in views if n.startswith("per_step")):
        cells = []
        for h in args.horizons:
            ratio = resampled_means(pos[name][h], counts) / resampled_means(pos["kinematic"][h], counts)
            lo, hi = np.percentile(ratio, [2.5, 97.5])
            cells.append(f"{h * 0.02:g} s {pos[name][h].mean() / pos['kinematic'][h].mean():.4f} [{lo:.4f}, {hi:.4f}]")
        print(f"{name} / kinematic, position RMSE: " + ", ".join(cells))


if __name__ == "__main__":
    main()
