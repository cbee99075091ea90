"""Per-part wall time of the default DDK-MPC step (wrappers, no profiler), best of 3 replays of 400 recorded steps;
saves the replayed controls to /tmp/step/outs_N_TAG.npy to compare trees. (The wrapped names are this tree's;
for 13c63ee the rollout was ddk.mpc_linearised.latent_rollout and the cost ddk.mpc_solver.qp_cost.)
    PYTHONPATH=$WT:$WT/docs/2026-12-24-step-time python parts.py N TAG"""

from __future__ import annotations

import functools
import sys
import time
from collections import defaultdict

import numpy as np
from harness import ddk_tracker, record, replay, setup

import ddk.model as dm
import ddk.mpc as mpc
import ddk.mpc_linearised as ml
import ddk.mpc_problem as mp
import ddk.mpc_solver as ms

acc: dict[str, float] = defaultdict(float)


def wrap(owner, name: str, label: str) -> None:
    f = getattr(owner, name)

    @functools.wraps(f)
    def g(*a, **k):
        t0 = time.perf_counter()
        r = f(*a, **k)
        acc[label] += time.perf_counter() - t0
        return r

    setattr(owner, name, g)


N = int(sys.argv[1])
rec = record(N, 400)
targets = [
    (ml.KinematicTracker, "linearise_readout", "linearise_readout"),
    (dm.KoopmanPredictor, "read_linearised", "  read_linearised"),
    (mp.MpcProblem, "rollout", "  latent_rollout"),
    (mp.MpcProblem, "set_readout", "  set_readout(condense)"),
    (ml.KinematicTracker, "kinematic_outputs", "kinematic_outputs"),
    (ml, "linearise_pose", "  linearise_pose"),
    (ms.MpcSolver, "set_condensed", "set_condensed"),
    (ms, "qp_cost_dense", "  qp_cost"),
    (ms._Daqp, "update_P", "  daqp.update_P"),
    (ms.MpcSolver, "solve", "solve"),
    (dm.KoopmanPredictor, "encode", "encode"),
    (mpc, "in_current_frame", "in_current_frame"),
]
for t in targets:
    wrap(*t)
best = None
for _ in range(3):
    acc.clear()
    outs, times = replay(ddk_tracker(setup, N), rec)
    if best is None or np.median(times) < best[0]:
        best = (float(np.median(times)), dict(acc), len(times), outs)
assert best is not None
med, tot, n, outs = best
print(f"N={N} median step {med * 1e3:.3f} ms; mean per step of each part:")
for k, v in tot.items():
    print(f"  {k:28s} {v / n * 1e3:7.3f} ms")
np.save(f"/tmp/step/outs_{N}_{sys.argv[2] if len(sys.argv) > 2 else 'x'}.npy", outs)
