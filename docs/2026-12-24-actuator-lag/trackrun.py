"""The track stage's controllers (ddk via ddk_tracker, in-tree) for several models beside LTV-MPC: trackrun.py NAME=MODEL_DIR ..."""

import json
import sys
from pathlib import Path

from pipeline.artifacts.models import load_models
from pipeline.config import build_section
from pipeline.synth.stage import SynthConfig
from pipeline.track import TrackConfig, load_test_references
from pipeline.track import controllers as C
from pipeline.track.car import tracked_car
from pipeline.track.loop import run_track
from pipeline.track.references import hand_made_course
from pipeline.track.sensors import SensorView

names, models = [], {}
for arg in sys.argv[1:]:
    name, mdir = arg.split("=")
    models[name] = next(iter(load_models([Path(mdir)], "track").values()))

    def build(setup, horizon, reference, _m=models[name]):
        st = C.Setup(setup.cfg, setup.car, setup.normalisation, _m, setup.readout_data)
        return C.ddk_controller(st, horizon, reference)

    C.CONTROLLERS[name] = (build, True)
    names.append(name)
cfg = build_section(TrackConfig, Path("params.yaml"), "track")
cfg = type(cfg)(**{**{f: getattr(cfg, f) for f in cfg.__dataclass_fields__}, "controllers": ("ltv", *names), "compare_outputs": False, "workers": 2})
sensors = SensorView.from_synth(build_section(SynthConfig, Path("params.yaml"), "synth"))
car = tracked_car("suv", "models/physics", "data/synth/suv_production_profile.yaml", cfg.dt_sim, sensors)
refs, norm = load_test_references("data/episodes", cfg)
refs.append(car.seen(hand_made_course(dt_sim=cfg.dt_sim, preview_steps=max(cfg.horizons))))
metrics, _ = run_track(refs, cfg, model=models[names[0]], normalisation=norm, car=car)
Path(f"trackrun_{'_'.join(names)}.json").write_text(json.dumps(metrics, indent=1, default=float))
ch = ["p2p", "lateral", "yaw", "vx", "vy", "yaw_rate"]
print("Table IX (mean of refs' means | max of maxes): p2p lat yaw vx vy r | p2p vx vy r | step median ms")
for row in metrics["table_ix"]:
    print(
        f"{row['controller']:14s} {row['horizon']} | "
        + " ".join(f"{row['mean'][c]:.4f}" for c in ch)
        + " | "
        + " ".join(f"{row['max'][c]:.3f}" for c in ("p2p", "vx", "vy", "yaw_rate"))
        + f" | {row['step_ms']['median']:.2f}"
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
