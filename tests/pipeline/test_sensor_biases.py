"""episodes.sensor_biases: a log's yaw-rate and vy biases fitted against its own pose (pipeline.episodes.biases).

The oracle: exact constant-turn-rate arcs (tests.helpers.ingested.arc, closed-form poses) whose logged yaw rate
and vy carry biases, and a vy gain, set by the test; the fit must give back the biases set."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from pipeline.artifacts.episodes import EpisodesFolder
from pipeline.channels import STATE
from pipeline.episodes import biases
from pipeline.episodes.stage import EpisodesConfig, run_episodes
from tests.helpers.ingested import arc, seal_ingested, write_log


def _segments(rng: np.random.Generator, n: int, rows: int) -> list[pd.DataFrame]:
    """n arcs of `rows` rows, each its own speed, turn rate and sideslip (so the vy offset is told from vy's scale)."""
    return [
        arc(
            rows,
            rng.uniform(-300, 300),
            rng.uniform(-300, 300),
            rng.uniform(-np.pi, np.pi),
            rng.uniform(5, 25),
            rng.uniform(-0.4, 0.4),
            rng.uniform(-0.3, 0.3),
        )
        for _ in range(n)
    ]


def _logged(seg: pd.DataFrame, yaw_rate_bias: float, vy_gain: float, vy_bias: float) -> pd.DataFrame:
    out = seg.copy()
    out["yaw_rate"] = seg["yaw_rate"] + yaw_rate_bias
    out["vy"] = vy_gain * seg["vy"] + vy_bias
    return out


def _states(segs: list[pd.DataFrame]) -> list[np.ndarray]:
    return [s[list(STATE)].to_numpy(np.float64) for s in segs]


def test_the_biases_set_are_the_biases_fitted() -> None:
    segs = _segments(np.random.default_rng(0), 8, 500)
    fit = biases.estimate(_states([_logged(s, -0.0027, 0.95, 0.021) for s in segs]))
    assert fit.yaw_rate == pytest.approx(-0.0027, abs=1e-9)  # a constant turn rate: the trapezoid is exact
    assert fit.vy == pytest.approx(0.021, abs=1e-4)
    assert fit.vy_scale == pytest.approx(1 / 0.95, rel=1e-3)
    assert fit.vx_scale == pytest.approx(1.0, abs=1e-3)
    assert fit.windows == 8 * (499 // 100)  # non-overlapping 2 s windows inside each arc
    assert fit.yaw_rate_se < 1e-6 and fit.vy_se < 1e-3


def test_unbiased_sensors_give_no_bias() -> None:
    fit = biases.estimate(_states(_segments(np.random.default_rng(1), 6, 400)))
    assert abs(fit.yaw_rate) < 1e-9 and abs(fit.vy) < 1e-4
    assert fit.vy_scale == pytest.approx(1.0, rel=1e-3)


def test_too_little_driving_is_not_fitted() -> None:
    segs = _segments(np.random.default_rng(2), 2, 450)  # 2 x 4 windows: 8 < MIN_WINDOWS
    with pytest.raises(biases.NotFitted, match="8 windows of 2 s"):
        biases.estimate(_states(segs))


def test_a_log_without_lateral_motion_is_not_fitted() -> None:
    """Straight at vy 0: no vy to tell the offset from the scale by (the offset's own column is there, vy's is 0)."""
    segs = [arc(600, 10.0 * k, 0.0, 0.2 * k, 12.0, 0.0, 0.0) for k in range(4)]
    with pytest.raises(biases.NotFitted, match="cannot tell the vy offset"):
        biases.estimate(_states(segs))


def test_a_position_jump_is_not_made_a_correction() -> None:
    """A 5 m jump of x inside one run (a clock slip the gridder did not cut): the fit is refused, not applied to every row."""
    segs = [_logged(s, 0.002, 0.96, 0.01) for s in _segments(np.random.default_rng(3), 8, 500)]
    segs[3].loc[250:, "x"] += 5.0
    with pytest.raises(biases.NotFitted, match="disagree by more than sensor noise"):
        biases.estimate(_states(segs))


CFG = EpisodesConfig(seed=3, min_length_s=2.0, pose_horizon=20, window_steps=50, window_stride=25, history_rows=2)


def _write(folder: Path, drives: dict[str, tuple[float, float, int]]) -> dict[str, list[pd.DataFrame]]:
    """Logs named by `drives`: (yaw-rate bias, vy bias, arcs); their true arcs returned."""
    truth = {}
    for k, (name, (b_r, b_v, n)) in enumerate(drives.items()):
        segs = _segments(np.random.default_rng(10 + k), n, 400)
        truth[name] = segs
        write_log(folder / f"{name}.parquet", [_logged(s, b_r, 0.96, b_v) for s in segs], seal=False)
    seal_ingested(folder)
    return truth


def test_the_stage_takes_each_logs_biases_off_and_reports_them(tmp_path: Path) -> None:
    drives = {"a": (0.003, -0.02, 5), "b": (-0.002, 0.015, 5), "c": (0.0015, 0.025, 5), "d": (-0.003, -0.01, 5), "short": (0.002, 0.02, 1)}
    truth = _write(tmp_path / "in", drives)
    rep = run_episodes(tmp_path / "in", tmp_path / "ep", dataclasses.replace(CFG, sensor_biases=True))
    fits = rep["sensor_biases"]
    assert fits["short"] == {"not_fitted": "3 windows of 2 s in its gap-free runs, fewer than 15"}
    ep = EpisodesFolder(tmp_path / "ep")
    df = pd.concat([ep.split(s) for s in ("train", "val", "test")])
    for name, (b_r, b_v, _) in drives.items():
        rows = df[df["log"] == name].sort_values("t")
        true = pd.concat(truth[name])
        if name == "short":  # kept as logged
            assert np.allclose(rows["yaw_rate"].to_numpy(), true["yaw_rate"].to_numpy() + b_r)
            continue
        assert fits[name]["yaw_rate_rad_s"] == pytest.approx(b_r, abs=1e-9)
        assert fits[name]["vy_m_s"] == pytest.approx(b_v, abs=1e-4)
        assert np.allclose(rows["yaw_rate"].to_numpy(), true["yaw_rate"].to_numpy(), atol=1e-9)
        assert np.allclose(rows["vy"].to_numpy(), 0.96 * true["vy"].to_numpy(), atol=1e-4)  # the gain stays: a model's pose scale


def test_switched_off_the_values_stay_as_logged(tmp_path: Path) -> None:
    assert EpisodesConfig().sensor_biases is True  # the default
    truth = _write(tmp_path / "in", {"a": (0.003, -0.02, 3), "b": (-0.002, 0.015, 3), "c": (0.001, 0.01, 3)})
    rep = run_episodes(tmp_path / "in", tmp_path / "ep", dataclasses.replace(CFG, sensor_biases=False))
    assert "sensor_biases" not in rep
    df = EpisodesFolder(tmp_path / "ep").split("train")
    for name, g in df.groupby("log"):
        assert np.allclose(
            np.sort(g["yaw_rate"].to_numpy()),
            np.sort(pd.concat(truth[str(name)])["yaw_rate"].to_numpy() + {"a": 0.003, "b": -0.002, "c": 0.001}[str(name)]),
        )


def test_the_cli_says_what_it_took_off(tmp_path: Path) -> None:
    from typer.testing import CliRunner

    from pipeline.cli import app

    _write(tmp_path / "in", {"a": (0.003, -0.02, 5), "b": (-0.002, 0.015, 5), "c": (0.001, 0.01, 5), "short": (0.002, 0.02, 1)})
    params = tmp_path / "params.yaml"
    params.write_text(
        "episodes:\n  seed: 3\n  min_length_s: 2.0\n  pose_horizon: 20\n  window_steps: 50\n  window_stride: 25\n  sensor_biases: true\n"
    )
    res = CliRunner().invoke(app, ["episodes", "--ingested", str(tmp_path / "in"), "--out", str(tmp_path / "ep"), "--params", str(params)])
    assert res.exit_code == 0, res.output
    said = " ".join(res.output.split())  # the console wraps long lines
    assert (
        "sensor biases taken off 3 of 4 logs: yaw rate -0.0020 .. +0.0030 rad/s, vy -0.0200 .. +0.0150 m/s; 1 kept as logged (report.json says why)"
        in said
    )
