# ruff: noqa  (scratch script of docs/2026-12-24-zero-centred.md, kept as run)
import json, sys

ch = ["x", "y", "yaw", "vx", "vy", "yaw_rate"]
runs = sys.argv[1:]
ms = {r: json.load(open(f"{r}/metrics.json")) for r in runs}
for h in ("2s", "4s", "10s"):
    print(f"-- {h}:", " ".join(f"{c:>9s}" for c in ch))
    for r in runs:
        print(f"{r.split('/')[-1]:>12s} ddk", " ".join(f"{ms[r]['ddk'][h][c]['rmse']:9.5f}" for c in ch))
    r = runs[0]
    print(f"{'':>12s} phys", " ".join(f"{ms[r]['physics'][h][c]['rmse']:9.5f}" for c in ch))
