# ruff: noqa: E402  (scratch experiment script of docs/2026-12-24-chatter-cause.md, kept as run)
"""Q1: the trained model's open-loop yaw-rate prediction over the MPC horizon (30 steps) on TEST windows, read by the
model's own decoder and by C_ls; all windows and the turn entries (|steering change| over the window in the top 10 %);
and the least-squares yaw-rate gain of each read-out's prediction against the truth on the turn entries."""

import harness as H
import numpy as np

from ddk.readout import training_windows
from pipeline.track.stage import EpisodesFolder

st, _ = H.setup()
net, norm = st.model, st.normalisation
A, B = np.asarray(net.A), np.asarray(net.B)
N = 30
C, d, _ = st.readout(N)
test = [(e.states, e.controls) for e in EpisodesFolder("data/episodes").episodes("test")]
Sn, Un = training_windows(norm, test, N, 3000, 5)
z = np.asarray(net.encode(Sn[:, :1]))
Z = [z]
for i in range(N):
    z = z @ A.T + Un[:, i] @ B.T
    Z.append(z)
Z = np.stack(Z, 1)  # (W, N+1, K)
W = len(Z)
dec = norm.denormalise_state(net.decode(Z.reshape(-1, Z.shape[-1])).reshape(W, N + 1, -1))
cls = norm.denormalise_state(Z @ C.T + d)
true = norm.denormalise_state(Sn)
steer = norm.denormalise_control(Un)[..., 0]
dsteer = np.abs(steer[:, -1] - steer[:, 0])
turn = dsteer > np.quantile(dsteer, 0.9)
print(f"{W} test windows of {N} steps; turn entries: |steering change| > {np.quantile(dsteer, 0.9):.2f} rad ({turn.sum()} windows)")
print(
    "| read-out | yaw-rate RMSE all, step 30 [rad/s] | turn entries, step 30 | turn entries: yaw-rate change over the window, fitted slope pred/true |"
)
print("|---|---|---|---|")
for name, P in (("decoder (the model's own)", dec), ("C_ls", cls), ("z[:m] (paper C)", norm.denormalise_state(Z[..., : norm.m]))):
    e = P[:, N, 5] - true[:, N, 5]
    dp, dt = P[turn, N, 5] - P[turn, 0, 5], true[turn, N, 5] - true[turn, 0, 5]
    slope = float(dp @ dt / (dt @ dt))
    print(f"| {name} | {np.sqrt(np.mean(e**2)):.4f} | {np.sqrt(np.mean(e[turn] ** 2)):.4f} | {slope:.2f} |")
