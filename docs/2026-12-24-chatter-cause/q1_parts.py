# ruff: noqa: E402, B023  (scratch experiment script of docs/2026-12-24-chatter-cause.md, kept as run; each lambda is timed in its own loop pass)
"""The parts of one DDK-MPC control step with output linearised, timed alone (median of 300 calls, ms), N = 30 and 40."""

import time

import harness as H
import numpy as np

from ddk.mpc import latent_rollout
from pipeline.track.controllers import ddk_tracker


def med(f, n=300):
    t = []
    for _ in range(n):
        t0 = time.perf_counter()
        f()
        t.append(time.perf_counter() - t0)
    return 1e3 * float(np.median(t))


st, refs = H.setup({"output": "linearised"})
for N in (30, 40):
    tr = ddk_tracker(st, N)
    m = st.model
    z0 = np.asarray(m.encode(np.zeros((1, 1, 6))))[0]
    ctl = np.zeros((N, 2))
    Z = latent_rollout(tr.model.A, tr.model.B, z0, ctl)
    pb = tr.solver.problem
    S, J = m.read_linearised(Z)
    r = {
        "latent_rollout": med(lambda: latent_rollout(tr.model.A, tr.model.B, z0, ctl)),
        "read_linearised": med(lambda: m.read_linearised(Z)),
        "set_readout (condense)": med(lambda: pb.set_readout(J[1:], S[1:] - np.einsum("imk,ik->im", J[1:], Z[1:]))),
        "kinematic_outputs": med(lambda: tr.kinematic_outputs(z0, np.array([10.0, 0, 0]), np.zeros(2), ctl)),
    }
    Sx, Su, off = tr.kinematic_outputs(z0, np.array([10.0, 0, 0]), np.zeros(2), ctl)
    r["set_condensed (Hessian)"] = med(lambda: tr.solver.set_condensed(Sx, Su, off))
    r["whole step"] = med(lambda: tr.step(np.array([0, 0, 0, 10.0, 0, 0]), np.tile([0, 0, 0, 10.0, 0, 0], (N, 1)), np.zeros(2)), 100)
    print(f"N={N}: " + ", ".join(f"{k} {v:.3f}" for k, v in r.items()), flush=True)
