"""Issue 21 item 1's guess: is the steering's remaining 2-8 Hz power the model's missing 60 ms steering lag?

DDK-MPC (the default: output linearised, pose kinematic) on a latent model augmented with a first-order lag
of the steering command, w' = a w + (1 - a) u_steer, a = exp(-dt / tau), the model driven by w:
    A' = [[A, a B_s], [0, a]],  B' = [[(1 - a) B_s, B_p], [1 - a, 0]],  z' = [z; w]
(tau = 0 is the default controller exactly). w is estimated from the commands applied (the same filter).
Runs every reference at N = 30 and 40 beside LTV-MPC and prints p2p, rate and HF per run.
Run from a folder holding models, data (links to /tmp/fresh4's) and params.yaml (track.workers: 1):
    PYTHONPATH=$WT python $WT/docs/2026-12-24-step-time/lag.py 0.06 0.03
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

from ddk.channels import DT
from ddk.mpc_linearised import KinematicTracker, Nominal
from ddk.mpc_problem import LatentModel
from pipeline.artifacts.models import load_models
from pipeline.config import build_section
from pipeline.synth.stage import SynthConfig
from pipeline.track import TrackConfig, load_test_references
from pipeline.track import controllers as C
from pipeline.track.car import tracked_car
from pipeline.track.loop import run_track
from pipeline.track.references import hand_made_course
from pipeline.track.sensors import SensorView


def lag_controller(tau: float):
    a = float(np.exp(-DT / tau)) if tau > 0 else 0.0

    def build(setup: C.Setup, horizon: int, reference) -> C.Built:
        model, norm = setup.model, setup.normalisation
        A, B = np.asarray(model.A), np.asarray(model.B)
        K = A.shape[0]
        A2 = np.zeros((K + 1, K + 1))
        A2[:K, :K], A2[:K, K], A2[K, K] = A, a * B[:, 0], a
        B2 = np.zeros((K + 1, 2))
        B2[:K, 0], B2[:K, 1], B2[K, 0] = (1 - a) * B[:, 0], B[:, 1], 1 - a
        w = [None]

        def encode(s_n: np.ndarray) -> np.ndarray:
            return np.concatenate([model.encode(np.asarray(s_n)[None, None, :])[0], [w[0]]])

        def linearise(Z: np.ndarray, rows: slice = slice(None)):
            S, J = model.read_linearised(np.ascontiguousarray(Z[:, :K]), rows)
            return S, np.concatenate([J, np.zeros((*J.shape[:2], 1))], axis=2)

        latent = LatentModel(A=A2, B=B2, m=norm.m, encode=encode, linearise=linearise)
        cfg, (lo, hi), mpc = setup.cfg, setup.u_phys, setup.mpc(horizon)
        tr = KinematicTracker(
            latent,
            norm,
            mpc,
            Nominal(cfg.readout_nominal, cfg.readout_iterations),
            observer=cfg.observer,
            dt=DT,
            u_phys_min=lo,
            u_phys_max=hi,
            anchor=cfg.anchor,
            error_profile=cfg.error_profile,
            linearise_velocities=True,
        )

        def ctl(s, ref, u):
            un = norm.normalise_control(np.asarray(u, dtype=np.float64))[0]
            w[0] = un if w[0] is None else a * w[0] + (1 - a) * un  # the lag state after the last command
            out, plan = tr.step(s, ref, u)
            return out, plan.solve_time_s

        return ctl, (lambda: dict(tr.solver.fallbacks))

    return build


taus = [float(t) for t in sys.argv[1:]] or [0.06]
names = []
for tau in [0.0, *taus]:
    name = f"ddk_lag{int(round(tau * 1000))}"
    C.CONTROLLERS[name] = (lag_controller(tau), True)
    names.append(name)
cfg = build_section(TrackConfig, Path("params.yaml"), "track")
cfg = type(cfg)(**{**{f: getattr(cfg, f) for f in cfg.__dataclass_fields__}, "controllers": ("ltv", *names), "compare_outputs": False, "workers": 1})
sensors = SensorView.from_synth(build_section(SynthConfig, Path("params.yaml"), "synth"))  # as `ddk track` sees the SUV
car = tracked_car("suv", "models/physics", "data/synth/suv_production_profile.yaml", cfg.dt_sim, sensors)
model = load_models([Path("models/ddk")], "track")["ddk"]
refs, norm = load_test_references("data/episodes", cfg)
refs.append(car.seen(hand_made_course(dt_sim=cfg.dt_sim, preview_steps=max(cfg.horizons))))
metrics, _ = run_track(refs, cfg, model=model, normalisation=norm, car=car)
print(
    f"{'controller':12s} {'N':>3s} {'reference':20s} {'p2p mean/max':>14s} {'vy mean':>8s} {'r mean':>8s} {'rate':>6s} {'HF':>7s} {'rate xLTV':>9s} {'HF xLTV':>8s}"
)
for h in cfg.horizons:
    key = f"{h}|{h}"
    for ref in refs:
        ltv = metrics["runs"]["ltv"][key][ref.name]["smoothness"]
        for name in ("ltv", *names):
            r = metrics["runs"][name][key][ref.name]
            sm = r["smoothness"]
            print(
                f"{name:12s} {h:3d} {ref.name:20s} {r['mean']['p2p']:.3f}/{r['max']['p2p']:.3f}  {r['mean']['vy']:.4f} {r['mean']['yaw_rate']:.4f} "
                f"{sm['steer_rate_rms']:6.2f} {sm['steer_hf']:.4f} {sm['steer_rate_rms'] / ltv['steer_rate_rms']:9.2f} {sm['steer_hf'] / ltv['steer_hf']:8.2f}"
            )
