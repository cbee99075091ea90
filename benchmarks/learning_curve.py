"""Learning curve: test RMSE against minutes of training data, DDK (with and without the fitted
bicycle's start, train.physics_start_minutes) against the fitted bicycle itself.

For each `--minutes` N: the first N minutes of the train split of `--episodes` (episodes in their
stored order, the last one cut; a remainder shorter than one training window dropped), the
validation split whole, the stored test windows whole (the evaluate stage's scorer at
evaluate.horizons). On them: the physics baseline fitted with the car of `--physics` (its
config.json: steering ratio, axle distances, mass), DDK at the default budget of `--params`
without the start (`off`) and with it (`on`: the state block at that bicycle's linearisation, the
pull train.physics_weight). Printed: one row per N and model, x / y / yaw / vx RMSE at each horizon;
written: `--out` (JSON, every cell).

    OMP_NUM_THREADS=1 /tmp/lane python benchmarks/learning_curve.py --episodes /tmp/fresh2/data/episodes \\
        --physics /tmp/fresh2/models/physics --minutes 2 5 10 30 60 --out /tmp/curve.json

`--members N`: each point trains N seeds (`ddk.seed_mean.member_seeds`: the seed, then seed + 1000 j) and scores each
alone and their mean (what train.members makes of them below train.members_below_minutes).

A DDK training at the default budget takes ~5-10 min at one thread: 5 points x 2 starts ~1-2 h.
`--epochs N` trains a reduced budget (a different run: for a quick look only).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import time
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from ddk.channels import DT

ROOT = Path(__file__).resolve().parents[1]


def first_minutes(episodes: list[tuple[np.ndarray, np.ndarray]], minutes: float, min_len: int) -> list[tuple[np.ndarray, np.ndarray]]:
    """The first `minutes` of `episodes` in order; the last one cut, a remainder under `min_len` rows dropped."""
    left, out = int(round(minutes * 60 / DT)), []
    for s, u in episodes:
        take = min(len(s), left)
        if take >= min_len:
            out.append((s[:take], u[:take]))
        left -= take
        if left <= 0:
            break
    return out


def score(predictor: Any, ws: Any, horizons: list[int]) -> dict[str, Any]:
    from pipeline.evaluate import aggregate, score_windows

    errs = []
    for i in range(0, len(ws.ids), 64):
        sl = slice(i, i + 64)
        errs.append(score_windows(ws.true_states[sl], ws.controls[sl], ws.origins[sl], predictor, ws.history[sl]))
    return aggregate(np.concatenate(errs), horizons)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--episodes", type=Path, required=True)
    ap.add_argument("--physics", type=Path, required=True, help="a fitted physics model folder: its car (config) is used")
    ap.add_argument("--params", type=Path, default=ROOT / "params.yaml")
    ap.add_argument("--minutes", type=float, nargs="+", default=[2, 5, 10, 30, 60])
    ap.add_argument("--starts", nargs="+", choices=["off", "on"], default=["off", "on"])
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--epochs", type=int, default=0, help="a reduced budget (0: train.epochs)")
    ap.add_argument(
        "--members", type=int, default=1, help="train this many seeds per point (ddk.seed_mean.member_seeds) and score each and their mean"
    )
    ap.add_argument("--out", type=Path, default=None)
    a = ap.parse_args()

    from ddk.baselines import physics
    from ddk.model import ModelConfig
    from ddk.physics_prior import state_block
    from ddk.seed_mean import SeedMean, member_seeds
    from ddk.train import TrainConfig, train
    from pipeline.artifacts.episodes import EpisodesFolder
    from pipeline.evaluate import horizon_key, load_windows
    from pipeline.train import read_episodes

    P = yaml.safe_load(a.params.read_text())
    cfg = TrainConfig(**{k: v for k, v in P["train"].items() if k != "variants"})
    cfg = dataclasses.replace(cfg, threads=a.threads, **({"epochs": a.epochs} if a.epochs else {}))
    folder = EpisodesFolder(a.episodes)
    norm = folder.normalisation
    mc = ModelConfig(**{**P["model"], "m": norm.m, "n": norm.n})
    car = physics.PhysicsConfig(**json.loads((a.physics / "config.json").read_text())["config"])
    full, val = read_episodes(folder, "train"), read_episodes(folder, "val")
    horizons = [int(h) for h in P["evaluate"]["horizons"]]
    ws = load_windows(a.episodes, P["evaluate"].get("split", "test"), max(horizons), mc.c - 1)
    rows: list[dict[str, Any]] = []
    for minutes in a.minutes:
        eps = first_minutes(full, minutes, mc.c + cfg.p)
        got = sum(len(s) for s, _ in eps) * DT / 60
        bicycle = physics.fit(eps, car)
        models: dict[str, Any] = {"physics": (bicycle, None)}
        block = state_block(bicycle, norm)
        for start in a.starts:
            trained = []
            for j, seed in enumerate(member_seeds(cfg.seed, a.members)):
                t = time.monotonic()
                res = train(mc, dataclasses.replace(cfg, seed=seed), eps, val, norm, "ddk", state_start=(block.A, block.B) if start == "on" else None)
                name = f"ddk_start_{start}" + (f"_seed{seed}" if j else "")  # the first: the one training of the seed, as before
                models[name] = (res.predictor, {**res.summary, "wall_s": round(time.monotonic() - t, 1)})
                trained.append(res.predictor)
            if len(trained) > 1:  # what train.members makes of them (ddk.seed_mean)
                models[f"ddk_start_{start}_mean{len(trained)}"] = (SeedMean(trained), None)
        for name, (pred, summary) in models.items():
            cells = score(pred, ws, horizons)
            rows.append(
                {
                    "minutes": round(got, 3),
                    "model": name,
                    "cells": cells,
                    "training": summary and {k: summary.get(k) for k in ("epochs_run", "best_epoch", "stopped_by", "train_windows", "wall_s")},
                }
            )
            line = "  ".join(
                f"{horizon_key(h)} " + "/".join(f"{cells[horizon_key(h)][ch]['rmse']:.3g}" for ch in ("x", "y", "yaw", "vx")) for h in horizons
            )
            print(f"{got:6.2f} min {name:22s} x/y/yaw/vx  {line}", flush=True)
        if a.out:
            a.out.write_text(json.dumps({"episodes": str(a.episodes), "windows": len(ws.ids), "rows": rows}, indent=1))


if __name__ == "__main__":
    main()
