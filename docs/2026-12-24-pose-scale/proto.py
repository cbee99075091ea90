"""Prototype: DDK's kinematic pose with velocity scales fitted on validation (no retraining)."""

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


def parts(s):
    zx = s.copy()
    zx[..., 4] = 0.0
    zx[..., :2] = 0.0
    zy = s.copy()
    zy[..., 3] = 0.0
    zy[..., :2] = 0.0
    return integrate_pose(zx)[..., :2], integrate_pose(zy)[..., :2]


def scaled(s, a):
    t = s.copy()
    t[..., 3] *= a[0]
    t[..., 4] *= a[1]
    out = integrate_pose(t)
    out[..., 3:] = s[..., 3:]
    return out


kx, ky = parts(lat)
target = true[:, 1:, :2] - true[:, :1, :2]
M = np.stack([kx[:, 1:].ravel(), ky[:, 1:].ravel()], 1)
a, *_ = np.linalg.lstsq(M, target.ravel(), rcond=None)
print("fitted velocity scales (vx, vy):", a)
M100 = np.stack([kx[:, 1:101].ravel(), ky[:, 1:101].ravel()], 1)
a100, *_ = np.linalg.lstsq(M100, target[:, :100].ravel(), rcond=None)
print("fitted on the first 2 s:", a100)
# the same on the logged velocities (the data's own disagreement)
lx, ly = parts(true)
a_true, *_ = np.linalg.lstsq(np.stack([lx[:, 1:].ravel(), ly[:, 1:].ravel()], 1), target.ravel(), rcond=None)
print("logged velocities' scales:", a_true)


def blend_of(a):
    kin = scaled(lat, a)
    d = kin[..., :2] - lat[..., :2]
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
        kin = scaled(s, self.a)
        w = self.w[: s.shape[-2]]
        out = s.copy()
        out[..., :3] = w[:, None] * kin[..., :3] + (1 - w[:, None]) * s[..., :3]
        return out


horizons = [int(h) for h in P["evaluate"]["horizons"]]
ws = load_windows(ep_dir, "test", max(horizons), pred.history - 1)


def score(p):
    errs = [
        score_windows(ws.true_states[i : i + 64], ws.controls[i : i + 64], ws.origins[i : i + 64], p, ws.history[i : i + 64])
        for i in range(0, len(ws.ids), 64)
    ]
    return aggregate(np.concatenate(errs), horizons)


for name, p in (
    ("as trained", pred),
    ("kin scaled, blend refit", Wrap(a, blend_of(a))),
    ("logged scale, blend refit", Wrap(a_true, blend_of(a_true))),
    ("2 s fit, blend refit", Wrap(a100, blend_of(a100))),
    ("kin unscaled, blend refit", Wrap(np.ones(2), blend_of(np.ones(2)))),
    ("kin scaled only", Wrap(a, np.ones(600))),
):
    c = score(p)
    print(
        f"{name:28s}",
        "  ".join(f"{horizon_key(h)} " + "/".join(f"{c[horizon_key(h)][ch]['rmse']:.4g}" for ch in ("x", "y", "yaw")) for h in horizons),
    )
