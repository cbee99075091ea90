"""DDK-MPC (track's default: linearised output, kinematic pose, N = 30) on the hand-made two-bend course of a run
folder, with the run's own model and params, and with one track setting changed per row (docs/2026-12-24-curvature.md).

    PYTHONPATH=. python docs/2026-12-24-curvature/hand_made.py /tmp/dr

Rows: as the run tracked; observer 0; the velocity rows' weights in q divided as the curvature normalisation finer
makes them (v_x / 4, beta and kappa by (12 / 25)^2, i.e. as the episodes' units weigh them at 12 m/s); no velocity
weights; the read-out re-linearised along the plan (2 and 3 passes).
"""

from __future__ import annotations

import dataclasses
import sys
from pathlib import Path
from typing import Any

from ddk.model import load
from pipeline.config import build_section
from pipeline.synth.stage import SynthConfig
from pipeline.track import TrackConfig, hand_made_course, load_test_references, load_training_segments, run_track
from pipeline.track.car import tracked_car
from pipeline.track.controllers import MpcSettings
from pipeline.track.sensors import SensorView


def main(run: Path) -> None:
    p = run / "params.yaml"
    cfg = build_section(TrackConfig, p, "track")
    car = tracked_car(
        "suv",
        run / "models/physics",
        run / "data/synth/suv_production_profile.yaml",
        cfg.dt_sim,
        SensorView.from_synth(build_section(SynthConfig, p, "synth")),
    )
    ref = car.seen(hand_made_course(dt_sim=cfg.dt_sim, preview_steps=max(cfg.horizons)))
    model = load(run / "models/ddk")
    _, episodes_norm = load_test_references(run / "data/episodes", cfg)
    norm = model.normalisation
    print(f"model in {norm.coordinates}; the course's v_x {ref.states[:, 3].min():.1f}-{ref.states[:, 3].max():.1f} m/s")

    def q(*w: float) -> MpcSettings:
        return dataclasses.replace(cfg.mpc, q=tuple(w))

    rows: dict[str, dict[str, Any]] = {
        "as run": {},
        "observer 0": {"observer": 0.0},
        "q in the episodes' units": {"mpc": q(1000, 1000, 100, 2.5, 0.23, 0.23)},
        "q in the episodes' units, observer 0": {"mpc": q(1000, 1000, 100, 2.5, 0.23, 0.23), "observer": 0.0},
        "no velocity weights": {"mpc": q(1000, 1000, 100, 0, 0, 0)},
        "2 read-out passes": {"readout_iterations": 2},
        "3 read-out passes": {"readout_iterations": 3},
    }
    segments = load_training_segments(run / "data/episodes")
    for name, over in rows.items():
        c = dataclasses.replace(cfg, horizons=(30,), compare_outputs=False, controllers=("ddk",), workers=1, **over)
        metrics, _ = run_track(
            [ref], c, model=model, normalisation=norm, car=car, ltv_normalisation=None if norm.affine else episodes_norm, train_segments=segments
        )
        r = metrics["runs"]["ddk"]["30|30"][ref.name]
        print(f"{name}: P2P mean {r['mean']['p2p']:.3f} m, max {r['max']['p2p']:.3f} m, v_x mean {r['mean']['vx']:.3f} m/s")


if __name__ == "__main__":
    main(Path(sys.argv[1]))
