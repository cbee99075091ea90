# ruff: noqa: E402  (scratch experiment script of docs/2026-12-24-tracking-cells.md, kept as run)
"""As traces.py, but the plant's actuators start settled at the reference's first logged controls (and u_prev with
them), where run_closed_loop starts them at 0 whatever the reference's state.

usage: python start.py TAG N [q_vx q_vy q_r]
"""

import sys
import time

import numpy as np
from harness import setup

import pipeline.track.loop as loop
from pipeline.track.controllers import ddk_controller, ltv_controller
from pipeline.track.loop import tracking_metrics


def run_settled(plant, controller, reference, horizon, fallbacks=None):
    u0 = reference.controls[0] if len(reference.controls) else np.zeros(2)
    reset = plant.reset
    plant.reset = lambda *s: reset(*s, steer_wheel=float(u0[0]), pedal=float(u0[1]))
    real_zeros = np.zeros
    # u_prev = np.zeros(2) in run_closed_loop: the first call of np.zeros there gives u0 instead
    calls = {"n": 0}

    def zeros(*a, **k):
        calls["n"] += 1
        return u0.copy() if calls["n"] == 1 and a == (2,) else real_zeros(*a, **k)

    loop.np.zeros = zeros
    try:
        return loop.run_closed_loop(plant, controller, reference, horizon, fallbacks)
    finally:
        loop.np.zeros = real_zeros


tag, h = sys.argv[1], int(sys.argv[2])
over = {}
if len(sys.argv) > 3:
    over = {"mpc": {"q": (1000.0, 1000.0, 100.0, *map(float, sys.argv[3:6]))}}
st, refs = setup(dict(over))
out = {}
for ref in refs:
    out[f"{ref.name}/ref"] = ref.states
    out[f"{ref.name}/ref_u"] = ref.controls
    for name, b in (("ddk", ddk_controller), ("ltv", ltv_controller)):
        t0 = time.time()
        ctl, fb = b(st, h, ref)
        tr = run_settled(st.car.make_plant(), ctl, ref, h, fb)
        m, e = tracking_metrics(tr, ref)
        out[f"{ref.name}/{name}/s"] = tr.states
        out[f"{ref.name}/{name}/u"] = tr.controls
        sm = m["smoothness"]
        print(
            f"{tag} {name} N={h} {ref.name:20s} u0={np.round(ref.controls[0], 3)} p2p={m['mean']['p2p']:.3f}/{m['max']['p2p']:.3f} lat={m['mean']['lateral']:.3f} "
            f"yaw={m['mean']['yaw']:.4f} vx={m['mean']['vx']:.4f}/{m['max']['vx']:.3f} vy={m['mean']['vy']:.4f}/{m['max']['vy']:.3f} "
            f"r={m['mean']['yaw_rate']:.4f}/{m['max']['yaw_rate']:.3f} rate={sm['steer_rate_rms']:.2f} hf={sm['steer_hf']:.3f} [{time.time() - t0:.0f}s]",
            flush=True,
        )
np.savez(f"traces_{tag}_N{h}.npz", **out)
