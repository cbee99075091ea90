# ruff: noqa: E402  (scratch experiment script of docs/2026-12-24-tracking-cells.md, kept as run)
"""Run ddk and ltv on every reference at horizon N, with mpc overrides; save traces (npz) for the analysis.

usage: python traces.py TAG N [q_vx q_vy q_r]   (run from a folder with models, data, params.yaml)
"""

import sys
import time

import numpy as np
from harness import setup

from pipeline.track.controllers import ddk_controller, ltv_controller
from pipeline.track.loop import run_closed_loop, tracking_metrics

tag, h = sys.argv[1], int(sys.argv[2])
over = {}
if len(sys.argv) > 3:
    q = [1000.0, 1000.0, 100.0, *map(float, sys.argv[3:6])]
    over = {"mpc": {"q": tuple(q)}}
only = sys.argv[6] if len(sys.argv) > 6 else None
st, refs = setup(dict(over))
out = {}
for ref in refs:
    if only and only not in ref.name:
        continue
    out[f"{ref.name}/ref"] = ref.states
    out[f"{ref.name}/ref_u"] = ref.controls
    for name, b in (("ddk", ddk_controller), ("ltv", ltv_controller)):
        t0 = time.time()
        ctl, fb = b(st, h, ref)
        tr = run_closed_loop(st.car.make_plant(), ctl, ref, h, fb)
        m, e = tracking_metrics(tr, ref)
        out[f"{ref.name}/{name}/s"] = tr.states
        out[f"{ref.name}/{name}/u"] = tr.controls
        sm = m["smoothness"]
        print(
            f"{tag} {name} N={h} {ref.name:20s} p2p={m['mean']['p2p']:.3f}/{m['max']['p2p']:.3f} lat={m['mean']['lateral']:.3f} "
            f"yaw={m['mean']['yaw']:.4f} vx={m['mean']['vx']:.4f}/{m['max']['vx']:.3f} vy={m['mean']['vy']:.4f}/{m['max']['vy']:.3f} "
            f"r={m['mean']['yaw_rate']:.4f}/{m['max']['yaw_rate']:.3f} smooth={sm} [{time.time() - t0:.0f}s]",
            flush=True,
        )
np.savez(f"traces_{tag}_N{h}.npz", **out)
