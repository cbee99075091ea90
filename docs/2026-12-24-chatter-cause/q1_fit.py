# ruff: noqa: E402, B007  (scratch experiment script of docs/2026-12-24-chatter-cause.md, kept as run)
"""Q1 fix candidate: C_ls fitted to the model's OWN decoded output on rollouts with perturbed inputs.

usage: q1_fit.py AMP [quick|none]   AMP = steering/pedal perturbation amplitude, normalised units (0 = logged inputs)
"""

import sys

import harness as H
import numpy as np

from ddk.mpc import fit_readout
from ddk.readout import training_windows

amp = float(sys.argv[1])
mode = sys.argv[2] if len(sys.argv) > 2 else "quick"
st, refs = H.setup()
net, norm = st.model, st.normalisation
A, B = np.asarray(net.A, float), np.asarray(net.B, float)


def perturbed(Un, amp, rng):
    """logged controls + a piecewise-constant offset (holds 5-50 steps, level U(-amp, amp) per control)."""
    W, Hh, n = Un.shape
    out = Un.copy()
    for w in range(W):
        k = 0
        while k < Hh:
            L = int(rng.integers(5, 51))
            out[w, k : k + L] += rng.uniform(-amp, amp, n)
            k += L
    return out


def decoded_fit(N, amp, seed=0):
    Sn, Un = training_windows(norm, st.readout_data, N, 2000, 0)
    rng = np.random.default_rng(seed)
    if amp > 0:
        Un = perturbed(Un, amp, rng)
    z = np.asarray(net.encode(Sn[:, :1]))
    Z = [z]
    for i in range(N):
        z = z @ A.T + Un[:, i] @ B.T
        Z.append(z)
    Zs = np.stack(Z, 1).reshape(-1, A.shape[0])
    Y = net.decode(Zs)
    C, d = fit_readout(Zs, Y, 1e-8)
    rm = np.sqrt(((Zs @ C.T + d - Y) ** 2).mean(0))
    return C, d, rm


for N in (30,):
    C, d, rm = decoded_fit(N, amp)
    print(f"N={N} amp={amp}: fit RMSE vs decode (norm.)", rm.round(4))
    # held-step yaw-rate response at 15 m/s, straight
    p = st.car.make_plant()
    s0 = np.array(p.reset(0.0, 0.0, 0.0, 15.0))
    z0 = np.asarray(net.encode(norm.normalise_state(s0)[None, None, :]))[0]
    C0, d0, _ = st.readout(N)
    for name, (Cm, dm) in (("C_ls", (C0, d0)), ("decoded", (C, d))):
        za, zb = z0.copy(), z0.copy()
        ua, ub = norm.normalise_control(np.array([0.0, 0.0])), norm.normalise_control(np.array([0.5, 0.0]))
        g = []
        for k in range(30):
            za, zb = A @ za + B @ ua, A @ zb + B @ ub
            g.append((norm.denormalise_state(Cm @ zb + dm)[5] - norm.denormalise_state(Cm @ za + dm)[5]) / 0.5)
        print(f"  {name:8s} yaw-rate per rad at step 10/30: {g[9]:.4f}/{g[29]:.4f}")
    if mode == "quick":
        from pipeline.track.controllers import ddk_controller

        def builder(st_, h, ref, C=C, d=d):
            st_._readouts[h] = (C, d, {})  # the decoded-target read-out instead of C_ls
            return ddk_controller(st_, h, ref)

        H.quick(f"decoded amp={amp}", h=N, builder=builder)
