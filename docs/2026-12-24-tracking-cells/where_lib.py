# ruff: noqa: E402  (scratch experiment script of docs/2026-12-24-tracking-cells.md, kept as run)
"""The plant's true drive (data/synth/truth) of a test reference's window, on the reference's own time stamps."""

import numpy as np
import pandas as pd

_test: list[pd.DataFrame] = []


def truth_window(name: str, n: int) -> np.ndarray | None:
    if not name.startswith("test_ep"):
        return None
    if not _test:
        _test.append(pd.read_parquet("data/episodes/test.parquet"))
    test = _test[0]
    ep, start = (int(v) for v in name[len("test_ep") :].split("_"))
    g = test[test.episode == ep].iloc[start : start + n]
    truth = pd.read_parquet(f"data/synth/truth/{g.log.iloc[0]}.parquet")
    m = pd.merge_asof(g[["t"]], truth, on="t", direction="nearest", tolerance=0.005)
    return m[["x", "y", "yaw", "vx", "vy", "yaw_rate"]].to_numpy()
