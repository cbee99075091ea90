# ruff: noqa  (scratch script of docs/2026-12-24-zero-centred.md, kept as run)
import json, numpy as np

ch = ["x", "y", "yaw", "vx", "vy", "yaw_rate"]
runs = {
    "paper": [f"/tmp/cs/paper_s{s}/eval" for s in (0, 1, 2)],
    "zero": ["/tmp/car/results/evaluate", "/tmp/cs/zero_s1/eval", "/tmp/cs/zero_s2/eval"],
}
phys = json.load(open("/tmp/car/results/evaluate/metrics.json"))["physics"]
for h in ("2s", "4s", "10s"):
    print(f"| {h} | " + " | ".join(ch) + " |")
    for tag, rs in runs.items():
        v = np.array([[json.load(open(f"{r}/metrics.json"))["ddk"][h][c]["rmse"] for c in ch] for r in rs])
        print(f"| DDK {tag} | " + " | ".join(f"{m:.4g} ({a:.3g}-{b:.3g})" for m, a, b in zip(v.mean(0), v.min(0), v.max(0))) + " |")
    print("| bicycle | " + " | ".join(f"{phys[h][c]['rmse']:.4g}" for c in ch) + " |")
