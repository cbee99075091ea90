# (scratch script of docs/2026-12-24-chatter-cause.md, kept as run)
"""Per reference and Table IX: DDK-MPC runs (track metrics.json files) against a baseline run's ddk and ltv, the
paper's DDK-MPC row and the issue-21 smoothness target (steering rate RMS and HF within 1.5x of LTV-MPC's).

usage: compare.py BASELINE_METRICS NAME=METRICS [NAME=METRICS ...]   (each METRICS a track metrics.json; its 'ddk')
"""

import json
import sys

import numpy as np

PAPER = {"mean": dict(p2p=0.09, lateral=0.04, yaw=0.005, vx=0.02, vy=0.009, yaw_rate=0.006), "max": dict(p2p=0.37, vx=0.26, vy=0.11, yaw_rate=0.06)}
base = json.load(open(sys.argv[1]))["runs"]
runs = {"ddk (baseline)": base["ddk"], "ltv (baseline)": base["ltv"]}
for a in sys.argv[2:]:
    name, path = a.split("=", 1)
    r = json.load(open(path))["runs"]["ddk"]
    runs.setdefault(name, {}).update(r)
cols = ["mean p2p", "mean lateral", "mean yaw", "mean vx", "mean vy", "mean yaw_rate", "max p2p", "max vx", "max vy", "max yaw_rate"]
print(
    "| run | N | reference | p2p mean/max | lat | yaw | vx mean/max | vy mean/max | r mean/max | steer rate RMS (x ltv) | steer HF (x ltv) | step ms |"
)
print("|---|---|---|---|---|---|---|---|---|---|---|---|")
for h in ("30|30", "40|40"):
    for name, by_h in runs.items():
        if h not in by_h:
            continue
        for ref, m in by_h[h].items():
            lt = base["ltv"][h][ref]["smoothness"]
            sm = m["smoothness"]
            M, X = m["mean"], m["max"]
            print(
                f"| {name} | {h[:2]} | {ref} | {M['p2p']:.3f}/{X['p2p']:.3f} | {M['lateral']:.3f} | {M['yaw']:.4f} | {M['vx']:.3f}/{X['vx']:.3f} | "
                f"{M['vy']:.3f}/{X['vy']:.3f} | {M['yaw_rate']:.4f}/{X['yaw_rate']:.3f} | {sm['steer_rate_rms']:.2f} ({sm['steer_rate_rms'] / lt['steer_rate_rms']:.2f}) | "
                f"{sm['steer_hf']:.3f} ({sm['steer_hf'] / lt['steer_hf']:.2f}) | {m['step_ms']['median']:.2f} |"
            )
print()
print("| run | N | " + " | ".join(cols) + " | cells above the paper's row |")
print("|---|---|" + "---|" * (len(cols) + 1))
print("| paper DDK-MPC | 30 | " + " | ".join(f"{PAPER[c.split()[0]].get(c.split()[1], float('nan')):.3f}" for c in cols) + " | |")
for h in ("30|30", "40|40"):
    for name, by_h in runs.items():
        if h not in by_h:
            continue
        rs = list(by_h[h].values())
        vals, above = [], []
        for c in cols:
            st, k = c.split()
            v = float(np.mean([r[st][k] for r in rs])) if st == "mean" else float(np.max([r[st][k] for r in rs]))
            vals.append(v)
            p = PAPER[st].get(k)
            if p is not None and v > p:
                above.append(c)
        print(f"| {name} | {h[:2]} | " + " | ".join(f"{v:.3f}" for v in vals) + f" | {len(above)}: {', '.join(above)} |")
