"""The default DDK's training: its step cost against a baseline commit's, its time, its test RMSE.

1. Step ratio. One process per tree (this one and `--baseline`, a commit exported with `git
   archive`), each holding the default DDK, its optimiser, schedule and window sampler on the
   default data's real batch shapes; the parent asks them for `--steps` training steps in turn,
   `--repeats` times, so that load from other processes hits both alike. Each step is what
   `ddk.train` runs in its loop: sample_scored, to_tensors, train_step, the lr schedule's step.
   Printed: each side's median ms/step and the ratio new / baseline (the median of the repeats'
   ratios; absolute times on a shared machine are noise, the ratio is the figure), and the
   losses of the first steps from the same seed on both sides (equal up to float rounding when
   the step's maths is unchanged).
2. Training (unless --no-train). `ddk.train.train` of the default DDK on the train/val splits,
   wall time and why it stopped, then its test RMSE (the evaluate stage's scorer on the stored
   test windows, at evaluate.horizons) against today's cells from `--today` (a metrics.json of
   a finished default run), each cell's ratio new / today. `--epochs N` trains a reduced budget
   (the cosine schedule then spans N epochs: a different run, for a quick look only).

    python benchmarks/train.py [--episodes data/episodes] [--today results/evaluate/metrics.json]
        [--baseline 14b54ac] [--steps 20] [--repeats 5] [--threads 0] [--no-train] [--epochs N]

`--threads 0` runs both at train.threads (the training's setting); 1 is steadier on a busy machine.
"""

from __future__ import annotations

import argparse
import dataclasses
import io
import json
import math
import os
import statistics
import subprocess
import sys
import tarfile
import tempfile
import time
from pathlib import Path
from typing import IO, Any

import numpy as np
import yaml

ROOT = Path(__file__).resolve().parents[1]
BASELINE = "14b54ac"  # the last commit before issue 24's training work (6:00 alone, 150/150 epochs)

# The step loop both trees run (their own ddk, imported from the tree given as PYTHONPATH): only
# names both commits have, the optimiser from `ddk.train.adam` where the tree has one.
CHILD = r"""
import dataclasses, json, math, sys, time
from pathlib import Path
import numpy as np, torch, yaml
import ddk.train as T
from ddk.model import KoopmanNet, ModelConfig
from ddk.windows import WindowSampler
from pipeline.artifacts.episodes import EpisodesFolder
from pipeline.train import read_episodes

params, episodes, threads = sys.argv[1], sys.argv[2], int(sys.argv[3])
P = yaml.safe_load(Path(params).read_text())
# Keys the tree's config does not know (a setting added after it) are left out, and named.
known = {f.name for f in dataclasses.fields(T.TrainConfig)}
cfg = T.TrainConfig(**{k: v for k, v in P["train"].items() if k in known})
dropped = sorted(set(P["train"]) - known - {"variants"})
torch.use_deterministic_algorithms(True, warn_only=True)
torch.set_num_threads(threads or cfg.threads or torch.get_num_threads())
folder = EpisodesFolder(Path(episodes))
norm = folder.normalisation
mknown = {f.name for f in dataclasses.fields(ModelConfig)}
mc = ModelConfig(**{**{k: v for k, v in P["model"].items() if k in mknown}, "m": norm.m, "n": norm.n})
dropped += [f"model.{k}" for k in sorted(set(P["model"]) - mknown)]
sampler = WindowSampler(read_episodes(folder, "train"), mc.c, cfg.p, norm, cfg.offsets, cfg.vehicle_frame)
torch.manual_seed(cfg.seed)
rng = np.random.default_rng(cfg.seed)
net = KoopmanNet(mc, "ddk")
opt = T.adam(net.parameters(), cfg.lr) if hasattr(T, "adam") else torch.optim.Adam(net.parameters(), lr=cfg.lr)
total = cfg.epochs * cfg.steps_per_epoch
sched = torch.optim.lr_scheduler.LambdaLR(opt, lambda k: cfg.lr_final + (1 - cfg.lr_final) * 0.5 * (1 + math.cos(math.pi * min(k, total) / total)))
dev = torch.device("cpu")

head = {"head": cfg.head} if getattr(cfg, "head", 0) else {}  # train.loss_head (a tree before it: none)

def step():
    b = sampler.sample_scored(cfg.batch_size, rng, cfg.loss_stride, **head)
    s, u = T.to_tensors(b, dev)
    loss, _ = T.train_step(net, opt, s, u, cfg.weights, cfg.grad_clip, stride=cfg.loss_stride, **head)
    sched.step()
    return loss

first = [step() for _ in range(5)]  # from the seed: the same batches and weights on both sides
print(json.dumps({"first_losses": first, "threads": torch.get_num_threads(), "dropped": dropped}), flush=True)
while line := sys.stdin.readline():
    times, losses = [], []
    for _ in range(int(line)):
        t = time.perf_counter()
        losses.append(step())
        times.append(time.perf_counter() - t)
    print(json.dumps({"times": times, "losses": losses}), flush=True)
"""


