"""DDK against every other model of an evaluate folder: the paired ratio's interval over the windows per horizon and
channel; a cell is lost where the interval lies wholly above 1. Then the ratios and RMSE against the fitted bicycle.

    python verdict.py results/evaluate [more evaluate folders]
"""

import json
import sys

STATES = ("x", "y", "yaw", "vx", "vy", "yaw_rate")
HORIZONS = ("2s", "4s", "10s")


def verdict(path: str) -> None:
    r = json.load(open(f"{path}/ratios.json"))["ratios"]
    m = json.load(open(f"{path}/metrics.json"))
    others = list(r["2s"]["x"]["ddk"])
    print(path, "models:", others)
    lost = [
        f"{h} {c} vs {o}: {x['ratio']:.2f} [{x['lo']:.2f}, {x['hi']:.2f}]"
        for h in HORIZONS
        for o in others
        for c in STATES
        if (x := r[h][c]["ddk"][o])["lo"] > 1
    ]
    print("  lost cells:", len(lost))
    for line in lost:
        print("   ", line)
    for h in HORIZONS:
        x = [r[h][c]["ddk"]["physics"] for c in STATES]
        print(f"  vs physics {h:4}", " ".join(f"{c} {v['ratio']:.2f} [{v['lo']:.2f},{v['hi']:.2f}]" for c, v in zip(STATES, x, strict=True)))
    for n in ("ddk", "physics"):
        print(f"  rmse {n:8}", " | ".join(" ".join(f"{m[n][h][c]['rmse']:.4g}" for c in STATES) for h in HORIZONS))


if __name__ == "__main__":
    for p in sys.argv[1:]:
        verdict(p)
