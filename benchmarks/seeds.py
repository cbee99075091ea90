"""The default DDK's figures over training seeds: every cell of its RMSE table as mean ± std over N seeds.

Trains the DDK of params.yaml (its model and train sections, the default budget, torch threads as
train.threads pins them) once per seed 0 .. N-1 through the train stage (`pipeline.train.run_train`
with train.seeds), scores all of them through the evaluate stage on the default split's stored windows,
and prints per horizon and channel the mean ± std (ddof 1) over the seeds, their min-max, and the first
seed's interval over the windows beside it (the two spreads are different things: a new seed, new windows).

    python benchmarks/seeds.py [--seeds 3] [--episodes data/episodes] [--params params.yaml] [--out DIR]
    python benchmarks/seeds.py --seeds 2 --budget 1 --steps-per-epoch 2     # a quick run that proves it works

The episodes come from `dvc repro episodes` (data/episodes). Same machine, same seed: the same weights
(tests/pipeline/test_train_stage.py), so the spread printed here is the seeds', not the machine's.
"""

from __future__ import annotations

import argparse
import dataclasses
import tempfile
import time
from pathlib import Path

from ddk.model import ModelConfig
from ddk.train import TrainConfig
from pipeline.artifacts.models import load_model, seed_dirs
from pipeline.channels import STATE
from pipeline.config import build_section, read_section
from pipeline.evaluate import EvaluateConfig, horizon_key, run_evaluate
from pipeline.train import run_train


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seeds", type=int, default=3, help="seeds 0 .. N-1 (default 3)")
    ap.add_argument("--episodes", type=Path, default=Path("data/episodes"))
    ap.add_argument("--params", type=Path, default=Path("params.yaml"))
    ap.add_argument("--budget", type=int, default=0, help="epochs (0: train.epochs, the default budget)")
    ap.add_argument("--steps-per-epoch", type=int, default=0, help="steps per epoch (0: train.steps_per_epoch)")
    ap.add_argument("--out", type=Path, default=None, help="keep the models and the evaluation here (default: a temporary folder)")
    a = ap.parse_args()
    if not (a.episodes / "manifest.json").is_file():
        raise SystemExit(f"error: {a.episodes}: no sealed episodes folder; run `dvc repro episodes` first")
    model_cfg = build_section(ModelConfig, a.params, "model")
    train_p = {k: v for k, v in read_section(a.params, "train").items() if k not in ("variants", "seed")}
    cfg = build_section(TrainConfig, a.params, "train", mapping=train_p)
    over: dict[str, object] = {"seeds": tuple(range(a.seeds)), "seed": 0}
    if a.budget:
        over["epochs"] = a.budget
    if a.steps_per_epoch:
        over["steps_per_epoch"] = a.steps_per_epoch
    cfg = dataclasses.replace(cfg, **over)  # type: ignore[arg-type]
    ev_cfg = dataclasses.replace(build_section(EvaluateConfig, a.params, "evaluate"), plots=False, subsystem=False, latent_pose=False)
    with tempfile.TemporaryDirectory() as tmp:
        root = a.out or Path(tmp)
        t0 = time.monotonic()
        run_train(a.episodes, root / "models" / "ddk", model_cfg, cfg, "ddk")
        train_s = time.monotonic() - t0
        main_dir = root / "models" / "ddk"
        seeds = {"ddk": {k: load_model(p) for k, p in seed_dirs(main_dir).items()}}
        metrics = run_evaluate(a.episodes, {"ddk": load_model(main_dir)}, root / "evaluate", ev_cfg, seeds=seeds if a.seeds > 1 else None)
    print(
        f"DDK over seeds {list(cfg.seeds)} ({cfg.epochs} epochs x {cfg.steps_per_epoch} steps, threads {cfg.threads}; "
        f"trained in {train_s:.0f} s), {ev_cfg.split} windows; cell: mean ± std over seeds (min-max) | seed {cfg.seeds[0]}'s "
        f"{ev_cfg.bootstrap.level:.0%} interval over windows"
    )
    for h in ev_cfg.horizons:
        key = horizon_key(h)
        for ch in STATE:
            c = metrics["ddk"][key][ch]
            spread = (
                f"{c['rmse_seed_mean']:.4g} ± {c['rmse_seed_std']:.2g} ({c['rmse_seed_min']:.4g}-{c['rmse_seed_max']:.4g})"
                if c.get("rmse_seed_mean") is not None
                else f"{c['rmse']:.4g} (one seed)"
            )
            window = f"[{c['rmse_lo']:.3g}, {c['rmse_hi']:.3g}]" if c.get("rmse_lo") is not None else "n/a"
            print(f"  {key:>4} {ch:8s} {spread:40s} | {window}")


if __name__ == "__main__":
    main()