def export_tree(ref: str, into: Path) -> Path:
    """The repository at `ref` as plain files under `into` (git archive; the work tree is not touched)."""
    data = subprocess.run(["git", "-C", str(ROOT), "archive", ref], check=True, capture_output=True).stdout
    with tarfile.open(fileobj=io.BytesIO(data)) as tar:
        tar.extractall(into, filter="data")
    return into


def start_child(tree: Path, params: Path, episodes: Path, threads: int) -> tuple[subprocess.Popen[str], dict[str, Any]]:
    env = {**os.environ, "PYTHONPATH": str(tree)}
    proc = subprocess.Popen(
        [sys.executable, "-c", CHILD, str(params), str(episodes), str(threads)],
        cwd=tree,
        env=env,
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        text=True,
    )
    return proc, json.loads(_line(proc.stdout))


def _line(stream: IO[str] | None) -> str:
    assert stream is not None
    line = stream.readline()
    if not line:
        raise RuntimeError("a step process ended early (its error is above)")
    return line


def run_steps(proc: subprocess.Popen[str], n: int) -> tuple[list[float], list[float]]:
    """n more training steps: their times and losses."""
    assert proc.stdin is not None
    proc.stdin.write(f"{n}\n")
    proc.stdin.flush()
    got = json.loads(_line(proc.stdout))
    return [float(t) for t in got["times"]], [float(x) for x in got["losses"]]


