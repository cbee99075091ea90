"""DDK in curvature coordinates, by hand, on the worked example's prepared data (docs/2026-12-24-curvature.md).

The model's velocity channels vy and yaw_rate replaced by beta = vy / max(vx, v0) and kappa = yaw_rate / max(vx, v0)
(v0 = 1 m/s), nothing in ddk changed: the episodes are transformed on disk, DDK is trained on them by
benchmarks/data_efficiency.py, and its predictions are mapped back and scored here against the data as they were.

    python docs/2026-12-24-curvature/curvature.py prepare /tmp/eff /tmp/effc4 --vref 25 --weight vx=3
    OMP_NUM_THREADS=1 python benchmarks/data_efficiency.py try /tmp/effc4 curv4 --set model.pose=latent --set train.pose_scale=false
    python docs/2026-12-24-curvature/curvature.py score /tmp/eff /tmp/eff/tries/base /tmp/effc4/tries/curv4
    python docs/2026-12-24-curvature/curvature.py windows /tmp/eff /tmp/eff/tries/base /tmp/effc4/tries/curv4

prepare SRC DST --vref V: DST is SRC (`benchmarks/data_efficiency.py prepare`) with every split's vy and yaw_rate
  transformed and the manifest's hashes renewed (what was done in DST/curvature.json); the normalisation's scales of the two channels are SRC's divided by
  V (so a kappa error at V m/s weighs in the loss as the yaw-rate error it makes; without --vref: the max |beta|,
  |kappa| of the train split, the episodes stage's own rule); --weight CH=W divides channel CH's scale by W after that
  (its errors weigh W^2 as much in the loss), e.g. --weight vx=3; --plain: no transform, only those weights (a
  control in today's coordinates, scored as evaluate scores it).
score SRC TRY ...: each try's DDK on SRC's test windows. A try whose data folder `prepare` transformed (its
  curvature.json says so) is fed the transformed state at step 0, its predicted beta, kappa are mapped back with its
  own predicted vx, and its pose is integrated from those velocities (ddk.kinematics.integrate_pose, no scale: the try trained the latent pose);
  another try is scored as evaluate scores it. Cells: the mean over windows of the per-window RMSE (evaluate's
  number) and the paired ratio to the fitted bicycle with evaluate's bootstrap (2000 resamples, seed 0, 95 %);
  LOSS where the whole interval is above 1.
mirror SRC DST: DST is SRC whose train split also holds its left-right mirror (the `mirror` try; `mirror`'s doc).
windows SRC TRY ...: the same errors split into the three low-speed tight-turn test windows (26, 52, 71) and the
  other 49, per-window RMSE at 2 and 10 s.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import shutil
import sys
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import pandas as pd

ROOT = Path(__file__).resolve().parents[2]
sys.path[:0] = [str(ROOT), str(ROOT / "benchmarks")]
from data_efficiency import verdict  # noqa: E402 (the worked example's tries: one verdict per cell for both)

from ddk.channels import STATE  # noqa: E402

if TYPE_CHECKING:
    from pipeline.evaluate import WindowSet

V0 = 1.0
HARD = (26, 52, 71)


def copy_prepared(src: Path, dst: Path) -> Path:
    """DST a copy of the prepared folder SRC; returns DST's episodes folder."""
    if dst.exists():
        shutil.rmtree(dst)
    dst.mkdir(parents=True)
    for n in ("mycar", "models", "data"):
        shutil.copytree(src / n, dst / n)
    shutil.copy(src / "params.yaml", dst / "params.yaml")
    return dst / "data/episodes"


def renew_hashes(ep: Path, files: tuple[str, ...]) -> None:
    man = json.loads((ep / "manifest.json").read_text())
    for f in files:
        b = (ep / f).read_bytes()
        man["files"][f].update(sha256=hashlib.sha256(b).hexdigest(), bytes=len(b))
        if f.endswith(".parquet"):
            man["files"][f]["rows"] = len(pd.read_parquet(ep / f))
    (ep / "manifest.json").write_text(json.dumps(man, indent=1))


