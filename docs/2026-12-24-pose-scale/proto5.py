"""Prototype: a third column, the lag of the logged vy: dp = R(psi)[s_x vx, s_y vy + tau dvy/dt] dt (proto3.py with dvy/dt for r)."""

import sys

import numpy as np
import yaml

from ddk.kinematics import integrate_pose
from ddk.model import load
from ddk.train import TrainConfig, validation_predictions
from ddk.windows import WindowSampler
from pipeline.artifacts.episodes import EpisodesFolder
from pipeline.evaluate import aggregate, horizon_key, load_windows, score_windows
from pipeline.train import read_episodes

ep_dir, model_dir, params = sys.argv[1:4]
P = yaml.safe_load(open(params))
cfg = TrainConfig(**{k: v for k, v in P["train"].items() if k != "variants"})
folder = EpisodesFolder(ep_dir)
pred = load(model_dir)
norm = pred.normalisation
val = read_episodes(folder, "val")
sampler = WindowSampler(val, pred.history, cfg.p, norm, cfg.offsets, cfg.vehicle_frame)
lat, true = validation_predictions(pred, sampler, 1024, np.random.default_rng([cfg.seed, 7]))


def col(s, which):
    t = s.copy()
    t[..., :2] = 0.0
    vx, vy = s[..., 3].copy(), s[..., 4].copy()
    t[..., 3] = vx if which == "vx" else 0.0
    dvy = np.gradient(vy, 0.02, axis=-1)
    t[..., 4] = vy if which == "vy" else (dvy if which == "r" else 0.0)
    return integrate_pose(t)[..., :2]


def kin(s, a):
    t = s.copy()
    t[..., 3] = a[0] * s[..., 3]
    t[..., 4] = a[1] * s[..., 4] + a[2] * np.gradient(s[..., 4], 0.02, axis=-1)
    out = integrate_pose(t)
    out[..., 3:] = s[..., 3:]
    return out


H = 100
cols = [col(lat, w)[:, 1 : H + 1].ravel() for w in ("vx", "vy", "r")]
target = (true[:, 1 : H + 1, :2] - true[:, :1, :2]).ravel()
a3, *_ = np.linalg.lstsq(np.stack(cols, 1), target, rcond=None)
a2, *_ = np.linalg.lstsq(np.stack(cols[:2], 1), target, rcond=None)
print("3 columns:", a3, " 2 columns:", a2)


def blend_of(a):
    k = kin(lat, a)
    d = k[..., :2] - lat[..., :2]
    num = np.sum(d * (true[..., :2] - lat[..., :2]), axis=(0, 2))
    den = np.sum(d**2, axis=(0, 2))
    w = np.clip(np.divide(num, den, out=np.ones_like(num), where=den > 0), 0, 1)
    w[0] = 1
    return w


class Wrap:
    def __init__(self, a, w):
        self.a, self.w = a, w
        self.kind, self.history = "ddk", pred.history
        self.latent = pred.with_pose("latent")

    def predict(self, states, controls):
        s = self.latent.predict(states, controls)
        k = kin(s, self.a)
        w = self.w[: s.shape[-2]]
        out = s.copy()
        out[..., :3] = w[:, None] * k[..., :3] + (1 - w[:, None]) * s[..., :3]
        return out


horizons = [int(h) for h in P["evaluate"]["horizons"]]
ws = load_windows(ep_dir, "test", max(horizons), pred.history - 1)


def score(p):
    errs = [
        score_windows(ws.true_states[i : i + 64], ws.controls[i : i + 64], ws.origins[i : i + 64], p, ws.history[i : i + 64])
        for i in range(0, len(ws.ids), 64)
    ]
    return aggregate(np.concatenate(errs), horizons)


a2f = np.r_[a2, 0.0]
for name, p in (("2 columns", Wrap(a2f, blend_of(a2f))), ("3 columns", Wrap(a3, blend_of(a3)))):
    c = score(p)
    print(
        f"{name:12s}",
        "  ".join(f"{horizon_key(h)} " + "/".join(f"{c[horizon_key(h)][ch]['rmse']:.4g}" for ch in ("x", "y", "yaw")) for h in horizons),
    )
