"""Splits a user chooses: by time inside logs (guard gaps), pinned logs per split, one log, standstill trim.

Oracles: the written episodes themselves (their times and logs), against the
guarantees the split promises: no evaluation window within a window length of
any training sample, every pinned log only where it was pinned, the counts of
what was dropped add up to the rows read.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from pipeline.artifacts.episodes import EpisodesFolder
from pipeline.episodes.splits import SplitConfig, assign_logs, time_labels
from pipeline.episodes.stage import EpisodesConfig, run_episodes
from pipeline.errors import ConfigError
from tests.helpers.ingested import arc, write_log

BASE = dict(seed=3, min_length_s=2.0, pose_horizon=20, window_steps=50, window_stride=25, history_rows=2)
WINDOW_S = 50 * 0.02


def _cfg(**kw) -> EpisodesConfig:
    return EpisodesConfig(**{**BASE, **kw})


def _long_log(path: Path, rows: int, seed: int = 0) -> Path:
    rng = np.random.default_rng(seed)
    return write_log(path, [arc(rows, rng.uniform(-50, 50), 0.0, rng.uniform(-3, 3), rng.uniform(5, 20), 0.0, rng.uniform(-0.1, 0.1))])


def _splits(out: Path) -> dict[str, pd.DataFrame]:
    return {s: EpisodesFolder(out).split(s) for s in ("train", "val", "test")}


def _min_distance_to_train(out: Path) -> float:
    """Smallest time distance between a training sample and a sample of any evaluation window (same log)."""
    sp = _splits(out)
    win = EpisodesFolder(out).windows()
    best = np.inf
    for split in ("val", "test"):
        eps = {e: g.reset_index(drop=True) for e, g in sp[split].groupby("episode")}
        for w in win[win["split"] == split].itertuples():
            g = eps[w.episode]
            t = g["t"].to_numpy()[w.start : w.start + w.length]
            train_t = sp["train"].loc[sp["train"]["log"] == g["log"].iloc[0], "t"].to_numpy()
            if len(train_t):
                best = min(best, float(np.min(np.abs(train_t[:, None] - t[None, :]))))
    return best


def test_one_log_split_by_time_keeps_a_guard_gap(tmp_path: Path) -> None:
    _long_log(tmp_path / "in" / "only.parquet", rows=3000)  # 60 s, one log
    cfg = _cfg(split={"by": "time", "block_s": 6.0})
    rep = run_episodes(tmp_path / "in", tmp_path / "ep", cfg)
    sp = _splits(tmp_path / "ep")
    assert all(len(sp[s]) for s in sp) and rep["splits"]["test"]["windows"] > 0 and rep["splits"]["val"]["windows"] > 0
    assert {s: rep["splits"][s]["logs"] for s in sp} == {s: ["only"] for s in sp}
    # the guard (default: one window) lies between every evaluation window and the training data
    assert _min_distance_to_train(tmp_path / "ep") >= WINDOW_S - 1e-6
    # no sample in two splits; every row read is in one split or counted as dropped
    t = {s: set(np.round(sp[s]["t"].to_numpy(), 4)) for s in sp}
    assert not (t["train"] & t["val"]) and not (t["train"] & t["test"]) and not (t["val"] & t["test"])
    kept = sum(len(sp[s]) for s in sp)
    assert kept + sum(rep["dropped_samples"].values()) == rep["rows_read"] == 3000
    assert rep["dropped_samples"]["guard_gap"] > 0
    assert rep["split"]["guard_s"] == pytest.approx(WINDOW_S)
    # 10 blocks at 0.7/0.15/0.15: 7 / 2 / 1 blocks (largest remainder, ties to the earlier split)
    sec = rep["split"]["seconds_per_log"]["only"]
    assert sec["train"] > sec["val"] > sec["test"] > 0


def test_a_longer_guard_is_kept_and_a_shorter_one_refused(tmp_path: Path) -> None:
    _long_log(tmp_path / "in" / "only.parquet", rows=4000)
    run_episodes(tmp_path / "in", tmp_path / "ep", _cfg(split={"by": "time", "block_s": 10.0, "guard_s": 3.0}))
    assert _min_distance_to_train(tmp_path / "ep") >= 3.0 - 1e-6
    with pytest.raises(ConfigError, match="shorter than the evaluation window"):
        _cfg(split={"by": "time", "guard_s": 0.5})


def test_chronological_cut_without_blocks(tmp_path: Path) -> None:
    _long_log(tmp_path / "in" / "only.parquet", rows=3000)
    run_episodes(tmp_path / "in", tmp_path / "ep", _cfg(split={"by": "time", "block_s": None}))
    sp = _splits(tmp_path / "ep")
    assert sp["train"]["t"].max() < sp["val"]["t"].min() and sp["val"]["t"].max() < sp["test"]["t"].min()
    assert sp["val"]["t"].min() - sp["train"]["t"].max() >= WINDOW_S - 1e-6
    assert len(sp["train"]) / 3000 == pytest.approx(0.7 - WINDOW_S / 60, abs=0.01)


def test_pinned_train_on_a_test_on_b(tmp_path: Path) -> None:
    for i, name in enumerate(["track_a_1", "track_a_2", "track_b_1", "other"]):
        _long_log(tmp_path / "in" / f"{name}.parquet", rows=2000, seed=i)
    split = {"by": "pinned", "train": ["track_a_*"], "val": ["track_a_2"], "test": "track_b_*", "block_s": 10.0}
    rep = run_episodes(tmp_path / "in", tmp_path / "ep", _cfg(split=split))
    sp = _splits(tmp_path / "ep")
    assert sorted(sp["train"]["log"].unique()) == ["track_a_1", "track_a_2"]
    assert sorted(sp["val"]["log"].unique()) == ["track_a_2"]
    assert sorted(sp["test"]["log"].unique()) == ["track_b_1"]
    # track_a_1 is train only (whole), track_a_2 is cut by time between train and val
    assert len(sp["train"][sp["train"]["log"] == "track_a_1"]) == 2000
    assert set(rep["split"]["seconds_per_log"]["track_a_2"]) == {"train", "val"}
    assert _min_distance_to_train(tmp_path / "ep") >= WINDOW_S - 1e-6
    # a log no pattern names is left out, listed and counted, never silently
    assert rep["logs_not_in_any_split"] == ["other"]
    assert rep["dropped_samples"]["log_not_in_any_split"] == 2000


def test_pinned_needs_every_split() -> None:
    with pytest.raises(ConfigError, match="needs logs for val"):
        _cfg(split={"by": "pinned", "train": ["a"], "test": ["b"]})
    with pytest.raises(ConfigError, match="for by: pinned"):
        _cfg(split={"by": "time", "train": ["a"]})
    with pytest.raises(ConfigError, match="by: must be one of"):
        _cfg(split={"by": "window"})


def test_two_logs_by_log_points_to_the_other_modes(tmp_path: Path) -> None:
    for i in range(2):
        _long_log(tmp_path / "in" / f"l{i}.parquet", rows=2000, seed=i)
    with pytest.raises(ConfigError, match="by: time"):
        run_episodes(tmp_path / "in", tmp_path / "ep", _cfg())


def test_a_log_cut_does_not_depend_on_the_other_logs() -> None:
    cfg = SplitConfig.from_params({"by": "time", "block_s": 5.0}, WINDOW_S)
    t = np.arange(3000) * 0.02
    a = time_labels(t, ("train", "val", "test"), cfg, 1.0, 7, "log_a")
    assert np.array_equal(a, time_labels(t, ("train", "val", "test"), cfg, 1.0, 7, "log_a"))
    assert not np.array_equal(a, time_labels(t, ("train", "val", "test"), cfg, 1.0, 7, "log_b"))
    feeds, _ = assign_logs(["log_a", "log_b"], cfg, 7)
    assert feeds == {"log_a": ("train", "val", "test"), "log_b": ("train", "val", "test")}


def test_standstill_is_trimmed_and_counted(tmp_path: Path) -> None:
    moving = arc(1500, 0, 0, 0, 10.0, 0, 0.02)
    stop = arc(400, 0, 0, 0, 0.05, 0, 0.0)  # 8 s at 0.05 m/s: trimmed
    pause = arc(50, 0, 0, 0, 0.05, 0, 0.0)  # 1 s: a short stop stays (shorter than standstill_s)
    seg = pd.concat([moving, stop, moving.iloc[:700], pause, moving.iloc[:800]], ignore_index=True)
    write_log(tmp_path / "in" / "stops.parquet", [seg])
    cfg = _cfg(split={"by": "time", "block_s": None}, min_speed=0.5, standstill_s=2.0)
    rep = run_episodes(tmp_path / "in", tmp_path / "ep", cfg)
    assert rep["dropped_samples"]["standstill"] == 400
    assert rep["standstill"] == {"min_speed": 0.5, "standstill_s": 2.0, "samples_dropped": 400}
    kept = pd.concat(_splits(tmp_path / "ep").values())
    assert (kept["vx"] < 0.5).sum() == 50  # the short pause
    assert len(kept) + sum(rep["dropped_samples"].values()) == len(seg)
    # off by default: nothing trimmed
    rep0 = run_episodes(tmp_path / "in", tmp_path / "ep0", _cfg(split={"by": "time", "block_s": None}))
    assert rep0["dropped_samples"]["standstill"] == 0
