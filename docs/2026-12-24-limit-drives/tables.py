"""The tables of docs/2026-12-24-limit-drives.md from finished runs' outputs.

python tables.py table_ix TRACK_METRICS...      Table IX rows of DDK-MPC and LTV-MPC, * above the paper's DDK-MPC row
python tables.py smooth TRACK_METRICS           per reference: DDK-MPC's steering rate and HF share over LTV-MPC's
python tables.py rmse EVALUATE_METRICS...       DDK's and the fitted bicycle's test RMSE at 2 / 4 / 10 s
python tables.py ratios EVALUATE_RATIOS...      DDK over the fitted bicycle, with the interval over the windows
"""

import json
import sys

STATES = ("x", "y", "yaw", "vx", "vy", "yaw_rate")
MAXES = ("p2p", "vx", "vy", "yaw_rate")
MEANS = ("p2p", "lateral", "yaw", "vx", "vy", "yaw_rate")
PAPER = {
    "mean": {"p2p": 0.09, "lateral": 0.04, "yaw": 0.005, "vx": 0.02, "vy": 0.009, "yaw_rate": 0.006},
    "max": {"p2p": 0.37, "vx": 0.26, "vy": 0.11, "yaw_rate": 0.06},
}


def table_ix(path: str) -> None:
    print(path)
    print(f"  {'paper':14}", " ".join(f"{PAPER['mean'][k]:7.4f}" for k in MEANS), " |", " ".join(f"{PAPER['max'][k]:7.4f}" for k in MAXES))
    for row in json.load(open(path))["table_ix"]:
        if row["controller"] in ("ddk", "ltv"):
            cells = [
                " ".join(f"{row[s][k]:6.4f}{'*' if row[s][k] > PAPER[s][k] else ' '}" for k in keys) for s, keys in (("mean", MEANS), ("max", MAXES))
            ]
            print(f"  {row['controller'] + ' ' + row['horizon']:14}", cells[0], " |", cells[1])


def smooth(path: str) -> None:
    runs = json.load(open(path))["runs"]
    for h in ("30|30", "40|40"):
        for ref, a in runs["ddk"][h].items():
            b = runs["ltv"][h][ref]
            rate = a["smoothness"]["steer_rate_rms"] / b["smoothness"]["steer_rate_rms"]
            hf = a["smoothness"]["steer_hf"] / b["smoothness"]["steer_hf"]
            print(
                h,
                ref,
                f"rate {rate:.2f}x hf {hf:.2f}x",
                f"max vy {a['max']['vy']:.3f} (ltv {b['max']['vy']:.3f})",
                f"mean vx {a['mean']['vx']:.4f} (ltv {b['mean']['vx']:.4f})",
            )


def rmse(path: str) -> None:
    m = json.load(open(path))
    for name in ("ddk", "physics"):
        print(path, f"{name:8}", " | ".join(" ".join(f"{m[name][h][c]['rmse']:.4g}" for c in STATES) for h in ("2s", "4s", "10s")))


def ratios(path: str) -> None:
    r = json.load(open(path))["ratios"]
    print(path)
    for h in ("2s", "4s", "10s"):
        v = [r[h][c]["ddk"]["physics"] for c in STATES]
        print(f"  {h:4}", " ".join(f"{c} {x['ratio']:.2f} [{x['lo']:.2f}, {x['hi']:.2f}]" for c, x in zip(STATES, v, strict=True)))


if __name__ == "__main__":
    what = {"table_ix": table_ix, "smooth": smooth, "rmse": rmse, "ratios": ratios}[sys.argv[1]]
    for p in sys.argv[2:]:
        what(p)
