# ruff: noqa: E402, B007  (scratch experiment script of docs/2026-12-23-mpc-chatter.md, kept as run)
"""Experiment harness for issue 21: run ddk / ltv on every reference with settings overridden; print HF fraction and errors."""

import dataclasses

import numpy as np
import torch

torch.set_num_threads(1)
from pathlib import Path

from pipeline.artifacts.models import load_models
from pipeline.config import build_section
from pipeline.track import TrackConfig, hand_made_course, load_test_references, load_training_segments
from pipeline.track.car import tracked_car
from pipeline.track.controllers import Setup, ddk_controller
from pipeline.track.loop import run_closed_loop, tracking_metrics


def hf(u, dt=0.02, f0=2.0):
    from scipy.signal import detrend

    x = detrend(np.asarray(u, float))
    P = np.abs(np.fft.rfft(x)) ** 2
    f = np.fft.rfftfreq(len(x), dt)
    return float(P[f > f0].sum() / max(P[1:].sum(), 1e-300))


def rate_rms(u, dt=0.02):
    return float(np.sqrt(np.mean((np.diff(u) / dt) ** 2)))


_cache = {}


def setup(overrides=None):
    cfg = build_section(TrackConfig, Path("params.yaml"), "track")
    if overrides:
        mpc_over = overrides.pop("mpc", None)
        if mpc_over:
            cfg = dataclasses.replace(cfg, mpc=dataclasses.replace(cfg.mpc, **mpc_over))
        cfg = dataclasses.replace(cfg, **overrides)
    if "base" not in _cache:
        car = tracked_car("suv", Path("models/physics"), Path("data/synth/suv_production_profile.yaml"), cfg.dt_sim)
        net = load_models([Path("models/ddk")], "track")["ddk"]
        refs, norm = load_test_references("data/episodes", cfg)
        refs.append(hand_made_course(dt_sim=cfg.dt_sim, preview_steps=max(cfg.horizons)))
        segs = load_training_segments("data/episodes")
        _cache["base"] = (car, net, refs, norm, segs)
    car, net, refs, norm, segs = _cache["base"]
    return Setup(cfg, car, norm, net, segs), refs


def run(name, horizons=(30, 40), overrides=None, builder=None, only=None, quiet=False):
    st, refs = setup(dict(overrides or {}))
    builder = builder or ddk_controller
    rows = []
    for h in horizons:
        for ref in refs:
            if only and only not in ref.name:
                continue
            ctl, fb = builder(st, h, ref)
            tr = run_closed_loop(st.car.make_plant(), ctl, ref, h, fb)
            m, e = tracking_metrics(tr, ref)
            u = tr.controls
            row = dict(
                name=name,
                h=h,
                ref=ref.name[:14],
                done=m["completed"],
                hf_s=hf(u[:, 0]),
                hf_p=hf(u[:, 1]),
                rr_s=rate_rms(u[:, 0]),
                rr_p=rate_rms(u[:, 1]),
                step=float(np.median(tr.step_time_s)) * 1e3,
                **{f"mean_{k}": v for k, v in m["mean"].items()},
                **{f"max_{k}": v for k, v in m["max"].items()},
            )
            rows.append(row)
            if not quiet:
                print(
                    f"{name:18s} N={h} {row['ref']:14s} ok={int(row['done'])} hf_s={row['hf_s']:.3f} hf_p={row['hf_p']:.3f} rr_s={row['rr_s']:.3f} rr_p={row['rr_p']:.3f} "
                    f"p2p={row['mean_p2p']:.3f}/{row['max_p2p']:.3f} lat={row['mean_lateral']:.3f} yaw={row['mean_yaw']:.4f} vx={row['mean_vx']:.3f}/{row['max_vx']:.3f} "
                    f"vy={row['mean_vy']:.3f}/{row['max_vy']:.3f} r={row['mean_yaw_rate']:.3f}/{row['max_yaw_rate']:.3f} step={row['step']:.2f}ms",
                    flush=True,
                )
    return rows


from pipeline.track.references import Reference


def short_refs(steps=400, which=("test_ep72",)):
    st, refs = setup()
    out = []
    for r in refs:
        if any(w in r.name for w in which):
            full = np.vstack([r.states, r.preview])
            out.append(Reference(r.name + f"_first{steps}", full[:steps], full[steps : steps + 40]))
    return out


def quick(name, overrides=None, h=30, steps=400, which=("test_ep72",), builder=None, keep=None):
    st, _ = setup(dict(overrides or {}))
    builder = builder or ddk_controller
    res = []
    for ref in short_refs(steps, which):
        ctl, fb = builder(st, h, ref)
        tr = run_closed_loop(st.car.make_plant(), ctl, ref, h, fb)
        m, e = tracking_metrics(tr, ref)
        u = tr.controls
        f = np.fft.rfftfreq(len(u), 0.02)
        P = np.abs(np.fft.rfft(u[:, 0] - u[:, 0].mean())) ** 2
        peak = f[1:][np.argmax(P[1:])]
        print(
            f"{name:28s} N={h} {ref.name[:10]} hf_s={hf(u[:, 0]):.3f} rr_s={rate_rms(u[:, 0]):7.2f} hf_p={hf(u[:, 1]):.3f} peak={peak:.2f}Hz p2p={m['mean']['p2p']:.3f} vx={m['mean']['vx']:.3f} vy={m['mean']['vy']:.3f}/{m['max']['vy']:.3f} r={m['mean']['yaw_rate']:.3f}/{m['max']['yaw_rate']:.3f} step={np.median(tr.step_time_s) * 1e3:.1f}ms",
            flush=True,
        )
        if keep is not None:
            keep[name] = tr
        res.append(m)
    return res
