# ruff: noqa  (scratch analysis script of docs/2026-12-24-zero-centred.md, kept as run)
"""DDK's and the fitted bicycle's 2 s yaw-rate RMSE over the test windows, binned by the window's mean speed and
mean |yaw rate| (results/evaluate/windows.csv of a run, its data/episodes/test.parquet). Run from the run's folder."""

import numpy as np
import pandas as pd

w = pd.read_csv("results/evaluate/windows.csv")
t = pd.read_parquet("data/episodes/test.parquet")
g = {e: d.reset_index(drop=True) for e, d in t.groupby("episode")}


def stats(r):
    d = g[r.episode].iloc[int(r.start) : int(r.start) + 100]
    return pd.Series({"v": d.vx.mean(), "absr": d.yaw_rate.abs().mean()})


ww = w[(w.horizon_s == 2) & w.model.isin(["ddk", "physics"])].copy()
s = ww.drop_duplicates("window").set_index("window").apply(stats, axis=1)
p = ww.pivot(index="window", columns="model", values="yaw_rate").join(s)
p["vbin"] = pd.cut(p.v, [0, 6, 10, 14, 18, 30])
p["rbin"] = pd.cut(p.absr, [0, 0.02, 0.05, 0.1, 1])
for b in ("vbin", "rbin"):
    q = p.groupby(b, observed=True).apply(
        lambda d: pd.Series({"n": len(d), "ddk_rms": np.sqrt((d.ddk**2).mean()), "phys_rms": np.sqrt((d.physics**2).mean())})
    )
    q["x"] = q.ddk_rms / q.phys_rms
    print(q.round(5))