def mirror(src: Path, dst: Path) -> None:
    """DST = SRC whose train split also holds every train episode mirrored left-right (y, yaw, vy, yaw_rate, steer
    negated; episode ids + 10000); validation, test and the normalisation (centred at 0 on those channels) as they are."""
    ep = copy_prepared(src, dst)
    d = pd.read_parquet(ep / "train.parquet")
    m = d.copy()
    for c in ("y", "yaw", "vy", "yaw_rate", "steer"):
        m[c] = -m[c]
    m["episode"] = m["episode"] + 10_000
    pd.concat([d, m], ignore_index=True).to_parquet(ep / "train.parquet", index=False)
    renew_hashes(ep, ("train.parquet",))
    print(f"train rows {len(d)} -> {2 * len(d)}")


def prepare(src: Path, dst: Path, vref: float | None, weights: dict[str, float], plain: bool = False) -> None:
    ep = copy_prepared(src, dst)
    norm = json.loads((ep / "normalisation.json").read_text())
    changed: tuple[str, ...] = ("normalisation.json",)
    if not plain:
        train = pd.read_parquet(ep / "train.parquet")
        for split in ("train", "val", "test"):
            d = pd.read_parquet(ep / f"{split}.parquet")
            s = np.maximum(d["vx"], V0)
            d["vy"], d["yaw_rate"] = d["vy"] / s, d["yaw_rate"] / s
            d.to_parquet(ep / f"{split}.parquet", index=False)
            train = d if split == "train" else train
        for ch in ("vy", "yaw_rate"):
            old = norm["state"][ch]["scale"]
            norm["state"][ch]["scale"] = old / vref if vref else float(np.abs(train[ch]).max())
            print(f"{ch}: scale {old:.4g} -> {norm['state'][ch]['scale']:.4g}")
        changed = ("train.parquet", "val.parquet", "test.parquet", *changed)
    for ch, w in weights.items():
        norm["state"][ch]["scale"] /= w
        print(f"{ch}: scale / {w} -> {norm['state'][ch]['scale']:.4g}")
    (ep / "normalisation.json").write_text(json.dumps(norm, indent=2))
    renew_hashes(ep, changed)
    (dst / "curvature.json").write_text(json.dumps({"transformed": not plain, "vref": vref, "weights": weights}))


def errors(src: Path, tries: list[Path]) -> tuple[WindowSet, dict[str, np.ndarray]]:
    import torch

    from ddk.baselines.physics import load as load_physics
    from ddk.frames import to_vehicle_frame
    from ddk.kinematics import integrate_pose
    from ddk.model import load
    from pipeline.evaluate import load_windows, score_windows

    torch.set_num_threads(1)
    ws = load_windows(src / "data/episodes", "test", 500, 0)
    local = to_vehicle_frame(ws.true_states, ws.origins)
    out = {"physics": score_windows(ws.true_states, ws.controls, ws.origins, load_physics(src / "models/physics"))}
    for t in tries:
        p = load(t / "models/ddk")
        marker = (t / "data").resolve().parent / "curvature.json"  # written by `prepare`
        if not (marker.exists() and json.loads(marker.read_text())["transformed"]):
            out[t.name] = score_windows(ws.true_states, ws.controls, ws.origins, p)
            continue
        x0 = local[:, :1].copy()
        s = np.maximum(x0[..., 3], V0)
        x0[..., 4] /= s
        x0[..., 5] /= s
        pred = np.asarray(p.predict(x0, ws.controls), dtype=np.float64)
        s = np.maximum(pred[..., 3], V0)
        pred[..., 4] *= s
        pred[..., 5] *= s
        out[t.name] = integrate_pose(pred) - local
    return ws, out


