"""Episodes stage: split by log, seeded determinism, train-only normalisation, drops counted, windows."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow.parquet as pq
import pytest
from typer.testing import CliRunner

from ddk.frames import to_vehicle_frame
from ddk.normalise import Normalisation
from pipeline.artifacts.episodes import EpisodesFolder
from pipeline.episodes.stage import EpisodesConfig, pose_window_bounds, run_episodes, split_logs, train_pose_windows
from pipeline.errors import ConfigError, InputError
from tests.helpers.ingested import arc, make_logs, seal_ingested, write_log

CFG = EpisodesConfig(
    seed=3,
    min_length_s=2.0,
    pose_horizon=20,
    window_steps=50,
    window_stride=25,
    history_rows=2,
    offsets={"dx": 2.0, "dy": 1.0, "dpsi_deg": 20.0},  # type: ignore[arg-type]  # the config validates a mapping into FrameOffsets
)


@pytest.fixture()
def ingested(tmp_path: Path) -> Path:
    make_logs(tmp_path / "ingested", n_logs=7, rows=200)
    return tmp_path / "ingested"


def _all(out: Path) -> pd.DataFrame:
    return pd.concat([EpisodesFolder(out).split(s).assign(split=s) for s in ("train", "val", "test")], ignore_index=True)


def test_split_is_by_log_and_every_split_has_one(ingested: Path, tmp_path: Path) -> None:
    rep = run_episodes(ingested, tmp_path / "ep", CFG)
    df = _all(tmp_path / "ep")
    splits_of_log = df.groupby("log")["split"].nunique()
    assert (splits_of_log == 1).all()
    assert sorted(df["log"].unique()) == [f"log{i:02d}" for i in range(7)]
    for s in ("train", "val", "test"):
        assert len(rep["splits"][s]["logs"]) >= 1
        assert rep["splits"][s]["samples"] == len(EpisodesFolder(tmp_path / "ep").split(s))
    # episode ids are unique across splits and each episode is one log segment, 20 ms steps
    assert df.groupby("episode")["split"].nunique().max() == 1
    for _, g in df.groupby("episode"):
        assert g["log"].nunique() == 1 and g["segment"].nunique() == 1
        assert np.allclose(np.diff(g["t"].to_numpy()), 0.02, atol=1e-6)
    # 7 logs at 0.7/0.15/0.15: 1 each, then the 4 left by largest remainder -> 5/1/1
    assert [len(rep["splits"][s]["logs"]) for s in ("train", "val", "test")] == [5, 1, 1]


def test_split_counts_follow_fractions() -> None:
    logs = [f"l{i}" for i in range(20)]
    out = split_logs(logs, {"train": 0.7, "val": 0.15, "test": 0.15}, seed=1)
    assert [len(out[s]) for s in ("train", "val", "test")] == [14, 3, 3]
    assert sorted(sum(out.values(), [])) == sorted(logs)
    assert split_logs(logs, {"train": 0.7, "val": 0.15, "test": 0.15}, seed=1) == out
    assert split_logs(logs, {"train": 0.7, "val": 0.15, "test": 0.15}, seed=2) != out


def test_fewer_than_three_logs_is_a_config_error(tmp_path: Path) -> None:
    make_logs(tmp_path / "in", n_logs=2, rows=200)
    with pytest.raises(ConfigError, match="at least 3"):
        run_episodes(tmp_path / "in", tmp_path / "ep", CFG)


def test_seeded_determinism(ingested: Path, tmp_path: Path) -> None:
    run_episodes(ingested, tmp_path / "a", CFG)
    run_episodes(ingested, tmp_path / "b", CFG)
    for name in ("train.parquet", "val.parquet", "test.parquet", "windows.parquet"):
        assert pq.read_table(tmp_path / "a" / name).equals(pq.read_table(tmp_path / "b" / name))
    for name in ("normalisation.json", "report.json"):
        assert (tmp_path / "a" / name).read_text() == (tmp_path / "b" / name).read_text()
    other = EpisodesConfig(**{**CFG.__dict__, "seed": 4})
    run_episodes(ingested, tmp_path / "c", other)
    assert not EpisodesFolder(tmp_path / "a").windows()[["dx", "dy", "dpsi"]].equals(EpisodesFolder(tmp_path / "c").windows()[["dx", "dy", "dpsi"]])


def test_normalisation_uses_train_only(ingested: Path, tmp_path: Path) -> None:
    rep = run_episodes(ingested, tmp_path / "a", CFG)
    # Scale velocities and controls of every val/test log: the stats must not move.
    for log in rep["splits"]["val"]["logs"] + rep["splits"]["test"]["logs"]:
        path = ingested / f"{log}.parquet"
        table = pq.read_table(path)
        df = table.to_pandas()
        df[["vx", "vy", "yaw_rate", "steer", "pedal"]] *= 10.0
        df["x"] *= 5.0
        pq.write_table(pa_table(df, table.schema.metadata), path)
    seal_ingested(ingested)
    rep2 = run_episodes(ingested, tmp_path / "b", CFG)
    assert [rep2["splits"][s]["logs"] for s in ("train", "val", "test")] == [rep["splits"][s]["logs"] for s in ("train", "val", "test")]
    assert (tmp_path / "a" / "normalisation.json").read_text() == (tmp_path / "b" / "normalisation.json").read_text()
    # and they are the train min/max (velocities to [-2, 2], controls to [-1, 1]): vx and pedal span their bounds,
    # the zero-centred lateral channels (episodes.zero_centred) keep 0 at 0 and reach a bound with their largest |.|
    norm = Normalisation.load(tmp_path / "a" / "normalisation.json")
    train = EpisodesFolder(tmp_path / "a").split("train")
    v = norm.normalise_state(train[["x", "y", "yaw", "vx", "vy", "yaw_rate"]].to_numpy())[:, 3:]
    u = norm.normalise_control(train[["steer", "pedal"]].to_numpy())
    assert np.isclose(v[:, 0].min(), -2) and np.isclose(v[:, 0].max(), 2)
    assert np.isclose(u[:, 1].min(), -1) and np.isclose(u[:, 1].max(), 1)
    assert np.allclose(np.abs(v[:, 1:]).max(axis=0), 2) and np.isclose(np.abs(u[:, 0]).max(), 1)
    assert list(norm.state_center[4:]) == [0.0, 0.0] and norm.control_center[0] == 0.0
    assert norm.control_names == ("steer", "pedal")
    # with none zero-centred, the paper's midpoints: every channel spans both bounds
    paper = Normalisation.from_dict(run_episodes_norm(ingested, tmp_path / "c", dataclasses.replace(CFG, zero_centred=())))
    v = paper.normalise_state(train[["x", "y", "yaw", "vx", "vy", "yaw_rate"]].to_numpy())[:, 3:]
    u = paper.normalise_control(train[["steer", "pedal"]].to_numpy())
    assert np.allclose(v.min(axis=0), -2) and np.allclose(v.max(axis=0), 2)
    assert np.allclose(u.min(axis=0), -1) and np.allclose(u.max(axis=0), 1)


def test_a_zero_centred_channel_the_episodes_lack_is_refused(ingested: Path, tmp_path: Path) -> None:
    with pytest.raises(
        ConfigError, match=r"episodes.zero_centred names \['accel'\], which these episodes do not have \(controls: \['steer', 'pedal'\]\)"
    ):
        run_episodes(ingested, tmp_path / "a", dataclasses.replace(CFG, zero_centred=("vy", "accel")))


def run_episodes_norm(ingested: Path, out: Path, cfg: EpisodesConfig) -> dict:
    run_episodes(ingested, out, cfg)
    return json.loads((out / "normalisation.json").read_text())


def pa_table(df: pd.DataFrame, metadata: dict | None):
    import pyarrow as pa

    t = pa.Table.from_pandas(df, preserve_index=False)
    return t.replace_schema_metadata({**(t.schema.metadata or {}), **(metadata or {})})


def test_pose_normalisation_bounds_every_offset_draw(ingested: Path, tmp_path: Path) -> None:
    run_episodes(ingested, tmp_path / "ep", CFG)
    norm = Normalisation.load(tmp_path / "ep" / "normalisation.json")
    train = EpisodesFolder(tmp_path / "ep").split("train")
    rng = np.random.default_rng(0)
    worst = np.zeros(3)
    for _, g in train.groupby("episode"):
        s = g[["x", "y", "yaw", "vx", "vy", "yaw_rate"]].to_numpy()
        for start in range(0, len(s) - CFG.pose_horizon, 5):
            w = s[start : start + CFG.pose_horizon + 1]
            for _ in range(20):
                off = rng.uniform(-1, 1, 3) * [CFG.dx, CFG.dy, CFG.dpsi]
                local = to_vehicle_frame(w, w[0, :3] + off)
                worst = np.maximum(worst, np.abs(norm.normalise_state(local)[:, :3]).max(axis=0))
    assert (worst <= 2.0 + 1e-12).all()
    assert (worst > 1.2).all()  # conservative but not wildly loose


def test_pose_bound_rotation_part_is_exact() -> None:
    rng = np.random.default_rng(5)
    local = rng.normal(size=(40, 15, 3)) * [10, 3, 0.4]
    dpsi = np.deg2rad(25)
    bound = pose_window_bounds(local, 0.0, 0.0, dpsi)  # no translation: the rotation max is exact
    cs = np.linspace(-dpsi, dpsi, 20001)
    xi, eta = local[..., 0, None], local[..., 1, None]
    bx = np.abs(np.cos(cs) * xi + np.sin(cs) * eta).max(axis=(1, 2))
    by = np.abs(-np.sin(cs) * xi + np.cos(cs) * eta).max(axis=(1, 2))
    assert np.allclose(bound[:, 0], bx, rtol=1e-6) and np.allclose(bound[:, 1], by, rtol=1e-6)
    assert np.allclose(bound[:, 2], np.abs(local[..., 2]).max(axis=1) + dpsi)


def test_pose_windows_start_in_their_first_pose() -> None:
    s = arc(60, 10, -4, 2.0, 8, 0.2, 0.1).to_numpy()[:, 1:7]
    w = train_pose_windows(s, 20, 5)
    assert w.shape == (8, 21, 3)  # starts 0, 5, ..., 35 (start + 21 <= 60)
    assert np.allclose(w[:, 0], 0, atol=1e-9)


def test_short_and_non_finite_are_dropped_and_counted(tmp_path: Path) -> None:
    make_logs(tmp_path / "in", n_logs=4, rows=200)
    # a fifth log: one good segment, one too short (80 rows < 100), one with a NaN row in the middle
    bad = arc(150, 0, 0, 0.3, 10, 0, 0.05)
    bad.loc[70, "vy"] = np.nan  # splits into runs of 70 and 79 rows: both too short
    write_log(tmp_path / "in" / "log99.parquet", [arc(200, 5, 5, 1.0, 7, 0, -0.1), arc(80, 0, 0, 0, 5, 0, 0), bad])
    rep = run_episodes(tmp_path / "in", tmp_path / "ep", CFG)
    assert CFG.min_rows == 100
    assert rep["dropped_segments"]["shorter_than_min_length"] == 3
    assert rep["dropped_samples"] == {
        "non_finite": 1,
        "shorter_than_min_length": 80 + 70 + 79,
        "standstill": 0,
        "guard_gap": 0,
        "log_not_in_any_split": 0,
    }
    df = _all(tmp_path / "ep")
    assert len(df) == 4 * 2 * 200 + 200
    assert df.groupby("episode").size().min() >= CFG.min_rows
    assert np.isfinite(df[["x", "y", "yaw", "vx", "vy", "yaw_rate", "steer", "pedal"]].to_numpy()).all()
    assert rep["rows_read"] == 4 * 2 * 200 + 200 + 80 + 150


def test_window_origins_reproduce(ingested: Path, tmp_path: Path) -> None:
    rep = run_episodes(ingested, tmp_path / "ep", CFG)
    win = EpisodesFolder(tmp_path / "ep").windows()
    assert set(win["split"]) == {"val", "test"}
    assert (win["length"] == CFG.window_steps + 1).all()
    assert win["window"].is_unique
    for split in ("val", "test"):
        eps = {e: g.reset_index(drop=True) for e, g in EpisodesFolder(tmp_path / "ep").split(split).groupby("episode")}
        w = win[win["split"] == split]
        assert len(w) == rep["splits"][split]["windows"] > 0
        for r in w.itertuples():
            g = eps[r.episode]
            assert r.start >= CFG.history_rows and r.start + r.length <= len(g)
            first = g.loc[r.start, ["x", "y", "yaw"]].to_numpy(dtype=float)
            assert np.allclose([r.xo - r.dx, r.yo - r.dy, r.psio - r.dpsi], first, atol=1e-9, rtol=0)
        # stride and count per episode: starts history_rows, +stride, ... while the window fits
        for e, g in eps.items():
            starts = sorted(w[w["episode"] == e]["start"])
            assert starts == list(range(CFG.history_rows, len(g) - CFG.window_steps, CFG.window_stride))
    off = win[["dx", "dy", "dpsi"]].to_numpy()
    assert (np.abs(off) <= [CFG.dx, CFG.dy, CFG.dpsi]).all()
    assert off.std(axis=0).min() > 0


def test_bad_inputs_raise_one_line_errors(tmp_path: Path) -> None:
    with pytest.raises(InputError, match="nothing: not found; rerun the ingest stage"):
        run_episodes(tmp_path / "nothing", tmp_path / "ep", CFG)
    make_logs(tmp_path / "in", n_logs=3, rows=200)
    (tmp_path / "in" / "zz.parquet").write_bytes(b"not parquet")
    assert run_episodes(tmp_path / "in", tmp_path / "ep", CFG)["logs_read"] == 3  # only the files the manifest lists
    log00 = tmp_path / "in" / "log00.parquet"
    original = log00.read_bytes()
    log00.write_bytes(original[:-1] + bytes([original[-1] ^ 1]))
    with pytest.raises(InputError, match="log00.parquet: content differs from its sha256"):  # edited after ingest sealed it
        run_episodes(tmp_path / "in", tmp_path / "ep", CFG)
    log00.write_bytes(original)
    seal_ingested(tmp_path / "in")  # as if ingest itself had written it
    with pytest.raises(InputError, match="zz.parquet: not a readable Parquet"):
        run_episodes(tmp_path / "in", tmp_path / "ep", CFG)
    df = pq.read_table(tmp_path / "in" / "log00.parquet").to_pandas().drop(columns=["yaw_rate"])
    df.to_parquet(tmp_path / "in" / "zz.parquet")
    seal_ingested(tmp_path / "in")
    with pytest.raises(InputError, match="missing column.*yaw_rate"):
        run_episodes(tmp_path / "in", tmp_path / "ep", CFG)
    with pytest.raises(ConfigError, match="sum to 1"):
        EpisodesConfig(split={"train": 0.5, "val": 0.15, "test": 0.15})


def test_cli(ingested: Path, tmp_path: Path) -> None:
    from pipeline.cli import app

    params = tmp_path / "params.yaml"
    params.write_text("episodes:\n  seed: 3\n  min_length_s: 2.0\n  pose_horizon: 20\n  window_steps: 50\n  window_stride: 25\n")
    res = CliRunner().invoke(app, ["episodes", "--ingested", str(ingested), "--out", str(tmp_path / "ep"), "--params", str(params)])
    assert res.exit_code == 0, res.output
    assert json.loads((tmp_path / "ep" / "report.json").read_text())["seed"] == 3
    params.write_text("episodes:\n  sed: 3\n")
    res = CliRunner().invoke(app, ["episodes", "--ingested", str(ingested), "--out", str(tmp_path / "ep"), "--params", str(params)])
    assert res.exit_code == 2 and "unknown parameter(s) sed" in res.output
