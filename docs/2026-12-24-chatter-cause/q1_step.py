# ruff: noqa: E402, B007, B023  (scratch experiment script of docs/2026-12-24-chatter-cause.md, kept as run)
"""Q1: held-step yaw-rate response per rad of steering wheel: car, the model's own read-out (decode), C_ls."""

import sys

import harness as H
import numpy as np

st, refs = H.setup()
N = int(sys.argv[1]) if len(sys.argv) > 1 else 30
C, d, _ = st.readout(N)
net, norm = st.model, st.normalisation
A, B = np.asarray(net.A, float), np.asarray(net.B, float)
m = norm.m


def settle(v0):
    lo, hi = -0.5, 0.5
    for _ in range(20):
        ped = (lo + hi) / 2
        q = st.car.make_plant()
        q.reset(0.0, 0.0, 0.0, v0)
        for _ in range(50):
            s = q.step(0.0, ped, 0.02)
        lo, hi = (ped, hi) if s[3] < v0 else (lo, ped)
    return ped


def resp(v0, ped, du, steps=60):
    p0, p1 = st.car.make_plant(), st.car.make_plant()
    s0 = np.array(p0.reset(0.0, 0.0, 0.0, v0))
    p1.reset(0.0, 0.0, 0.0, v0)
    z0 = np.asarray(net.encode(norm.normalise_state(s0)[None, None, :]))[0]
    za, zb = z0.copy(), z0.copy()
    ua, ub = norm.normalise_control(np.array([0.0, ped])), norm.normalise_control(np.array([du, ped]))
    out = []
    for k in range(steps):
        za, zb = A @ za + B @ ua, A @ zb + B @ ub
        ya, yb = norm.denormalise_state(C @ za + d), norm.denormalise_state(C @ zb + d)
        da, db = norm.denormalise_state(net.decode(za[None])[0]), norm.denormalise_state(net.decode(zb[None])[0])
        sa, sb = norm.denormalise_state(za[:m]), norm.denormalise_state(zb[:m])  # z[:m], the state part
        pa, pb = p0.step(0.0, ped, 0.02), p1.step(du, ped, 0.02)
        out.append((pb[5] - pa[5], db[5] - da[5], yb[5] - ya[5], sb[5] - sa[5]))
    # predict() path (the evaluate stage): the same, through KoopmanPredictor.predict
    U = np.zeros((2, steps, 2))
    U[0, :, 1] = ped
    U[1, :, :] = [du, ped]
    P = net.predict(np.repeat(s0[None, None], 2, 0), U)
    out = np.array(out)
    return out, (P[1, 1:, 5] - P[0, 1:, 5])


print(f"yaw-rate response per rad of steering wheel, step 2 / 5 / 10 / 30 / 60; N={N} C_ls")
print("v du | car | decode | predict() | C_ls | z[:m]")
for v0 in (10.0, 15.0, 20.0):
    ped = settle(v0)
    for du in (0.05, 0.5):
        r, p = resp(v0, ped, du)
        g, gp = r / du, p / du
        f = lambda c: "/".join(f"{g[k, c]:.4f}" for k in (1, 4, 9, 29, 59))  # noqa: E731
        fp = "/".join(f"{gp[k]:.4f}" for k in (1, 4, 9, 29, 59))
        print(f"v={v0:4.1f} du={du:4.2f} | {f(0)} | {f(1)} | {fp} | {f(2)} | {f(3)}", flush=True)