def step_ratio(a: argparse.Namespace, params: Path, episodes: Path) -> None:
    with tempfile.TemporaryDirectory(prefix="ddk-baseline-") as tmp:
        base_tree = export_tree(a.baseline, Path(tmp))
        # The baseline runs with this tree's params (same shapes and settings on both sides).
        procs = {}
        for name, tree in (("baseline", base_tree), ("new", ROOT)):
            procs[name] = start_child(tree, params, episodes, a.threads)
        try:
            meds: dict[str, list[float]] = {"baseline": [], "new": []}
            losses: dict[str, list[float]] = {"baseline": [], "new": []}
            for _ in range(a.repeats):
                for name, (proc, _) in procs.items():
                    times, ls = run_steps(proc, a.steps)
                    meds[name].append(statistics.median(times) * 1e3)
                    losses[name] += ls
        finally:
            for proc, _ in procs.values():
                assert proc.stdin is not None
                proc.stdin.close()
                proc.wait()
    ratios = [n / b for n, b in zip(meds["new"], meds["baseline"])]
    for name, (_, info) in procs.items():
        if info["dropped"]:
            print(f"  {name}: settings its config does not have, left out: {', '.join(info['dropped'])}")
    threads = procs["new"][1]["threads"]
    print(f"step: {a.steps} steps x {a.repeats} repeats, interleaved, torch threads {threads}, default batch shapes from {episodes}")
    for name in meds:
        print(f"  {name:8s} ({a.baseline if name == 'baseline' else 'this tree'}): median {statistics.median(meds[name]):7.1f} ms/step")
    print(f"  ratio new / baseline: {statistics.median(ratios):.3f} (repeats: {', '.join(f'{r:.3f}' for r in ratios)})")
    fb, fn = procs["baseline"][1]["first_losses"], procs["new"][1]["first_losses"]
    rel = max(abs(x - y) / abs(x) for x, y in zip(fb, fn))
    # Both sides train on the same batches from the same seed: float rounding (the fused optimiser,
    # the ELU slope from its output) lets the trajectories drift apart, but not their level.
    tail = max(1, len(losses["new"]) // 4)
    lb, ln = statistics.mean(losses["baseline"][-tail:]), statistics.mean(losses["new"][-tail:])
    print(f"  mean loss of the last {tail} of {len(losses['new']) + 5} steps: baseline {lb:.4g}, new {ln:.4g} (ratio {ln / lb:.3f})")
    print(f"  first 5 losses, seed 0: baseline {[round(x, 4) for x in fb]}, new {[round(x, 4) for x in fn]}; max relative difference {rel:.1e}")


def train_and_score(a: argparse.Namespace, P: dict[str, Any], episodes: Path) -> None:
    from ddk.model import ModelConfig
    from ddk.train import TrainConfig, train
    from pipeline.artifacts.episodes import EpisodesFolder
    from pipeline.evaluate import aggregate, horizon_key, load_windows, score_windows
    from pipeline.train import read_episodes

    cfg = TrainConfig(**{k: v for k, v in P["train"].items() if k != "variants"})
    if a.epochs:
        cfg = dataclasses.replace(cfg, epochs=a.epochs)
    folder = EpisodesFolder(episodes)
    norm = folder.normalisation
    mc = ModelConfig(**{**P["model"], "m": norm.m, "n": norm.n})
    splits = {s: read_episodes(folder, s) for s in ("train", "val")}
    t = time.monotonic()
    res = train(mc, cfg, splits["train"], splits["val"], norm, "ddk")
    wall = time.monotonic() - t
    s = res.summary
    print(
        f"train ddk: {s['epochs_run']}/{cfg.epochs} epochs, stopped by {s['stopped_by']}, best epoch {s['best_epoch']}, "
        f"{wall:.0f} s = {int(wall // 60)}:{int(wall % 60):02d} (goal <= 5:00 alone; this machine's load counts in it)"
    )
    horizons = [int(h) for h in P["evaluate"]["horizons"]]
    ws = load_windows(episodes, P["evaluate"].get("split", "test"), max(horizons), mc.c - 1)
    errs = []
    for i in range(0, len(ws.ids), 64):
        sl = slice(i, i + 64)
        errs.append(score_windows(ws.true_states[sl], ws.controls[sl], ws.origins[sl], res.predictor, ws.history[sl]))
    new = aggregate(np.concatenate(errs), horizons)
    today = json.loads(Path(a.today).read_text())["ddk"] if a.today and Path(a.today).is_file() else None
    print(
        f"test RMSE (mean over {len(ws.ids)} windows of the per-window RMSE), new"
        + (f" against today's ({a.today})" if today else " (no --today file)")
    )
    worst = 0.0
    for h in horizons:
        key = horizon_key(h)
        cells = []
        for ch, v in new[key].items():
            r = v["rmse"]
            if today is None or r is None:
                cells.append(f"{ch} {r:.4g}" if r is not None else f"{ch} null")
                continue
            old = today[key][ch]["rmse"]
            worst = max(worst, r / old if math.isfinite(r) else math.inf)
            cells.append(f"{ch} {r:.4g}/{old:.4g} ({r / old:.2f})")
        print(f"  {key}: " + ", ".join(cells))
    if today is not None:
        print(f"  worst cell new / today: {worst:.2f}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--episodes", default="data/episodes", help="episodes folder (the default run's)")
    ap.add_argument("--today", default="results/evaluate/metrics.json", help="metrics.json of today's default run (its ddk cells)")
    ap.add_argument("--params", default="params.yaml")
    ap.add_argument("--baseline", default=BASELINE, help="commit whose step is the baseline")
    ap.add_argument("--steps", type=int, default=20)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--threads", type=int, default=0, help="torch threads (0: train.threads)")
    ap.add_argument("--no-train", action="store_true", help="the step ratio only")
    ap.add_argument("--no-steps", action="store_true", help="the training only")
    ap.add_argument("--epochs", type=int, default=0, help="train this many epochs instead of train.epochs (a reduced budget)")
    a = ap.parse_args()
    params, episodes = Path(a.params).resolve(), Path(a.episodes).resolve()
    P = yaml.safe_load(params.read_text())
    if not a.no_steps:
        step_ratio(a, params, episodes)
    if not a.no_train:
        train_and_score(a, P, episodes)


if __name__ == "__main__":
    main()
