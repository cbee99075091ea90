# ruff: noqa: E402, B007  (scratch experiment script of docs/2026-12-23-mpc-chatter.md, kept as run)
"""A and B refitted together (one-step least squares on encoded training latents, EDMDc on the learned
features), C_ls refitted on its rollouts: the step response, then the first 8 s of test_ep72 at N = 30."""

import sys

import harness as H
import numpy as np

from ddk.frames import to_vehicle_frame
from ddk.mpc import relative_yaw
from pipeline.track.controllers import Setup, ddk_controller

st, refs = H.setup()
net, norm = st.model, st.normalisation
A0, B0 = np.asarray(net.A, float), np.asarray(net.B, float)
Z, Z1, U = [], [], []
rng = np.random.default_rng(0)
for s, u in st.readout_data:
    if len(s) < 3:
        continue
    # each pair in its own step-0 frame (the model is used that way)
    for k in rng.choice(len(s) - 1, size=min(len(s) - 1, 400), replace=False):
        w = to_vehicle_frame(s[k : k + 2], s[k, :3])
        w[:, 2] = relative_yaw(s[k : k + 2, 2], s[k, 2])
        Z.append(w[0]), Z1.append(w[1]), U.append(u[k])
Zn = np.asarray(net.encode(norm.normalise_state(np.array(Z))[:, None]), float)
Z1n = np.asarray(net.encode(norm.normalise_state(np.array(Z1))[:, None]), float)
Un = norm.normalise_control(np.array(U))
X = np.hstack([Zn, Un])
theta = np.linalg.lstsq(X, Z1n, rcond=None)[0].T
A1, B1 = theta[:, : Zn.shape[1]], theta[:, Zn.shape[1] :]
print(
    "pairs",
    len(X),
    "one-step rmse learned",
    np.sqrt(((Zn @ A0.T + Un @ B0.T - Z1n) ** 2).mean()),
    "refit",
    np.sqrt(((X @ theta.T - Z1n) ** 2).mean()),
)
print("max |eig| learned", np.abs(np.linalg.eigvals(A0)).max(), "refit", np.abs(np.linalg.eigvals(A1)).max())


class Joint:
    def __init__(self, n, A, B):
        self._n, self.A, self.B = n, A, B

    def __getattr__(self, k):
        return getattr(self._n, k)


jm = Joint(net, A1, B1)
js = Setup(st.cfg, st.car, norm, jm, st.readout_data)
C, d, rep = js.readout(30)
print("C_ls rmse (refit model)", rep["rmse_normalised"]["least_squares"])
C0, d0, rep0 = st.readout(30)
print("C_ls rmse (learned)   ", rep0["rmse_normalised"]["least_squares"])
# step response, +0.1 rad at 15 m/s (difference of two rollouts)
for v0 in (10.0, 15.0, 20.0):
    p0, p1 = st.car.make_plant(), st.car.make_plant()
    s0 = np.array(p0.reset(0, 0, 0, v0))
    p1.reset(0, 0, 0, v0)
    du = 0.1
    za = zb = np.zeros(A1.shape[0])
    ua, ub = norm.normalise_control(np.array([0.0, 0.0])), norm.normalise_control(np.array([du, 0.0]))
    out = []
    for k in range(30):
        za, zb = A1 @ za + B1 @ ua, A1 @ zb + B1 @ ub
        pa, pb = p0.step(0.0, 0.0, 0.02), p1.step(du, 0.0, 0.02)
        out.append(((pb[5] - pa[5]) / du, (C @ (zb - za))[5] * norm.state_scale[5] / du))
    o = np.array(out)
    print(f"v={v0} yaw-rate per rad step 10/30: car {o[9, 0]:.4f}/{o[29, 0]:.4f} joint-refit model {o[9, 1]:.4f}/{o[29, 1]:.4f}")
if len(sys.argv) > 1:

    def b(st_, h, r):
        s2 = Setup(st_.cfg, st_.car, norm, jm, st_.readout_data)
        return ddk_controller(s2, h, r)

    H.quick("joint A,B one-step refit", builder=b)
