"""Prototype: the kinematic position integrated along another heading: the latent yaw, or a per-step blended yaw."""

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
a = pred.pose_scale
val = read_episodes(folder, "val")
sampler = WindowSampler(val, pred.history, cfg.p, pred.normalisation, cfg.offsets, cfg.vehicle_frame)
lat, true = validation_predictions(pred, sampler, 1024, np.random.default_rng([cfg.seed, 2]))


def pos_along(s, yaw, a):
    """trapezoid of R(yaw) [a0 vx, a1 vy] from pose 0."""
    vx, vy = a[0] * s[..., 3], a[1] * s[..., 4]
    c, sn = np.cos(yaw), np.sin(yaw)
    xd, yd = vx * c - vy * sn, vx * sn + vy * c
    out = s.copy()
    h = 0.01
    out[..., 1:, 0] = s[..., :1, 0] + np.cumsum(h * (xd[..., 1:] + xd[..., :-1]), -1)
    out[..., 1:, 1] = s[..., :1, 1] + np.cumsum(h * (yd[..., 1:] + yd[..., :-1]), -1)
    out[..., 2] = yaw
    return out


def wfit(k, l, t, cols):
    d = k[..., cols] - l[..., cols]
    num = np.sum(d * (t[..., cols] - l[..., cols]), axis=(0, 2))
    den = np.sum(d**2, axis=(0, 2))
    w = np.clip(np.divide(num, den, out=np.ones_like(num), where=den > 0), 0, 1)
    w[0] = 1
    return w


kin = integrate_pose(lat, scale=a)
w_yaw = wfit(kin, lat, true, [2])


def variant(s, mode, w_yaw, w_pos):
    kin = integrate_pose(s, scale=a)
    if mode == "gyro":
        yaw = kin[..., 2]
    elif mode == "latent":
        yaw = s[..., 2]
    else:
        ww = w_yaw[: s.shape[-2]]
        yaw = ww * kin[..., 2] + (1 - ww) * s[..., 2]
    k = pos_along(s, yaw, a)
    out = s.copy()
    wp = w_pos[: s.shape[-2]]
    out[..., :2] = wp[:, None] * k[..., :2] + (1 - wp[:, None]) * s[..., :2]
    out[..., 2] = yaw if mode != "gyro" else wp * kin[..., 2] + (1 - wp) * s[..., 2]
    return out


class Wrap:
    def __init__(self, mode):
        self.mode = mode
        self.kind, self.history = "ddk", pred.history
        self.latent = pred.with_pose("latent")
        k = variant(lat, mode, w_yaw, np.ones(lat.shape[1]))
        self.w_pos = wfit(k, lat, true, [0, 1])

    def predict(self, states, controls):
        return variant(self.latent.predict(states, controls), self.mode, w_yaw, self.w_pos)


horizons = [int(h) for h in P["evaluate"]["horizons"]]
ws = load_windows(ep_dir, "test", max(horizons), pred.history - 1)


def score(p):
    errs = [
        score_windows(ws.true_states[i : i + 64], ws.controls[i : i + 64], ws.origins[i : i + 64], p, ws.history[i : i + 64])
        for i in range(0, len(ws.ids), 64)
    ]
    return aggregate(np.concatenate(errs), horizons)


print("yaw weight at 2/4/10 s:", w_yaw[100], w_yaw[200], w_yaw[500])
for name, p in (("as trained", pred), ("gyro yaw (refit)", Wrap("gyro")), ("latent yaw", Wrap("latent")), ("blended yaw", Wrap("blend"))):
    c = score(p)
    print(
        f"{name:18s}",
        "  ".join(f"{horizon_key(h)} " + "/".join(f"{c[horizon_key(h)][ch]['rmse']:.4g}" for ch in ("x", "y", "yaw")) for h in horizons),
    )
