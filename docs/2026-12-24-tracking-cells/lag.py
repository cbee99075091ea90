# ruff: noqa: E402  (scratch experiment script of docs/2026-12-24-tracking-cells.md, kept as run)
"""Is the hand-made course's vy / yaw-rate error a lag? Per window, the time shift tau that best lines the car's
trace up with the reference's (car(t) ~ ref(t - tau)), and the error left after it; the error's share by segment.

usage: python lag.py traces_TAG_NN.npz
"""

import sys

import numpy as np

tr = np.load(sys.argv[1])
name = "hand_made_two_bends"
ref = tr[f"{name}/ref"]
t = np.arange(len(ref)) * 0.02
for c in ("ddk", "ltv"):
    s = tr[f"{name}/{c}/s"]
    for lo, hi, what in (
        (0, 3, "straight 20 m/s"),
        (3, 8, "stop-and-turn, left bend"),
        (8, 10.5, "straight"),
        (10.5, 14, "braked right bend"),
        (14, 30, "rest"),
    ):
        w = (t >= lo) & (t < hi)
        idx = np.flatnonzero(w)
        out = []
        for i, k in ((3, "vx"), (4, "vy"), (5, "r")):
            e0 = np.abs(s[idx, i] - ref[idx, i])
            best = min(range(-10, 11), key=lambda d: np.mean(np.abs(s[idx, i] - ref[np.clip(idx - d, 0, len(ref) - 1), i])))
            e1 = np.abs(s[idx, i] - ref[np.clip(idx - best, 0, len(ref) - 1), i])
            out.append(
                f"{k} mean/max {e0.mean():.4f}/{e0.max():.3f} share {e0.sum() / np.abs(s[:, i] - ref[:, i]).sum():.2f} lag {best * 20:+d} ms -> {e1.mean():.4f}/{e1.max():.3f}"
            )
        print(f"{c} {lo:4.1f}-{hi:4.1f} s {what:25s} " + " | ".join(out))
