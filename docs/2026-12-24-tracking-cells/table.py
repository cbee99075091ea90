# ruff: noqa: E402  (scratch experiment script of docs/2026-12-24-tracking-cells.md, kept as run)
"""Table IX (mean of the references' means, max of their maxes) of traces_*.npz files, scored against the logged
reference (as the track stage does) and against the plant's true drive of the same windows (data/synth/truth).

usage: python table.py traces_A.npz [traces_B.npz ...]
"""

import sys

import numpy as np
from where_lib import truth_window

KEYS = ("vx", "vy", "r")
for f in sys.argv[1:]:
    tr = np.load(f)
    refs = sorted({k.split("/")[0] for k in tr.files})
    for c in ("ddk", "ltv"):
        rows = {"logged": [], "true": []}
        rates = []
        for name in refs:
            ref = tr[f"{name}/ref"]
            true = truth_window(name, len(ref))
            true = ref if true is None else true
            s = tr[f"{name}/{c}/s"]
            u = tr[f"{name}/{c}/u"]
            rates.append(float(np.sqrt(np.mean((np.diff(u[:, 0]) / 0.02) ** 2))))
            for kind, r in (("logged", ref), ("true", true)):
                e = np.abs(s[:, 3:] - r[:, 3:])
                p2p = np.hypot(s[:, 0] - r[:, 0], s[:, 1] - r[:, 1])
                rows[kind].append((p2p.mean(), *e.mean(0), p2p.max(), *e.max(0)))
        for kind, v in rows.items():
            a = np.array(v)
            mean, mx = a[:, :4].mean(0), a[:, 4:].max(0)
            print(
                f"{f:28s} {c} vs {kind:6s} mean p2p/vx/vy/r = {mean[0]:.3f} / {mean[1]:.4f} / {mean[2]:.4f} / {mean[3]:.4f}"
                f"   max = {mx[0]:.3f} / {mx[1]:.3f} / {mx[2]:.3f} / {mx[3]:.3f}   steer rate per ref = " + " / ".join(f"{x:.2f}" for x in rates)
            )
