# ruff: noqa  (scratch experiment script of docs/2026-12-24-smoothed-references.md, kept as run)
import sys

sys.path.insert(0, "/work/main")
import numpy as np
from pathlib import Path
from pipeline.cli._common import load_models
from pipeline.track import hand_made_course

m = load_models([Path("models/ddk")], "track")["ddk"]
hm = hand_made_course(dt_sim=0.002, preview_steps=40)
S, U = hm.states, hm.controls
H = 30
ks = np.arange(0, len(U) - H, 5)
pred = m.predict(S[ks][:, None, :], np.stack([U[k : k + H] for k in ks]))
for k, p in zip(ks, pred):
    e = p[:, 3:] - S[k : k + H + 1, 3:]
    t = k * 0.02
    if 9.0 <= t <= 15 or np.abs(e[:, 1]).max() > 0.08:
        print(
            f"t={t:5.2f} vx={S[k, 3]:5.2f} vy={S[k, 4]:+.3f} r={S[k, 5]:+.3f} sw={U[k, 0]:+.2f} ped={U[k, 1]:+.2f}  30-step max|e| vx {np.abs(e[:, 0]).max():.3f} vy {np.abs(e[:, 1]).max():.3f} r {np.abs(e[:, 2]).max():.3f}"
        )
