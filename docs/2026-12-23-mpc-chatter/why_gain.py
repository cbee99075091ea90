# ruff: noqa: E402, B007  (scratch experiment script of docs/2026-12-23-mpc-chatter.md, kept as run)
"""Why the model's steering gain is small: training steering envelope; small-step yaw-rate gain, model vs car, at 10/15/20 m/s."""

import sys

import harness as H
import numpy as np

st, refs = H.setup()
segs = st.readout_data
U = np.vstack([u for _, u in segs])
S = np.vstack([s for s, _ in segs])
a = np.abs(U[:, 0])
rate = np.abs(np.diff(np.concatenate([u[:, 0] for _, u in segs]))) / 0.02
print("train |steer| [rad] p50/p90/p99/max:", np.percentile(a, [50, 90, 99, 100]).round(3))
print("train |steer rate| [rad/s] p50/p90/p99:", np.percentile(rate, [50, 90, 99]).round(3))
print(
    "train |yaw rate| p50/p90/p99:",
    np.percentile(np.abs(S[:, 5]), [50, 90, 99]).round(3),
    " vx p10/50/90:",
    np.percentile(S[:, 3], [10, 50, 90]).round(2),
)
f = np.fft.rfftfreq(len(U), 0.02)
P = np.abs(np.fft.rfft(U[:, 0] - U[:, 0].mean())) ** 2
print("train steer power above 0.5/1/2 Hz:", [round(float(P[f > x].sum() / P[1:].sum()), 4) for x in (0.5, 1, 2)])
N = int(sys.argv[1]) if len(sys.argv) > 1 else 30
C, d, _ = st.readout(N)
net, norm = st.model, st.normalisation
A, B = np.asarray(net.A, float), np.asarray(net.B, float)
Bs = [("learned", B)]
if len(sys.argv) > 2:
    import pickle

    Bs += pickle.load(open(sys.argv[2], "rb"))


def settle(v0):
    p = st.car.make_plant()
    p.reset(0.0, 0.0, 0.0, v0)
    # pedal that holds speed: bisection on 1 s drift
    lo, hi = -0.5, 0.5
    for _ in range(20):
        ped = (lo + hi) / 2
        q = st.car.make_plant()
        q.reset(0.0, 0.0, 0.0, v0)
        for _ in range(50):
            s = q.step(0.0, ped, 0.02)
        lo, hi = (ped, hi) if s[3] < v0 else (lo, ped)
    return ped


def resp(v0, ped, du, Bm, steps=30):
    p0, p1 = st.car.make_plant(), st.car.make_plant()
    s0 = np.array(p0.reset(0.0, 0.0, 0.0, v0))
    p1.reset(0.0, 0.0, 0.0, v0)
    z0 = np.asarray(net.encode(norm.normalise_state(s0)[None, None, :]))[0]
    za, zb = z0.copy(), z0.copy()
    ua, ub = norm.normalise_control(np.array([0.0, ped])), norm.normalise_control(np.array([du, ped]))
    out = []
    for k in range(steps):
        za, zb = A @ za + Bm @ ua, A @ zb + Bm @ ub
        ya, yb = norm.denormalise_state(C @ za + d), norm.denormalise_state(C @ zb + d)
        pa, pb = p0.step(0.0, ped, 0.02), p1.step(du, ped, 0.02)
        # the paper's read-out (first m latent entries) too, same z
        qa, qb = norm.denormalise_state(za[: norm.m]), norm.denormalise_state(zb[: norm.m])
        out.append((pb[5] - pa[5], yb[5] - ya[5], qb[5] - qa[5]))
    return np.array(out)


print(f"yaw-rate response per rad steering wheel at step 10 / 30 (0.2 s / 0.6 s); N={N} C_ls")
for v0 in (10.0, 15.0, 20.0):
    ped = settle(v0)
    for du in (0.02, 0.05, 0.1, 0.5):
        for name, Bm in Bs:
            r = resp(v0, ped, du, Bm)
            g = r / du
            print(
                f"v={v0:4.1f} du={du:4.2f} {name:14s} car {g[9, 0]:.4f}/{g[29, 0]:.4f}  model C_ls {g[9, 1]:.4f}/{g[29, 1]:.4f}"
                f" ratio {g[29, 0] / g[29, 1]:5.1f}  model paper-C {g[9, 2]:.4f}/{g[29, 2]:.4f}",
                flush=True,
            )
