"""The diagnosis of docs/2026-12-24-sensor-biases.md, on a finished run's folder (its episodes and models).

python diagnose.py steps EPISODES DDK PHYSICS   # RMSE per step of DDK, the bicycle and the logged velocities integrated
python diagnose.py floor EPISODES               # the logged velocities integrated, before and after each log's biases
python diagnose.py fit INGESTED RECORDING       # pipeline.episodes.biases on each ingested drive, beside recording.json
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

from ddk.baselines.physics import load as load_physics
from ddk.frames import to_vehicle_frame
from ddk.kinematics import integrate_pose
from ddk.model import load
from pipeline.artifacts.episodes import EpisodesFolder
from pipeline.artifacts.ingested import IngestedFolder
from pipeline.channels import STATE
from pipeline.episodes import biases
from pipeline.episodes.stage import split_runs
from pipeline.evaluate import load_windows, score_windows

STEPS = (1, 5, 10, 20, 40, 60, 80, 100, 200)


def _rmse(e: np.ndarray, j: int) -> str:
    return "  ".join(f"{np.sqrt(np.mean(e[:, k, j] ** 2)):7.4f}" for k in STEPS)


def steps(ep_dir: str, ddk_dir: str, physics_dir: str) -> None:
    model, phys = load(ddk_dir), load_physics(Path(physics_dir))
    ws = load_windows(ep_dir, "test", 500, model.history - 1)

    def errs(pred: object) -> np.ndarray:
        parts = [
            score_windows(ws.true_states[i : i + 64], ws.controls[i : i + 64], ws.origins[i : i + 64], pred, ws.history[i : i + 64])
            for i in range(0, len(ws.ids), 64)
        ]  # type: ignore[arg-type]
        return np.concatenate(parts)

    true = to_vehicle_frame(np.asarray(ws.true_states, float), np.asarray(ws.origins, float))
    scale = None if model.pose_scale is None else np.asarray(model.pose_scale)
    out = {"bicycle": errs(phys), "ddk": errs(model), "logged, integrated": integrate_pose(true, scale=scale) - true}
    print("step".ljust(24), "  ".join(f"{s:7d}" for s in STEPS))
    for ch, j in (("x", 0), ("y", 1), ("yaw", 2), ("vy", 4), ("yaw_rate", 5)):
        for name, e in out.items():
            print(f"{ch:8s} {name:15s}", _rmse(e, j))


def floor(ep_dir: str) -> None:
    ep = EpisodesFolder(ep_dir)
    fits = {e.id: biases.estimate([e.states]) for e in ep.episodes("test")}
    ws = load_windows(ep, "test", 500, 3)
    true = to_vehicle_frame(np.asarray(ws.true_states, float), np.asarray(ws.origins, float))
    off = true.copy()
    for i, e in enumerate(ws.episodes):
        off[i, :, 4] -= fits[int(e)].vy
        off[i, :, 5] -= fits[int(e)].yaw_rate
    print("step".ljust(24), "  ".join(f"{s:7d}" for s in STEPS))
    for name, s in (("as logged", true), ("biases off", off)):
        e = integrate_pose(s) - true
        print(f"y        {name:15s}", _rmse(e, 1))
        print(f"yaw      {name:15s}", _rmse(e, 2))


def fit(ingested: str, recording: str) -> None:
    folder = IngestedFolder(ingested)
    truth = {e["name"]: e.get("sensor_errors") or {} for e in json.loads(Path(recording).read_text())["episodes"]}
    for stem in folder.logs:
        frame, _ = folder.read_log(stem)
        runs, _ = split_runs(stem, frame)
        b = biases.estimate([r.frame[list(STATE)].to_numpy() for r in runs])
        t = truth.get(stem, {})
        print(
            stem,
            f"yaw rate {b.yaw_rate:+.5f} ± {b.yaw_rate_se:.5f} (recording {t.get('yaw_rate_bias', 0.0):+.5f})",
            f"vy {b.vy:+.4f} ± {b.vy_se:.4f} (recording {t.get('vy_bias', 0.0):+.4f})",
            f"windows {b.windows}",
        )


if __name__ == "__main__":
    what = {"steps": steps, "floor": floor, "fit": fit}[sys.argv[1]]
    what(*sys.argv[2:])
