# ruff: noqa: E402  (scratch experiment script of docs/2026-12-24-tracking-cells.md, kept as run)
"""Table IX rows of `ddk track` metrics.json files, with the per-reference steering rate against LTV-MPC's.

usage: python ix.py metrics.json [...]
"""

import json
import sys

for f in sys.argv[1:]:
    m = json.load(open(f))
    for row in m["table_ix"]:
        a, b = row["mean"], row["max"]
        c, h = row["controller"], row["horizon"]
        runs = m["runs"][c][h]
        ltv = m["runs"].get("ltv", {}).get(h, {})
        ratio = " / ".join(f"{r['smoothness']['steer_rate_rms'] / ltv[k]['smoothness']['steer_rate_rms']:.2f}" for k, r in runs.items() if k in ltv)
        print(
            f"{f:22s} {c:14s} {h} mean p2p {a['p2p']:.3f} lat {a['lateral']:.3f} yaw {a['yaw']:.4f} vx {a['vx']:.4f} vy {a['vy']:.4f} r {a['yaw_rate']:.4f}"
            f" | max p2p {b['p2p']:.3f} vx {b['vx']:.3f} vy {b['vy']:.3f} r {b['yaw_rate']:.3f} | steer rate x LTV {ratio}"
        )
