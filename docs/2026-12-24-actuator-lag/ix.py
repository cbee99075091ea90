"""Table IX rows and the smoothness ratios to LTV-MPC of a track metrics.json: ix.py METRICS [CONTROLLERS]."""

import json
import sys

m = json.load(open(sys.argv[1]))
ctls = sys.argv[2].split(",") if len(sys.argv) > 2 else ["ddk", "ltv"]
ch = ["p2p", "lateral", "yaw", "vx", "vy", "yaw_rate"]
paper = {"mean": [0.09, 0.04, 0.005, 0.02, 0.009, 0.006], "max": [0.37, None, None, 0.26, 0.11, 0.06]}
print("ctl N | mean " + " ".join(ch) + " | max p2p vx vy r")
for row in m["table_ix"]:
    if row["controller"] not in ctls:
        continue
    mn = " ".join(f"{row['mean'][c]:.4f}" for c in ch)
    mx = " ".join(f"{row['max'][c]:.3f}" for c in ("p2p", "vx", "vy", "yaw_rate"))
    print(f"{row['controller']} {row['horizon']} | {mn} | {mx} | step {row.get('step_ms', {}).get('median', 0):.2f} ms")
runs = m["runs"]
for h in runs["ddk"]:
    for ref in runs["ddk"][h]:
        d, l = runs["ddk"][h][ref]["smoothness"], runs["ltv"][h][ref]["smoothness"]
        print(
            f"{h} {ref:22s} rate x LTV {d['steer_rate_rms'] / l['steer_rate_rms']:.2f}  HF x LTV {d['steer_hf'] / l['steer_hf']:.2f} (ddk {d['steer_hf']:.4f} ltv {l['steer_hf']:.4f})"
        )
