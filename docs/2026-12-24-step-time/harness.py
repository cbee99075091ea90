"""Build the default DDK controller on /tmp/fresh4's model and record a closed loop's inputs, to replay its steps.

From a folder holding models, data (links to /tmp/fresh4's) and params.yaml (track.workers: 1)."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from pipeline.artifacts.models import load_models
from pipeline.config import build_section
from pipeline.track import TrackConfig, load_test_references, load_training_segments
from pipeline.track.car import suv_car
from pipeline.track.controllers import Setup, ddk_tracker
from pipeline.track.loop import run_closed_loop
from pipeline.track.references import Reference

cfg = build_section(TrackConfig, Path("params.yaml"), "track")
net = load_models([Path("models/ddk")], "track")["ddk"]
refs, norm = load_test_references("data/episodes", cfg)
car = suv_car(cfg.dt_sim)
setup = Setup(cfg, car, norm, net, load_training_segments("data/episodes"))


def record(N: int, steps: int, ri: int = 0) -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """(state, reference, u_prev) of each step of the default tracker's closed loop on test reference ri."""
    full = np.vstack([refs[ri].states, refs[ri].preview])
    ref = Reference(refs[ri].name, full[:steps], full[steps : steps + N])
    tr = ddk_tracker(setup, N)
    rec = []

    def ctl(s, r, u):
        rec.append((s.copy(), r.copy(), u.copy()))
        out, plan = tr.step(s, r, u)
        return out, plan.solve_time_s

    run_closed_loop(car.make_plant(), ctl, ref, N, lambda: {})
    return rec


def replay(tr, rec) -> tuple[np.ndarray, np.ndarray]:
    """The tracker's controls and step times [s] on the recorded inputs."""
    outs, times = [], []
    for s, r, u in rec:
        t0 = time.perf_counter()
        o, _ = tr.step(s, r, u)
        times.append(time.perf_counter() - t0)
        outs.append(o)
    return np.array(outs), np.array(times)