def score(src: Path, tries: list[Path]) -> None:
    from pipeline.evaluate import bootstrap_intervals, resample_counts, window_rmse

    ws, errs = errors(src, tries)
    H = (100, 200, 500)
    per = {n: {h: window_rmse(e, h) for h in H} for n, e in errs.items()}
    counts = resample_counts(len(ws.ids), 2000, np.random.default_rng(0))
    _, ratios = bootstrap_intervals(per, counts, 0.95)
    names = list(per)
    ib = names.index("physics")
    for i, n in enumerate(names):
        lost, rows = 0, []
        for h in H:
            m = per[n][h].mean(axis=0)
            cells = []
            for j, c in enumerate(STATE):
                r, lo, hi = ratios[h][:, i, ib, j]
                loss = n != "physics" and verdict({"ratio": r, "lo": lo}) == "LOSS"
                lost += loss
                cells.append(f"{c} {m[j]:.3g}" + ("" if n == "physics" else f" {r:.2f} [{lo:.2f}, {hi:.2f}]{' LOSS' if loss else ''}"))
            rows.append(f"  {h // 50} s: " + ", ".join(cells))
        print(f"{n}" + ("" if n == "physics" else f": {lost} of 18 cells lost to the bicycle"))
        print("\n".join(rows))


def windows(src: Path, tries: list[Path]) -> None:
    from pipeline.evaluate import window_rmse

    ws, errs = errors(src, tries)
    ids = list(ws.ids)
    hard = [ids.index(i) for i in HARD]
    easy = np.setdiff1d(np.arange(len(ids)), hard)
    for i in hard:
        w = ws.true_states[i, :101]
        steer = np.abs(ws.controls[i, :100, 0]).max()
        print(f"window {ids[i]}: v_x {w[0, 3]:.2f} m/s at the start, {w[:, 3].min():.2f}-{w[:, 3].max():.2f} over 2 s, |steer| up to {steer:.2f} rad")
    for n, e in errs.items():
        k = hard[0]
        print(f"{n}: window {ids[k]}'s error at step 5 (0.1 s): yaw_rate {e[k, 5, 5]:+.4f} rad/s, vy {e[k, 5, 4]:+.4f} m/s")
        r2 = window_rmse(e, 100)[:, 2:] ** 2  # yaw, vx, vy, yaw_rate at 2 s
        share = r2[hard].sum(axis=0) / r2.sum(axis=0)
        print(f"{n}: share of the squared per-window 2 s RMSE in the three windows: yaw {share[0]:.0%}, vy {share[2]:.0%}, yaw_rate {share[3]:.0%}")
    for h in (100, 500):
        for j in (2, 4, 5):
            line = []
            for n, e in errs.items():
                r = window_rmse(e, h)[:, j]
                line.append(f"{n} " + "/".join(f"{v:.3g}" for v in r[hard]) + f" | {r[easy].mean():.3g}")
            print(f"{h // 50} s {STATE[j]} (windows {'/'.join(map(str, HARD))} | mean of the other {len(easy)}):")
            print("\n".join(f"    {x}" for x in line))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("action", choices=["prepare", "mirror", "score", "windows"])
    ap.add_argument("src", type=Path)
    ap.add_argument("rest", type=Path, nargs="+")
    ap.add_argument("--vref", type=float, default=None)
    ap.add_argument("--plain", action="store_true", help="prepare: no transform, only the --weight scales (a control)")
    ap.add_argument("--weight", action="append", default=[], metavar="CH=W", help="prepare: the normalisation's scale of CH divided by W")
    a = ap.parse_args()
    if not (a.src / "data/episodes/manifest.json").is_file() or not (a.src / "models/physics").is_dir():
        ap.error(f"{a.src}: not a folder `benchmarks/data_efficiency.py prepare` wrote (no data/episodes, models/physics)")
    if a.action == "prepare":
        if a.plain and a.vref is not None:
            ap.error("--plain keeps today's coordinates: --vref, the curvature's weighting speed, has nothing to scale")
        weights = {}
        for w in a.weight:
            ch, _, value = w.partition("=")
            if ch not in STATE:
                ap.error(f"--weight {w}: {ch!r} is not a state channel ({', '.join(STATE)})")
            try:
                weights[ch] = float(value)
            except ValueError:
                ap.error(f"--weight {w}: the weight must be a number, as in --weight vx=3")
            if not weights[ch] > 0:
                ap.error(f"--weight {w}: the weight must be positive")
        prepare(a.src, a.rest[0], a.vref, weights, a.plain)
    elif a.action == "mirror":
        mirror(a.src, a.rest[0])
    elif a.action == "score":
        score(a.src, a.rest)
    else:
        windows(a.src, a.rest)


if __name__ == "__main__":
    main()
