"""DDK-MPC on a model trained on lag-filtered steering (the lag then a known input filter in the MPC's model)
against the default model, beside LTV-MPC. Run from a folder with models/, data/, params.yaml:
    python lagexp.py NAME=MODEL_DIR:TAU ...   (TAU in s; 0 = no filter)"""

from __future__ import annotations

import json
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


def lag_controller(model, tau: float):
    a = float(np.exp(-DT / tau)) if tau > 0 else 0.0

    def build(setup: C.Setup, horizon: int, reference) -> C.Built:
        norm = setup.normalisation
        A, B = np.asarray(model.A), np.asarray(model.B)
        K = A.shape[0]
        A2 = np.zeros((K + 1, K + 1))
        A2[:K, :K], A2[:K, K], A2[K, K] = A, a * B[:, 0], a
        B2 = np.zeros((K + 1, 2))
        B2[:K, 0], B2[:K, 1], B2[K, 0] = (1 - a) * B[:, 0], B[:, 1], 1 - a
        w = [None]

        def encode(s_n):
            return np.concatenate([model.encode(np.asarray(s_n)[None, None, :])[0], [w[0]]])

        def linearise(Z, rows=slice(None)):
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
            w[0] = un if w[0] is None else a * w[0] + (1 - a) * un
            out, plan = tr.step(s, ref, u)
            return out, plan.solve_time_s

        return ctl, (lambda: dict(tr.solver.fallbacks))

    return build


names = []
for arg in sys.argv[1:]:
    name, spec = arg.split("=")
    mdir, tau = spec.split(":")
    model = next(iter(load_models([Path(mdir)], "track").values()))
    C.CONTROLLERS[name] = (lag_controller(model, float(tau)), True)
    names.append(name)
cfg = build_section(TrackConfig, Path("params.yaml"), "track")
cfg = type(cfg)(**{**{f: getattr(cfg, f) for f in cfg.__dataclass_fields__}, "controllers": ("ltv", *names), "compare_outputs": False, "workers": 2})
sensors = SensorView.from_synth(build_section(SynthConfig, Path("params.yaml"), "synth"))
car = tracked_car("suv", "models/physics", "data/synth/suv_production_profile.yaml", cfg.dt_sim, sensors)
default = load_models([Path("models/ddk")], "track")["ddk"]
refs, norm = load_test_references("data/episodes", cfg)
refs.append(car.seen(hand_made_course(dt_sim=cfg.dt_sim, preview_steps=max(cfg.horizons))))
metrics, _ = run_track(refs, cfg, model=default, normalisation=norm, car=car)
Path("lagexp_metrics.json").write_text(json.dumps(metrics, indent=1, default=float))
ch = ["p2p", "lateral", "yaw", "vx", "vy", "yaw_rate"]
print("Table IX (mean of refs' means | max of maxes): p2p lat yaw vx vy r | p2p vx vy r")
for row in metrics["table_ix"]:
    print(
        f"{row['controller']:12s} {row['horizon']} | "
        + " ".join(f"{row['mean'][c]:.4f}" for c in ch)
        + " | "
        + " ".join(f"{row['max'][c]:.3f}" for c in ("p2p", "vx", "vy", "yaw_rate"))
    )
for h in cfg.horizons:
    key = f"{h}|{h}"
    for ref in refs:
        ltv = metrics["runs"]["ltv"][key][ref.name]["smoothness"]
        print(
            f"{key} {ref.name:22s} "
            + "  ".join(
                f"{n}: rate {metrics['runs'][n][key][ref.name]['smoothness']['steer_rate_rms'] / ltv['steer_rate_rms']:.2f} HF {metrics['runs'][n][key][ref.name]['smoothness']['steer_hf'] / ltv['steer_hf']:.2f}"
                for n in names
            )
        )
