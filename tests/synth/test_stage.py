"""The synth stage end to end on short episodes: logs, truth, recording, the sealed folder, determinism, driver."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any, Literal

import can
import cantools
import numpy as np
import pandas as pd
import pytest
from typer.testing import CliRunner

from pipeline.channels import DT
from pipeline.profile.geodesy import local_from_geodetic
from pipeline.synth import SynthConfig, run_synth
from pipeline.synth.driver import make_route
from pipeline.synth.sensors import REFERENCE_LAT, REFERENCE_LON
from pipeline.synth.simulate import simulate

SMALL: dict[str, Any] = dict(seed=3, episodes=2, duration_s=20.0, workers=1, recording="clean")


@pytest.fixture(scope="module")
def blf_run(tmp_path_factory) -> tuple[Path, dict]:
    out = tmp_path_factory.mktemp("synth_blf")
    return out, run_synth(SynthConfig(**SMALL), out)


def _read(path: Path) -> list[can.Message]:
    kw = {"relative_timestamp": False} if path.suffix == ".asc" else {}
    return list(can.LogReader(str(path), **kw))


@pytest.mark.parametrize("fmt", ["blf", "asc", "log", "trc"])
def test_logs_read_back_with_expected_counts(tmp_path: Path, fmt: Literal["blf", "asc", "log", "trc"]) -> None:
    m = run_synth(SynthConfig(seed=1, episodes=1, duration_s=6.0, format=fmt, workers=1, recording="clean"), tmp_path)
    ep = m["episodes"][0]
    msgs = _read(tmp_path / ep["log"])
    db = cantools.database.load_file(str(tmp_path / "suv.dbc"))
    assert isinstance(db, cantools.database.can.Database)  # a DBC (load_file's type also allows a CDD)
    counts: dict[str, int] = {}
    for msg in msgs:
        try:
            name = db.get_message_by_frame_id(msg.arbitration_id).name
        except KeyError:
            name = f"0x{msg.arbitration_id:X}"
        counts[name] = counts.get(name, 0) + 1
    assert counts == ep["frames"]
    assert counts["INS_Position"] == pytest.approx(6.0 / 0.01, abs=1) and counts["Pedal_Status"] == pytest.approx(6.0 / 0.02, abs=1)
    t = np.array([msg.timestamp for msg in msgs])
    assert np.all(np.diff(t) >= 0)
    assert t[0] == pytest.approx(ep["t_start"], abs=1e-6)  # absolute time survives every format
    assert t[-1] < ep["t_start"] + 6.0 + 1e-3


def test_ins_and_sensors_decode_to_truth(blf_run) -> None:
    out, m = blf_run
    ep = m["episodes"][0]
    db = cantools.database.load_file(str(out / "suv.dbc"))
    assert isinstance(db, cantools.database.can.Database)  # a DBC (load_file's type also allows a CDD)
    truth = pd.read_parquet(out / ep["truth"])
    rows: dict[str, list] = {"INS_Position": [], "ESC_Dynamics": [], "SAS_Status": []}
    for msg in _read(out / ep["log"]):
        try:
            dm = db.get_message_by_frame_id(msg.arbitration_id)
        except KeyError:
            continue
        if dm.name in rows:
            rows[dm.name].append((msg.timestamp, dm.decode(bytes(msg.data))))
    t_ins = np.array([t for t, _ in rows["INS_Position"]])
    east, north = local_from_geodetic(
        np.array([d["Latitude"] for _, d in rows["INS_Position"]]),
        np.array([d["Longitude"] for _, d in rows["INS_Position"]]),
        REFERENCE_LAT,
        REFERENCE_LON,
    )
    inner = slice(2, -2)
    dx = np.interp(truth.t, t_ins, east) - truth.x
    assert np.std(dx[inner]) < 0.04 and abs(np.mean(dx[inner])) < 0.02  # 2 cm white noise
    t_esc = np.array([t for t, _ in rows["ESC_Dynamics"]])
    yr = np.deg2rad(np.array([d["YawRate"] for _, d in rows["ESC_Dynamics"]]))
    assert np.abs(np.interp(truth.t, t_esc, yr) - truth.yaw_rate)[inner].max() < 0.01
    t_sas = np.array([t for t, _ in rows["SAS_Status"]])
    sw = np.deg2rad(np.array([d["SteeringWheelAngle"] for _, d in rows["SAS_Status"]]))
    assert np.abs(np.interp(truth.t, t_sas, sw) - truth.steer)[inner].max() < 0.02


def test_truth_grid_and_kinematic_consistency(blf_run) -> None:
    out, m = blf_run
    for ep in m["episodes"]:
        truth = pd.read_parquet(out / ep["truth"])
        assert list(truth.columns) == ["t", "x", "y", "yaw", "vx", "vy", "yaw_rate", "steer", "pedal"]
        k = np.round(truth.t.to_numpy() / DT)
        assert np.all(np.diff(k) == 1) and np.allclose(truth.t, k * DT, rtol=0, atol=1e-6)
        # Positions integrate the body velocities rotated by yaw; yaw integrates yaw rate (trapezoid, 20 ms).
        c, s = np.cos(truth.yaw), np.sin(truth.yaw)
        vxw = truth.vx * c - truth.vy * s
        vyw = truth.vx * s + truth.vy * c
        ix = truth.x.iloc[0] + np.concatenate([[0], np.cumsum(0.5 * DT * (vxw[1:].values + vxw[:-1].values))])
        iy = truth.y.iloc[0] + np.concatenate([[0], np.cumsum(0.5 * DT * (vyw[1:].values + vyw[:-1].values))])
        iyaw = truth.yaw.iloc[0] + np.concatenate([[0], np.cumsum(0.5 * DT * (truth.yaw_rate[1:].values + truth.yaw_rate[:-1].values))])
        assert np.abs(ix - truth.x).max() < 0.05 and np.abs(iy - truth.y).max() < 0.05
        assert np.abs(iyaw - truth.yaw).max() < 1e-3
        assert truth.pedal.between(-1, 1).all()
        km = np.hypot(np.diff(truth.x), np.diff(truth.y)).sum() / 1000
        assert ep["km"] == pytest.approx(km, abs=1e-3)
    recording = json.loads((out / "recording.json").read_text())
    assert recording == m and recording["total_km"] == pytest.approx(sum(e["km"] for e in m["episodes"]), abs=1e-3)


def test_same_seed_gives_identical_bytes(blf_run, tmp_path: Path) -> None:
    out, _ = blf_run
    run_synth(SynthConfig(**{**SMALL, "workers": 2}), tmp_path)  # the process pool must not change a byte
    files = sorted(p.relative_to(out) for p in out.rglob("*") if p.is_file())
    assert files == sorted(p.relative_to(tmp_path) for p in tmp_path.rglob("*") if p.is_file())
    for rel in files:
        assert (out / rel).read_bytes() == (tmp_path / rel).read_bytes(), rel
    other = tmp_path / "other"
    run_synth(SynthConfig(**{**SMALL, "seed": 4, "episodes": 1}), other)
    assert (other / "logs/suv_000.blf").read_bytes() != (out / "logs/suv_000.blf").read_bytes()


@pytest.mark.parametrize("fmt", ["asc", "trc"])
def test_text_formats_are_deterministic(tmp_path: Path, fmt: Literal["asc", "trc"]) -> None:
    cfg = SynthConfig(seed=2, episodes=1, duration_s=3.0, format=fmt, workers=1, recording="clean")
    run_synth(cfg, tmp_path / "a")
    run_synth(cfg, tmp_path / "b")
    name = f"logs/suv_000.{fmt}"
    assert (tmp_path / "a" / name).read_bytes() == (tmp_path / "b" / name).read_bytes()


def test_driver_covers_standstill_speed_and_both_turn_directions() -> None:
    sim = simulate(n_episodes=4, duration_s=150.0, seed=7)
    vx = sim.rec[:, :, 3]
    yaw_rate = sim.rec[:, :, 5]
    assert vx.min() < 0.05 and vx.max() > 20.0 and vx.max() < 28.5
    assert yaw_rate.max() > 0.2 and yaw_rate.min() < -0.2
    assert np.abs(sim.rec[:, :, 7]).max() < 6.0  # no spin-outs: the driver stays in the tyres' range
    # The driver follows its route within lane width.
    for e, route in enumerate(sim.routes):
        xs, ys = sim.rec[e, ::100, 0], sim.rec[e, ::100, 1]
        d = np.sqrt((xs[:, None] - route.x[None, ::2]) ** 2 + (ys[:, None] - route.y[None, ::2]) ** 2).min(axis=1)
        assert d.max() < 2.0


def test_routes_contain_every_manoeuvre() -> None:
    labels: set[str] = set()
    for seed in range(6):
        labels |= set(make_route(np.random.default_rng(seed), 4000.0, 0.0, 0.0, 0.0).manoeuvres)
    assert {
        "turn_left",
        "turn_right",
        "uturn",
        "roundabout",
        "lane_change_left",
        "lane_change_right",
        "stop",
        "curve_left",
        "curve_right",
        "straight",
    } <= labels


def test_cli_runs_and_rejects_bad_params(tmp_path: Path) -> None:
    from pipeline.cli import app

    params = tmp_path / "params.yaml"
    params.write_text("synth:\n  seed: 1\n  episodes: 1\n  duration_s: 2\n  workers: 1\n  recording: clean\n")
    res = CliRunner().invoke(app, ["synth", "--params", str(params), "--out", str(tmp_path / "o"), "--format", "log"])
    assert res.exit_code == 0, res.output
    assert (tmp_path / "o/logs/suv_000.log").is_file() and (tmp_path / "o/recording.json").is_file()
    res = CliRunner().invoke(app, ["synth", "--params", str(params), "--out", str(tmp_path / "o"), "--format", "mp3"])
    assert res.exit_code == 2 and "format" in res.output
    params.write_text("synth:\n  episodes: 1\n  speed: 3\n")
    res = CliRunner().invoke(app, ["synth", "--params", str(params), "--out", str(tmp_path / "o")])
    assert res.exit_code == 2 and "speed" in res.output
