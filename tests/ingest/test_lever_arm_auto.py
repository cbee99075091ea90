"""`position_lever_arm: auto`: the arm fitted from a drive's own data (pipeline.grid.lever_arm, ingest).

Oracles: a drive built here from a known arm (the reference point's path integrated on a 1 ms grid, 20x finer
than the fit's, then x/y moved to the arm); the synthetic production recording's truth (the reference point's
x/y) and the arm it was told to log at."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from pipeline.errors import LogFormatError, ProfileError
from pipeline.grid import lever_arm
from pipeline.ingest.stage import IngestConfig, run_ingest
from pipeline.profile.load import load_profile
from pipeline.replay.stream import SUPPORTED_FEATURES as STREAM_FEATURES
from pipeline.synth.sensor_errors import SWITCHED_OFF
from pipeline.synth.stage import PRODUCTION_PROFILE_PATH, SynthConfig, run_synth

ARM = (-1.4, 0.3)


def _drive(yaw_of_t, duration_s: float = 60.0, speed: float = 12.0, vx_scale: float = 0.0, noise: float = 0.0) -> dict[str, np.ndarray]:
    """20 ms rows of one segment: x/y at ARM, logged vx `vx_scale` off; the path from 1 ms steps."""
    fine = np.arange(0.0, duration_s + 1e-9, 0.001)
    yaw = yaw_of_t(fine)
    # body velocity (speed, 0): the map velocity, integrated by the midpoint rule at 1 ms (not the fit's rule;
    # a rectangle rule would lag 0.5 ms x speed along the track, which reads as 6 mm of `forward`)
    mid = yaw_of_t(fine[:-1] + 0.0005)
    xr = np.concatenate(([0.0], np.cumsum(speed * np.cos(mid) * 0.001)))
    yr = np.concatenate(([0.0], np.cumsum(speed * np.sin(mid) * 0.001)))
    k = np.arange(0, len(fine), 20)
    rng = np.random.default_rng(3)
    psi = yaw[k]
    x = xr[k] + np.cos(psi) * ARM[0] - np.sin(psi) * ARM[1] + noise * rng.standard_normal(len(k))
    y = yr[k] + np.sin(psi) * ARM[0] + np.cos(psi) * ARM[1] + noise * rng.standard_normal(len(k))
    return {
        "segment": np.zeros(len(k), np.int32),
        "x": x,
        "y": y,
        "yaw": psi,
        "vx": np.full(len(k), speed * (1 + vx_scale)),
        "vy": np.zeros(len(k)),
        "x_ref": xr[k],
        "y_ref": yr[k],
    }


def _fit(d: dict[str, np.ndarray]) -> lever_arm.LeverArmEstimate:
    return lever_arm.estimate(d["segment"], d["x"], d["y"], d["yaw"], d["vx"], d["vy"])


def test_a_weaving_drive_gives_back_its_arm_and_the_reference_points_position() -> None:
    d = _drive(lambda t: 0.4 * np.sin(0.4 * t), noise=0.02)
    e = _fit(d)
    # 2 cm position noise over ~100 windows: a standard error of about a centimetre
    assert abs(e.forward - ARM[0]) < 0.03 and abs(e.left - ARM[1]) < 0.03 and e.standard_error_m < 0.02
    assert e.windows == 117  # (3000 rows - 100) / 25, rounded up: every 0.5 s, 2 s inside the drive
    x, y = lever_arm.to_reference_point(d["x"], d["y"], d["yaw"], (e.forward, e.left))
    assert np.abs(x - d["x_ref"]).max() < 0.1 and np.abs(y - d["y_ref"]).max() < 0.1  # noise + 3 cm of arm


def test_a_parked_drive_is_refused_not_a_linear_algebra_error() -> None:
    """Standing still, the vx-scale column is all zeros (a singular drift block) and the heading never turns: the
    one outcome is the refusal that names why, not numpy's "Singular matrix"."""
    n = 3000
    still = np.zeros(n)
    with pytest.raises(lever_arm.Unidentifiable, match="too little heading change"):
        lever_arm.estimate(np.zeros(n, np.int32), still + 5.0, still - 2.0, still + 0.3, still, still)


def test_a_vx_scale_error_is_fitted_beside_the_arm_not_into_it() -> None:
    """1 % on vx in bends of radius ~30 m and more reads as centimetres of `left` when not fitted (the module's docs)."""
    d = _drive(lambda t: 0.4 * np.sin(0.4 * t), vx_scale=0.01)
    e = _fit(d)
    assert abs(e.forward - ARM[0]) < 0.005 and abs(e.left - ARM[1]) < 0.005 and abs(e.vx_scale - 0.01) < 1e-4
    alone = lever_arm.estimate(d["segment"], d["x"], d["y"], d["yaw"], d["vx"], d["vy"], drift=False)
    assert abs(alone.left - ARM[1]) > 0.05  # 9 cm here


