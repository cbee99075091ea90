# ruff: noqa: E402, B007  (scratch experiment script of docs/2026-12-23-mpc-chatter.md, kept as run)
"""The steering -> yaw-rate relation in the training data vs the tracked car: quasi-steady r / (δ v)."""

import harness as H
import numpy as np

st, refs = H.setup()
S = np.vstack([s for s, _ in st.readout_data])
U = np.vstack([u for _, u in st.readout_data])
# quasi-steady samples: steering nearly held over the last 1 s
held = np.zeros(len(U), bool)
off = 0
for s, u in st.readout_data:
    d = np.array([np.ptp(u[max(0, k - 50) : k + 1, 0]) for k in range(len(u))])
    held[off : off + len(u)] = (d < 0.02) & (np.abs(u[:, 0]) > 0.1) & (s[:, 3] > 5)
    off += len(u)
for lo, hi in ((5, 10), (10, 15), (15, 20), (20, 30)):
    sel = held & (S[:, 3] >= lo) & (S[:, 3] < hi)
    k = np.median(S[sel, 5] / U[sel, 0]) if sel.sum() else np.nan
    print(f"data  vx {lo}-{hi}: held-steer samples {sel.sum():6d} median r/δ = {k:.4f} rad/s per rad")
for v0 in (7.5, 12.5, 17.5):
    p = st.car.make_plant()
    p.reset(0, 0, 0, v0)
    for _ in range(150):
        s = p.step(0.5, 0.0, 0.02)
    print(f"car   vx {v0} (start; now {s[3]:.1f}): r/δ after 3 s held 0.5 rad = {s[5] / 0.5:.4f}")
