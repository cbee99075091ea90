"""The pose read-outs tried on a trained DDK without retraining (docs/2026-12-24-pose-scale.md): test RMSE of x / y / yaw.

    python docs/2026-12-24-pose-scale/tries.py EPISODES MODEL PARAMS scale     # the scale's fit: over 10 s, 2 s, on the logged velocities
    python docs/2026-12-24-pose-scale/tries.py EPISODES MODEL PARAMS third     # a third column: the yaw rate's sideways term, or vy's lag
    python docs/2026-12-24-pose-scale/tries.py EPISODES MODEL PARAMS heading   # the position along the latent or a blended heading

Each fits on 1024 validation windows of the model's own predictions with the latent pose (`scale`, `third`: the
stream [seed, 7]; `heading`: [seed, 2] and the model's own fitted scale, as training draws them) and scores the
stored test windows as the evaluate stage does. The per-step blend is `ddk.pose_readout`'s.
"""

from __future__ import annotations

import sys

import numpy as np
import yaml

from ddk.kinematics import integrate_pose
from ddk.model import load
from ddk.pose_readout import fit_velocity_scale, fit_weights, read_pose
from ddk.train import TrainConfig, validation_predictions
from ddk.windows import WindowSampler
from pipeline.artifacts.episodes import EpisodesFolder
from pipeline.evaluate import aggregate, horizon_key, load_windows, score_windows
from pipeline.train import read_episodes


class Readout:
    """A predictor: the model's latent-pose prediction, its pose replaced by `pose(latent prediction)`."""

    def __init__(self, model, pose):
        self.latent, self.pose = model.with_pose("latent"), pose
        self.kind, self.history = "ddk", model.history

    def predict(self, states, controls):
        return self.pose(self.latent.predict(states, controls))


def blend(kin, lat, true, cols):
    """The least-squares per-step weight of `kin` against `lat` on columns `cols` (ddk.pose_readout's blend)."""
    d = kin[..., cols] - lat[..., cols]
    num, den = np.sum(d * (true[..., cols] - lat[..., cols]), axis=(0, 2)), np.sum(d**2, axis=(0, 2))
    w = np.clip(np.divide(num, den, out=np.ones_like(num), where=den > 0), 0, 1)
    w[0] = 1
    return w


def along(s, yaw, a, third=None):
    """The position integrated (trapezoid) from pose 0 with the heading `yaw`, R(yaw) [a0 vx, a1 vy + a2 third]."""
    vx, vy = a[0] * s[..., 3], a[1] * s[..., 4] + (0.0 if third is None else a[2] * third)
    c, sn = np.cos(yaw), np.sin(yaw)
    xd, yd = vx * c - vy * sn, vx * sn + vy * c
    out = s.copy()
    out[..., 1:, 0] = s[..., :1, 0] + np.cumsum(0.01 * (xd[..., 1:] + xd[..., :-1]), -1)
    out[..., 1:, 1] = s[..., :1, 1] + np.cumsum(0.01 * (yd[..., 1:] + yd[..., :-1]), -1)
    out[..., 2] = yaw
    return out


