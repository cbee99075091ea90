"""Constant velocity / yaw rate: exact arc against a hand-computed circle."""

from __future__ import annotations

import json

import numpy as np
import pytest

from ddk.baselines.constant import ConstantVelocity, load
from ddk.errors import ModelFileError
from ddk.modelfile import write_config
from ddk.predictor import Predictor
from ddk.registry import load_model


def test_circle_matches_hand_computed() -> None:
    # 10 m/s, 0.5 rad/s: radius 20 m, centre 20 m to the left of a car at the origin facing +x.
    v, r, dt, H = 10.0, 0.5, 0.02, 400
    model = ConstantVelocity(dt)
    s0 = np.array([[[0.0, 0.0, 0.0, v, 0.0, r]]])
    out = model.predict(s0, np.zeros((1, H, 2)))
    t = dt * np.arange(H + 1)
    R = v / r
    np.testing.assert_allclose(out[0, :, 0], R * np.sin(r * t), atol=1e-9)
    np.testing.assert_allclose(out[0, :, 1], R * (1 - np.cos(r * t)), atol=1e-9)
    np.testing.assert_allclose(out[0, :, 2], r * t, atol=1e-12)
    np.testing.assert_allclose(np.hypot(out[0, :, 0], out[0, :, 1] - R), R, atol=1e-9)
    np.testing.assert_array_equal(out[0, :, 3:], np.broadcast_to(s0[0, 0, 3:], (H + 1, 3)))


def test_straight_line_with_sideslip_and_offset_pose() -> None:
    # r = 0: no division, a straight line along the velocity direction from a rotated/shifted start.
    psi, vx, vy = 0.7, 8.0, -0.5
    out = ConstantVelocity().predict(np.array([[[1.0, -2.0, psi, vx, vy, 0.0]]]), np.zeros((1, 50, 2)))
    t = 0.02 * np.arange(51)
    np.testing.assert_allclose(out[0, :, 0], 1.0 + t * (vx * np.cos(psi) - vy * np.sin(psi)), atol=1e-12)
    np.testing.assert_allclose(out[0, :, 1], -2.0 + t * (vx * np.sin(psi) + vy * np.cos(psi)), atol=1e-12)


def test_tiny_yaw_rate_is_continuous_with_straight_line() -> None:
    m = ConstantVelocity()
    a = m.predict(np.array([[[0, 0, 0, 20.0, 0.3, 1e-12]]]), np.zeros((1, 100, 2)))
    b = m.predict(np.array([[[0, 0, 0, 20.0, 0.3, 0.0]]]), np.zeros((1, 100, 2)))
    np.testing.assert_allclose(a, b, atol=1e-9)


def test_save_load_and_bad_files(tmp_path) -> None:
    model = ConstantVelocity()
    assert isinstance(model, Predictor) and model.history == 1
    model.save(tmp_path / "cv")
    again = load_model(tmp_path / "cv")
    s0 = np.array([[[0.0, 0.0, 0.1, 5.0, 0.1, 0.2]]])
    np.testing.assert_array_equal(again.predict(s0, np.zeros((1, 7, 2))), model.predict(s0, np.zeros((1, 7, 2))))
    cfg = json.loads((tmp_path / "cv" / "config.json").read_text())
    cfg["format_version"] = 99
    write_config(tmp_path / "cv", cfg)
    with pytest.raises(ModelFileError, match="format_version"):
        load(tmp_path / "cv")
    with pytest.raises(ValueError, match="states must have shape"):
        model.predict(np.zeros((1, 1, 5)), np.zeros((1, 3, 2)))
