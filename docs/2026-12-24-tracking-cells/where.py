# ruff: noqa: E402  (scratch experiment script of docs/2026-12-24-tracking-cells.md, kept as run)
"""Where the errors of traces_TAG_NN.npz lie: against the logged (INS-noisy) reference and against the plant's true
drive of the same window (data/synth/truth), with the reference's own yaw rate, steering rate and accelerations there.

usage: python where.py traces_TAG_NN.npz
"""

import sys

import numpy as np
import pandas as pd

DT = 0.02
tr = np.load(sys.argv[1])
test = pd.read_parquet("data/episodes/test.parquet")
refs = sorted({k.split("/")[0] for k in tr.files})


def truth_window(name: str, n: int) -> np.ndarray | None:
    if not name.startswith("test_ep"):
        return None
    ep, start = (int(v) for v in name[len("test_ep") :].split("_"))
    g = test[test.episode == ep].iloc[start : start + n]
    truth = pd.read_parquet(f"data/synth/truth/{g.log.iloc[0]}.parquet")
    m = pd.merge_asof(g[["t"]], truth, on="t", direction="nearest", tolerance=0.005)
    return m[["x", "y", "yaw", "vx", "vy", "yaw_rate"]].to_numpy()


for name in refs:
    ref = tr[f"{name}/ref"]
    ref_u = tr[f"{name}/ref_u"]
    true = truth_window(name, len(ref))
    true = ref if true is None else true
    noise = ref[:, 3:] - true[:, 3:]
    print(
        f"== {name}: reference - truth, mean|.| vx/vy/r = "
        + " / ".join(f"{np.abs(noise[:, i]).mean():.4f}" for i in range(3))
        + ", std = "
        + " / ".join(f"{noise[:, i].std():.4f}" for i in range(3))
    )
    steer_rate = np.gradient(ref_u[:, 0], DT) if len(ref_u) else np.zeros(len(ref))
    ay = np.gradient(true[:, 4], DT) + true[:, 3] * true[:, 5]
    rdot = np.gradient(true[:, 5], DT)
    ax = np.gradient(true[:, 3], DT) - true[:, 4] * true[:, 5]
    for c in ("ddk", "ltv"):
        s = tr[f"{name}/{c}/s"]
        for i, k in ((3, "vx"), (4, "vy"), (5, "r")):
            e_ref = np.abs(s[:, i] - ref[:, i])
            e_true = np.abs(s[:, i] - true[:, i])
            j = int(np.argmax(e_ref))
            w = slice(max(j - 25, 0), j + 26)
            print(
                f"  {c} {k}: mean/max vs logged ref {e_ref.mean():.4f}/{e_ref.max():.3f}  vs true drive {e_true.mean():.4f}/{e_true.max():.3f}"
                f"  | argmax t={j * DT:.2f}s: ref vx={true[j, 3]:.1f} r={true[j, 5]:+.3f} max|rdot| +-0.5s={np.abs(rdot[w]).max():.2f} "
                f"max|ay|={np.abs(ay[w]).max():.2f} max|ax|={np.abs(ax[w]).max():.2f} max|steer rate|={np.abs(steer_rate[w]).max() if len(ref_u) else 0:.2f}"
                f" signed err={s[j, i] - ref[j, i]:+.3f}"
            )
    # the whole reference, for scale
    print(
        f"  ref: max|r|={np.abs(true[:, 5]).max():.3f} max|vy|={np.abs(true[:, 4]).max():.3f} max|rdot|={np.abs(rdot).max():.2f} "
        f"max|ay|={np.abs(ay).max():.2f} max|ax|={np.abs(ax).max():.2f} max|steer rate|={np.abs(steer_rate).max():.2f}"
    )