def main() -> None:
    ep_dir, model_dir, params, mode = sys.argv[1:5]
    P = yaml.safe_load(open(params))
    cfg = TrainConfig(**{k: v for k, v in P["train"].items() if k != "variants"})
    model = load(model_dir)
    sampler = WindowSampler(read_episodes(EpisodesFolder(ep_dir), "val"), model.history, cfg.p, model.normalisation, cfg.offsets, cfg.vehicle_frame)
    lat, true = validation_predictions(model, sampler, 1024, np.random.default_rng([cfg.seed, 2 if mode == "heading" else 7]))
    horizons = [int(h) for h in P["evaluate"]["horizons"]]
    ws = load_windows(ep_dir, "test", max(horizons), model.history - 1)

    def row(name, predictor):
        errs = [
            score_windows(ws.true_states[i : i + 64], ws.controls[i : i + 64], ws.origins[i : i + 64], predictor, ws.history[i : i + 64])
            for i in range(0, len(ws.ids), 64)
        ]
        c = aggregate(np.concatenate(errs), horizons)
        print(
            f"{name:28s}",
            "  ".join(f"{horizon_key(h)} " + "/".join(f"{c[horizon_key(h)][ch]['rmse']:.4g}" for ch in ("x", "y", "yaw")) for h in horizons),
        )

    def scaled(a):  # the scaled kinematic pose, its per-step blend refitted
        return Readout(model, lambda s, a=a, w=fit_weights(lat, true, "blend", a): read_pose(s, w, a))

    if mode == "scale":
        fits = {
            "10 s fit": fit_velocity_scale(lat, true, steps=cfg.p),
            "logged, 10 s": fit_velocity_scale(true, true, steps=cfg.p),
            "2 s fit": fit_velocity_scale(lat, true),
        }
        print("scales (s_x, s_y):", {k: np.round(v, 5).tolist() for k, v in fits.items()})
        row("as trained", model)
        for name, a in fits.items():
            row(f"{name}, blend refit", scaled(a))
        row("unscaled, blend refit", scaled(np.ones(2)))
        row("10 s fit, kinematic only", Readout(model, lambda s: integrate_pose(s, scale=fits["10 s fit"])))
    elif mode == "third":
        dvy = lambda s: np.gradient(s[..., 4], 0.02, axis=-1)  # noqa: E731
        for name, third in (("yaw rate (a point along the body)", lambda s: s[..., 5]), ("dvy/dt (vy's lag)", dvy)):
            H = 100  # the scale's 2 s
            base = lat.copy()
            base[..., :2] = 0.0
            yaw = integrate_pose(lat)[..., 2]
            cols = [along(base, yaw, e, third(lat))[:, 1 : H + 1, :2].ravel() for e in ([1, 0, 0], [0, 1, 0], [0, 0, 1])]
            target = (true[:, 1 : H + 1, :2] - true[:, :1, :2]).ravel()
            a, *_ = np.linalg.lstsq(np.stack(cols, 1), target, rcond=None)
            print(f"{name}: (s_x, s_y, third) {np.round(a, 5).tolist()}")

            def pose(s, a=a, third=third, w=blend(along(lat, yaw, a, third(lat)), lat, true, [0, 1])):
                kin = along(s, integrate_pose(s)[..., 2], a, third(s))
                out = s.copy()
                out[..., :3] = w[: s.shape[-2], None] * kin[..., :3] + (1 - w[: s.shape[-2], None]) * s[..., :3]
                return out

            row(f"+ {name}", Readout(model, pose))
        row("2 s fit alone", scaled(fit_velocity_scale(lat, true)))
    elif mode == "heading":
        a = model.pose_scale
        kin = integrate_pose(lat, scale=a)
        w_yaw = blend(kin, lat, true, [2])
        print("yaw weight at 2 / 4 / 10 s:", w_yaw[100], w_yaw[200], w_yaw[500])
        row("as trained", model)
        for name, yaw_of in (
            ("latent heading", lambda s: s[..., 2]),
            ("blended heading", lambda s: (lambda w: w * integrate_pose(s, scale=a)[..., 2] + (1 - w) * s[..., 2])(w_yaw[: s.shape[-2]])),
        ):

            def pose(s, yaw_of=yaw_of, w=blend(along(lat, yaw_of(lat), a), lat, true, [0, 1])):
                k = along(s, yaw_of(s), a)
                out = s.copy()
                out[..., :2] = w[: s.shape[-2], None] * k[..., :2] + (1 - w[: s.shape[-2], None]) * s[..., :2]
                out[..., 2] = k[..., 2]
                return out

            row(name, Readout(model, pose))
    else:
        raise SystemExit(f"mode must be scale, third or heading, not {mode!r}")


if __name__ == "__main__":
    main()
