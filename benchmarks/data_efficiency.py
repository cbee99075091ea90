"""The README's worked example ("Your own car") by hand: DDK against the fitted bicycle on little data.

1. `prepare DIR`: the README's lines verbatim (`ddk demo-car`, `ddk profile init`, the `sed` on
   brake_full, `ddk profile check`, `ddk init ... --split pinned --train lap_a --val lap_a --test
   lap_b --min-speed 1.0`), then the stages the comparison needs, by hand rather than `dvc repro`
   (no comparison nets, no track): `ddk ingest`, `ddk episodes`, `ddk baseline physics`,
   `ddk baseline constant_velocity`. The project's params.yaml scores only ddk, physics and
   constant_velocity and trains on one torch thread (train.threads: 1); the budget is the default.
2. `try DIR TAG [--set section.key=VALUE ...]`: one DDK training at the default budget (plus the
   overrides) in DIR/tries/TAG (its own params.yaml, the prepared data and baselines linked in),
   then `ddk evaluate`; prints DDK's cells against the bicycle's with each cell's interval over the
   test windows (results/evaluate/metrics.json's `ci`), and DDK's train/val losses.
3. `show DIR TAG`: the same table for a finished try; `decompose DIR TAG`: where its error sits
   (`decompose`'s docstring).

    python benchmarks/data_efficiency.py prepare /tmp/eff
    OMP_NUM_THREADS=1 /tmp/lane python benchmarks/data_efficiency.py try /tmp/eff base
    OMP_NUM_THREADS=1 /tmp/lane python benchmarks/data_efficiency.py try /tmp/eff phys --set train.physics_start_minutes=10

A verdict per cell from evaluate's paired ratio DDK / bicycle over the test windows (ratios.json, the
interval the report's findings use): `win` (ratio <= 1), `tie` (above 1, its interval reaching 1: not
distinguishable), `LOSS` (the whole interval above 1).
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path
from typing import Any

import yaml

ROOT = Path(__file__).resolve().parents[1]
README_LINES = [
    "ddk demo-car --out mycar",
    "ddk profile init --csv mycar/lap_a.csv --vehicle mass=1350 --vehicle lf=1.02 --vehicle lr=1.58 "
    "--vehicle steer_range=0.6 --out mycar/profile.yaml",
    "sed -i 's/brake_full: [0-9.]*/brake_full: 9000.0/' mycar/profile.yaml",
    "ddk profile check mycar/profile.yaml mycar/lap_a.csv",
    "ddk init --logs mycar --profile mycar/profile.yaml --split pinned --train lap_a --val lap_a --test lap_b --min-speed 1.0",
]
STAGES = [
    "ddk ingest --logs mycar --profile mycar/profile.yaml --out data/ingested --params params.yaml",
    "ddk episodes --ingested data/ingested --out data/episodes --params params.yaml",
    "ddk baseline physics --episodes data/episodes --out models/physics --profile mycar/profile.yaml --params params.yaml",
    "ddk baseline constant_velocity --episodes data/episodes --out models/constant_velocity --profile mycar/profile.yaml --params params.yaml",
]
SCORED = {"models": {"koopman": ["ddk"], "baselines": ["physics", "constant_velocity"]}}


def sh(cmd: str, cwd: Path) -> None:
    env = {**os.environ, "PYTHONPATH": str(ROOT), "DVC_NO_ANALYTICS": "1"}
    print(f"$ {cmd}", flush=True)
    subprocess.run(cmd, shell=True, cwd=cwd, env=env, check=True)


def set_key(P: dict[str, Any], dotted: str, value: str) -> None:
    *path, last = dotted.split(".")
    node = P
    for k in path:
        node = node[k]
    node[last] = yaml.safe_load(value)


def prepare(d: Path) -> None:
    if d.exists():
        shutil.rmtree(d)
    d.mkdir(parents=True)
    shutil.copy(ROOT / "params.yaml", d / "params.yaml")
    for line in README_LINES:
        sh(line, d)
    P = yaml.safe_load((d / "params.yaml").read_text())
    P["models"] = SCORED["models"]
    P["train"]["threads"] = 1
    (d / "params.yaml").write_text(yaml.safe_dump(P, sort_keys=False))
    for line in STAGES:
        sh(line, d)


def run_try(d: Path, tag: str, sets: list[str]) -> None:
    t = d / "tries" / tag
    if t.exists():
        shutil.rmtree(t)
    (t / "models").mkdir(parents=True)
    for name in ("mycar", "data"):
        (t / name).symlink_to(d / name)
    for name in ("physics", "constant_velocity"):
        (t / "models" / name).symlink_to(d / "models" / name)
    P = yaml.safe_load((d / "params.yaml").read_text())
    for s in sets:
        key, _, value = s.partition("=")
        set_key(P, key, value)
    (t / "params.yaml").write_text(yaml.safe_dump(P, sort_keys=False))
    sh(
        "ddk train --variant ddk --episodes data/episodes --out models/ddk --curve results/train/ddk.csv --params params.yaml --physics models/physics",
        t,
    )
    sh("ddk evaluate --episodes data/episodes --models models --out results/evaluate --params params.yaml", t)
    show(d, tag)


def verdict(r: dict[str, float]) -> str:
    """DDK / bicycle paired ratio over the test windows (ratios.json) -> win | tie | LOSS (module doc)."""
    if r["ratio"] <= 1:
        return "win"
    return "tie" if r["lo"] <= 1 else "LOSS"


def show(d: Path, tag: str) -> None:
    t = d / "tries" / tag
    M = json.loads((t / "results/evaluate/metrics.json").read_text())
    R = json.loads((t / "results/evaluate/ratios.json").read_text())["ratios"]
    tr = json.loads((t / "models/ddk/config.json").read_text()).get("training", {})
    curve = (t / "results/train/ddk.csv").read_text().splitlines()
    head = curve[0].split(",")
    best = next(r.split(",") for r in curve[1:] if int(r.split(",")[head.index("epoch")]) == tr["best_epoch"])
    at_best = {k: float(best[head.index(k)]) for k in ("train_loss", "val_loss")}
    keep = ("epochs_run", "stopped_by", "best_epoch", "train_minutes", "train_windows")
    print(f"try {tag}: {json.dumps({k: tr.get(k) for k in keep})}, at the best epoch {json.dumps(at_best)}")
    print(f"  physics_start: {json.dumps(tr.get('physics_start'))}")
    losses = 0
    for key in M["ddk"]:
        cells = []
        for ch, v in M["ddk"][key].items():
            r = R[key][ch]["ddk"]["physics"]
            w = verdict(r)
            losses += w == "LOSS"
            cells.append(f"{ch} {v['rmse']:.3g}/{M['physics'][key][ch]['rmse']:.3g} [{r['lo']:.2f},{r['hi']:.2f}] {w}")
        print(f"  {key} ddk/bicycle [ratio interval]: " + ", ".join(cells))
    print(f"  cells DDK loses (paired interval above 1): {losses}")


def decompose(d: Path, tag: str) -> None:
    """Where a try's DDK error sits (test windows, every channel, 2 / 4 / 10 s): the model as evaluated,
    its kinematic pose, the model with its read-out's network and modes zeroed (the state part of the
    latent alone), and the state block replaced by the bicycle's linearised velocity rows (no coupling,
    no read-out), against the non-linear bicycle."""
    import copy

    import numpy as np
    import torch

    from ddk.baselines.physics import load as load_physics
    from ddk.model import load
    from ddk.physics_prior import state_block
    from pipeline.evaluate import aggregate, load_windows, score_windows

    torch.set_num_threads(1)
    p = load(d / "tries" / tag / "models/ddk")
    bike = load_physics(d / "models/physics")
    block = state_block(bike, p.normalisation)
    ws = load_windows(d / "data/episodes", "test", 500, 0)

    def cells(pred: Any) -> str:
        sl = [slice(i, i + 64) for i in range(0, len(ws.ids), 64)]
        e = np.concatenate([score_windows(ws.true_states[s], ws.controls[s], ws.origins[s], pred, ws.history[s]) for s in sl])
        a = aggregate(e, [100, 200, 500])
        return "  ".join(f"{k} " + "/".join(f"{a[k][c]['rmse']:.3g}" for c in ("x", "y", "yaw", "vx", "vy", "yaw_rate")) for k in a)

    def no_readout(pr: Any) -> Any:
        q = copy.deepcopy(pr)
        with torch.no_grad():
            for prm in q.net.decoder.parameters():
                prm.zero_()
            if hasattr(q.net, "modes"):
                q.net.modes.zero_()
        return q

    lin = no_readout(p)
    with torch.no_grad():
        op, v = lin.net.operator, slice(3, 6)
        op.E.zero_()
        op.D[v] = torch.as_tensor((block.A[v] - np.eye(6)[v]) / op.rate, dtype=op.D.dtype)
        lin.net.B[v] = torch.as_tensor(block.B[v], dtype=lin.net.B.dtype)
    print("x/y/yaw/vx/vy/yaw_rate RMSE on the test windows")
    for name, pred in (
        ("bicycle", bike),
        ("ddk", p),
        ("ddk, kinematic pose", p.with_pose("kinematic")),
        ("ddk, no read-out correction", no_readout(p).with_pose("kinematic")),
        ("linearised bicycle alone", lin.with_pose("kinematic")),
    ):
        print(f"  {name:28s} {cells(pred)}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("action", choices=["prepare", "try", "show", "decompose"])
    ap.add_argument("dir", type=Path)
    ap.add_argument("tag", nargs="?", default="base")
    ap.add_argument("--set", action="append", default=[], help="section.key=VALUE (YAML) in the try's params.yaml")
    a = ap.parse_args()
    d = a.dir.resolve()
    if a.action == "prepare":
        prepare(d)
    elif a.action == "try":
        run_try(d, a.tag, a.set)
    elif a.action == "show":
        show(d, a.tag)
    else:
        decompose(d, a.tag)
    sys.stdout.flush()


if __name__ == "__main__":
    main()
