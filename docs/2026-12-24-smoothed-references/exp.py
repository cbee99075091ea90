# ruff: noqa  (scratch experiment script of docs/2026-12-24-smoothed-references.md, kept as run)
"""Experiment: DDK-MPC / LTV-MPC on SG-smoothed references, scored against the used reference and the truth."""

import dataclasses, json, sys
import numpy as np, pandas as pd
from scipy.signal import savgol_filter

sys.path.insert(0, "/work/main")
from pipeline.config import build_section
from pipeline.track import TrackConfig, hand_made_course, load_test_references, load_training_segments, run_track
from pipeline.track.car import tracked_car
from pipeline.track.references import Reference
from pipeline.track.loop import tracking_metrics
from pipeline.cli._common import load_models
from pathlib import Path

mode = sys.argv[1]  # logged | smooth
window = float(sys.argv[2]) if len(sys.argv) > 2 else 0.5
ctls = tuple(sys.argv[3].split(",")) if len(sys.argv) > 3 else ("ddk", "ltv")
import os

cfg = build_section(TrackConfig, Path(os.environ.get("PARAMS", "params.yaml")), "track")
cfg = dataclasses.replace(cfg, controllers=ctls, compare_outputs=False, workers=2)
car = tracked_car("suv", None, Path(os.environ["PROFILE"]) if os.environ.get("PROFILE") else None, cfg.dt_sim, None)
net = load_models([Path(os.environ.get("MODEL", "models/ddk"))], "track")["ddk"]
# the references as logged (the stage smooths them since 1d94241: smoothing here again would smooth twice)
refs, norm = load_test_references("data/episodes", dataclasses.replace(cfg, reference_smoothing_s=0.0))
test = pd.read_parquet("data/episodes/test.parquet")


def truth_of(name, n, extra=0):
    ep, start = (int(v) for v in name[len("test_ep") :].split("_"))
    g = test[test.episode == ep].iloc[start : start + n + extra]
    tr = pd.read_parquet(f"data/synth/truth/{g.log.iloc[0]}.parquet")
    m = pd.merge_asof(g[["t"]], tr, on="t", direction="nearest", tolerance=0.005)
    return m[["x", "y", "yaw", "vx", "vy", "yaw_rate"]].to_numpy()


def smooth(a):
    if len(a) < 2:
        return a
    n = int(round(window / 0.02)) | 1
    a = a.copy()
    a[:, 2] = np.unwrap(a[:, 2])
    return savgol_filter(a, min(n, len(a) - (1 - len(a) % 2)), 3, axis=0, mode="interp")


truths = {}
out = []
for r in refs:
    full = np.vstack([r.states, r.preview])
    truths[r.name] = truth_of(r.name, len(r.states))
    if mode == "smooth":
        f = smooth(full)
        r = Reference(r.name, f[: len(r.states)], f[len(r.states) :], r.controls)
    elif mode == "truth":
        f = truth_of(r.name, len(r.states), len(r.preview))
        r = Reference(r.name, f[: len(r.states)], f[len(r.states) :], r.controls)
    out.append(r)
    d = r.states - truths[r.name]
    print(r.name, "ref-truth mean|.| vx vy r:", np.abs(d[:, 3:]).mean(0).round(4), "p2p", np.hypot(d[:, 0], d[:, 1]).mean().round(4))
hm = hand_made_course(dt_sim=cfg.dt_sim, preview_steps=max(cfg.horizons))
truths[hm.name] = hm.states
if mode == "smooth" and len(sys.argv) > 4 and sys.argv[4] == "all":
    f = smooth(np.vstack([hm.states, hm.preview]))
    hm = Reference(hm.name, f[: len(hm.states)], f[len(hm.states) :], hm.controls)
    d = hm.states - truths[hm.name]
    print(hm.name, "ref-truth mean|.|", np.abs(d[:, 3:]).mean(0).round(4), np.abs(d[:, 3:]).max(0).round(4))
out.append(hm)
segments = load_training_segments("data/episodes")
metrics, traces = run_track(out, cfg, model=net, normalisation=norm, readout_data=segments, car=car)
cols = ["p2p", "lateral", "yaw", "vx", "vy", "yaw_rate"]
res = {}
for ctl, byh in traces.items():
    for h, byr in byh.items():
        for scored in ("used", "truth"):
            means, maxs, rates, hf = [], [], [], []
            for name, (trace, errs) in byr.items():
                ref = next(r for r in out if r.name == name)
                if scored == "truth":
                    ref = Reference(name, truths[name], ref.preview, ref.controls)
                m, _ = tracking_metrics(trace, ref)
                means.append([m["mean"][c] for c in cols])
                maxs.append([m["max"][c] for c in cols])
                rates.append(round(m["smoothness"]["steer_rate_rms"], 3))
            mean = np.mean(means, 0)
            mx = np.max(maxs, 0)
            res[f"{ctl} {h} {scored}"] = dict(
                mean=mean.tolist(), max=mx.tolist(), per_ref_max=np.array(maxs).tolist(), per_ref_mean=np.array(means).tolist(), rates=rates
            )
            print(f"{ctl:5s} {h} vs {scored:5s} mean", " ".join(f"{v:.4f}" for v in mean), "| max", " ".join(f"{v:.3f}" for v in mx))
json.dump(res, open(f"/tmp/smooth/res_{mode}_{window}.json", "w"), indent=1)