def test_a_straight_drive_is_refused() -> None:
    d = _drive(lambda t: 0.3 + 0.0 * t, noise=0.02)
    with pytest.raises(lever_arm.Unidentifiable, match="too little heading change"):
        _fit(d)


def test_one_circle_at_one_speed_is_refused() -> None:
    """There scale * radius is a constant sideways drift per window: `left` and the vx scale are one column."""
    d = _drive(lambda t: 0.4 * t)
    with pytest.raises(lever_arm.Unidentifiable, match="too few radii"):
        _fit(d)


def test_auto_is_a_profile_value_of_its_own(tmp_path: Path) -> None:
    p = tmp_path / "p.yaml"
    p.write_text(PRODUCTION_PROFILE_PATH.read_text() + "position_lever_arm: auto\n")
    prof = load_profile(p)
    assert prof.position_lever_arm == "auto" and "position_lever_arm_auto" in prof.features()
    with pytest.raises(ProfileError, match=r"p.yaml: uses position_lever_arm_auto, which streaming"):  # it needs the whole drive
        prof.refuse_unsupported(STREAM_FEATURES | {"several_sources", "clock_offset"}, "streaming (replay)")
    p.write_text(PRODUCTION_PROFILE_PATH.read_text() + "position_lever_arm: automatic\n")
    with pytest.raises(ProfileError, match=r"p.yaml: position_lever_arm: must be auto or \{forward: ..., left: ...\}.*'automatic'"):
        load_profile(p)


def _synth(d: Path, duration_s: float) -> dict:
    cfg = SynthConfig(
        seed=5,
        episodes=1,
        duration_s=duration_s,
        format="log",
        workers=1,
        recording="production",
        lever_arm_declared=False,
        **{**SWITCHED_OFF, "ins_lever_arm": ARM},
    )
    return run_synth(cfg, d)


def test_ingest_fits_the_arm_of_a_synthetic_drive_and_reports_it(tmp_path: Path) -> None:
    m = _synth(tmp_path, 60.0)
    profile = tmp_path / "auto.yaml"
    profile.write_text((tmp_path / "suv_production_profile.yaml").read_text() + "position_lever_arm: auto\n")
    report = run_ingest([tmp_path / "logs"], tmp_path / "suv_production.dbc", profile, tmp_path / "out", IngestConfig(workers=1))
    (rep,) = report["logs"]
    assert json.loads((tmp_path / "out" / "report.json").read_text())["logs"][0]["lever_arm"] == rep["lever_arm"]
    fwd, left = rep["lever_arm"]["arm_m"]
    assert abs(fwd - ARM[0]) < 0.05 and abs(left - ARM[1]) < 0.05 and rep["lever_arm"]["windows"] > 50
    truth = pd.read_parquet(tmp_path / m["episodes"][0]["truth"])
    key = lambda f: f.assign(k=np.round(f["t"] / 0.02).astype(int))  # noqa: E731
    j = key(pd.read_parquet(rep["output"])).merge(key(truth), on="k", suffixes=("", "_true"))
    assert len(j) > 2500
    for ch in ("x", "y"):  # the INS's 2 cm noise, and the arm's few centimetres of error turned by yaw
        assert np.sqrt(np.mean((j[ch] - j[ch + "_true"]) ** 2)) < 0.06, ch


def test_a_drive_that_cannot_tell_its_arm_fails_naming_its_file(tmp_path: Path) -> None:
    _synth(tmp_path, 20.0)  # 20 s of this seed: too little heading change
    profile = tmp_path / "auto.yaml"
    profile.write_text((tmp_path / "suv_production_profile.yaml").read_text() + "position_lever_arm: auto\n")
    with pytest.raises(LogFormatError, match=r"suv_000: position_lever_arm auto: too little heading change"):
        run_ingest([tmp_path / "logs"], tmp_path / "suv_production.dbc", profile, tmp_path / "out", IngestConfig(workers=1))


def test_a_position_jump_is_refused_not_fitted_into_the_arm() -> None:
    """A 5 m step in x half-way (a GNSS fix jumping) is no lever arm: fitted, it read as (-1.19, -0.60) m against the
    true (-1.4, 0.3) and would have moved every row; the one outcome is the refusal naming the poor fit."""
    d = _drive(lambda t: 0.4 * np.sin(0.4 * t), noise=0.02)
    d["x"] = d["x"] + np.where(np.arange(len(d["x"])) >= len(d["x"]) // 2, 5.0, 0.0)
    with pytest.raises(lever_arm.Unidentifiable, match="too poor to trust"):
        lever_arm.trusted(_fit(d))
    good = _fit(_drive(lambda t: 0.4 * np.sin(0.4 * t), noise=0.02))
    assert lever_arm.trusted(good) is good  # 2 cm of position noise: used
