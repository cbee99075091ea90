"""The pose read-out per horizon step (ddk.pose_readout) and a Koopman model that predicts with it."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from ddk.kinematics import integrate_pose
from ddk.pose_readout import exported_pose, fit_velocity_scale, fit_weights, read_pose, readout_at, switches


def _arc(T: int) -> np.ndarray:
    """Consistent states: speed and yaw rate vary, the pose is their trapezoidal integral."""
    t = np.arange(T) * 0.02
    s = np.zeros((T, 6))
    s[0, :3] = (1.0, -2.0, 0.3)
    s[:, 3], s[:, 4], s[:, 5] = 12 + np.sin(t), 0.2 * np.cos(t), 0.3 * np.sin(0.5 * t)
    return integrate_pose(s)


def _biased(true: np.ndarray, scale: float, offset: tuple[float, float]) -> np.ndarray:
    """Predictions whose velocities are `scale` times the truth's (a wheel-speed scale error) and whose latent
    pose is the true one moved by a constant `offset` (an antenna lever arm): by construction the kinematic pose
    errs by (scale - 1) |p_k - p_0| (trapezoid linear in the velocities, the yaw rate exact), the latent by |offset|."""
    pred = true.copy()
    pred[..., 3:5] *= scale
    pred[..., 1:, 0] += offset[0]
    pred[..., 1:, 1] += offset[1]
    return pred


def test_choose_switches_to_the_latent_pose_where_the_integrated_bias_exceeds_the_offset() -> None:
    """Oracle: the kinematic error (scale - 1) |p_k - p_0| of the truth's own displacement against the latent's 0.5 m:
    kinematic up to the last step where 0.02 |p_k - p_0| <= 0.5, latent after, one switch there."""
    true = np.stack([_arc(301)] * 3)
    pred = _biased(true, 1.02, (0.3, 0.4))
    dist = np.hypot(true[0, :, 0] - true[0, 0, 0], true[0, :, 1] - true[0, 0, 1])
    switch = int(np.flatnonzero(0.02 * dist > 0.5)[0])  # ~ 25 m at 12 m/s: step ~104
    assert 90 < switch < 120
    w = fit_weights(pred, true, "choose")
    np.testing.assert_array_equal(w[:switch], 1.0)
    np.testing.assert_array_equal(w[switch:], 0.0)
    assert switches(w) == [switch] and readout_at(w, switch - 1) == "kinematic" and readout_at(w, switch) == "latent"
    assert readout_at(w, 10_000) == "latent"  # past the fitted steps: the last weight
    assert exported_pose(w) == "latent"  # 2 of 3 steps lean latent
    got = read_pose(pred, w)
    # the read-out takes each step's better pose: its error is the smaller of the two closed forms
    err = np.hypot(got[0, :, 0] - true[0, :, 0], got[0, :, 1] - true[0, :, 1])
    np.testing.assert_allclose(err[1:], np.minimum(0.02 * dist, 0.5)[1:], rtol=1e-9, atol=1e-9)


def test_blend_weights_are_the_least_squares_ones() -> None:
    """Oracles: a truth exactly halfway between the two poses -> w = 0.5 at every step; a latent pose that is exact
    -> 0; a kinematic one that is exact -> 1 (both clipped inside [0, 1]); step 0 is 1 (the poses agree there)."""
    true = np.stack([_arc(101)] * 2)
    kin_right = true.copy()
    kin_right[..., 1:, :2] += 0.7  # the latent pose 0.7 m off, the velocities exact
    w = fit_weights(kin_right, true, "blend")
    np.testing.assert_allclose(w, 1.0)
    lat_right = true.copy()
    lat_right[..., 3:5] *= 1.05
    w = fit_weights(lat_right, true, "blend")
    assert w[0] == 1.0
    np.testing.assert_allclose(w[1:], 0.0, atol=1e-12)
    # halfway: the latent pose is the truth moved by e, the kinematic one by -e (velocities scaled to give -e)
    half = true.copy()
    half[..., 3:5] *= 1.03
    kin = integrate_pose(half)  # its pose: p_0 + 1.03 (p_k - p_0), whatever the latent pose
    half[..., 1:, :2] = 2 * true[..., 1:, :2] - kin[..., 1:, :2]  # latent = t - (k - t)
    w = fit_weights(half, true, "blend")
    np.testing.assert_allclose(w[1:], 0.5, rtol=1e-9)
    assert readout_at(w, 50) == "blend 0.50"


def test_the_read_out_keeps_step_zero_and_the_velocities() -> None:
    pred = _biased(np.stack([_arc(60)] * 2), 1.1, (1.0, -1.0))
    for w in (np.ones(60), np.zeros(60), np.linspace(1, 0, 60), np.array([1.0, 0.3])):
        got = read_pose(pred, w)
        np.testing.assert_array_equal(got[:, 0], pred[:, 0])
        np.testing.assert_array_equal(got[..., 3:], pred[..., 3:])
    np.testing.assert_array_equal(read_pose(pred, np.ones(60)), integrate_pose(pred))
    np.testing.assert_array_equal(read_pose(pred, np.zeros(60)), pred)


def test_bad_weights_and_rules_are_refused() -> None:
    true = np.stack([_arc(20)])
    with pytest.raises(ValueError, match="rule"):
        fit_weights(true, true, "mean")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="both be"):
        fit_weights(true[:, :10], true, "choose")
    with pytest.raises(ValueError, match="non-empty"):
        read_pose(true, np.array([]))


def _view(directory: Path, weights: np.ndarray):
    from ddk.model import load
    from tests.helpers.models import tiny_koopman

    return load(tiny_koopman(directory, seed=5, pose_weights=weights))


def _windows(scale: tuple[float, float]) -> tuple[np.ndarray, np.ndarray]:
    """Truth and predictions of 6 windows of 300 steps: the truth's pose the integral of its velocities times
    `scale` (a logger whose velocities read 1 / scale of what moves the pose), the predictions its velocities."""
    rng = np.random.default_rng(4)
    t = np.arange(301) * 0.02
    true = np.zeros((6, 301, 6))
    for w in range(6):
        a, b, c = rng.uniform(-1, 1, 3)
        true[w, 0, :3] = (rng.normal(), rng.normal(), rng.uniform(-3, 3))
        true[w, :, 3] = 12 + 2 * np.sin(0.3 * t + a)
        true[w, :, 4] = 0.3 * np.sin(0.7 * t + b)
        true[w, :, 5] = 0.25 * np.sin(0.4 * t + c)
    pred = true.copy()
    true = integrate_pose(true, scale=np.array(scale))
    return pred, true


def test_the_velocity_scale_fitted_is_the_one_the_pose_moved_with() -> None:
    """Oracle: windows built with a known scale (`_windows`): the fit gives it back, and the per-step read-out
    with it (pick_pose) puts the kinematic position on the truth, which without it drifts by metres."""
    from ddk.train import pick_pose

    pred, true = _windows((0.99, 1.25))
    np.testing.assert_allclose(fit_velocity_scale(pred, true), [0.99, 1.25], rtol=0, atol=1e-9)
    got = pick_pose(pred, true, scale=True)
    np.testing.assert_allclose(got["velocity_scale"], [0.99, 1.25], atol=1e-9)
    rmse = got["position_rmse_m"]
    assert rmse["kinematic"] < 1e-6 and rmse["per_step"] < 1e-6 and rmse["kinematic_unscaled"] > 0.2
    assert "velocity_scale" not in pick_pose(pred, true) and "kinematic_unscaled" not in pick_pose(pred, true)["position_rmse_m"]


def test_a_scale_the_windows_cannot_tell_is_refused() -> None:
    """Straight windows without lateral velocity say nothing of s_y: refused, not a singular solve's noise."""
    pred, true = _windows((1.0, 1.0))
    pred[..., 4] = true[..., 4] = 0.0
    true = integrate_pose(true)
    with pytest.raises(ValueError, match="do not tell the two velocities"):
        fit_velocity_scale(pred, true)
    from ddk.train import pick_pose

    got = pick_pose(pred, true, scale=True)  # training goes on with the velocities as they are, and says why
    assert "velocity_scale" not in got and "do not tell the two velocities" in got["velocity_scale_not_fitted"]
    with pytest.raises(ValueError, match=r"\(W, H \+ 1, 6\)"):
        fit_velocity_scale(pred[0], true[0])


def test_a_scaled_model_predicts_its_kinematic_pose_with_the_scale_and_keeps_it_on_save(tmp_path: Path) -> None:
    """Oracle: integrate_pose with the scale of the same model's latent-pose prediction (and step 0 the current pose)."""
    from ddk.model import load
    from tests.helpers.models import tiny_koopman

    m = load(tiny_koopman(tmp_path / "m", pose_scale=(0.99, 1.25)))
    np.testing.assert_array_equal(m.pose_scale, [0.99, 1.25])
    rng = np.random.default_rng(0)
    states, controls = rng.normal(0, 1, (3, 1, 6)), rng.normal(0, 0.3, (3, 40, 2))
    states[..., 3] += 10
    got = m.predict(states, controls)
    want = integrate_pose(m.with_pose("latent").predict(states, controls), scale=np.array([0.99, 1.25]))
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-12)
    assert not np.allclose(got[:, 1:, :2], integrate_pose(m.with_pose("latent").predict(states, controls))[:, 1:, :2])
    m.save(tmp_path / "again")
    np.testing.assert_array_equal(load(tmp_path / "again").predict(states, controls), got)
    with pytest.raises(ValueError, match="velocity scale of the kinematic pose"):
        type(m)(m.net, m.normalisation, pose_scale=np.array([0.99, -1.0]))


def test_a_per_step_model_predicts_kinematic_then_latent_and_keeps_step_zero(tmp_path: Path) -> None:
    """Oracle: the model's own fixed views (pose kinematic, pose latent) of the same network: a per-step model
    whose weights are 1 for steps 0..9 and 0 after predicts what the kinematic view does at steps 0..9 and what
    the latent view does after; the position at step 0 is the current one; the weights survive save and load."""
    from ddk.model import load

    w = np.r_[np.ones(10), np.zeros(21)]
    m = _view(tmp_path / "m", w)
    assert m.pose == "auto" and m.step_pose == "latent"
    np.testing.assert_array_equal(m.pose_weights, w)
    rng = np.random.default_rng(0)
    states, controls = rng.normal(0, 1, (4, 1, 6)), rng.normal(0, 0.3, (4, 40, 2))
    states[..., 3] += 10
    got = m.predict(states, controls)
    kin, lat = m.with_pose("kinematic").predict(states, controls), m.with_pose("latent").predict(states, controls)
    np.testing.assert_allclose(got[:, :10], kin[:, :10], rtol=0, atol=1e-12)
    np.testing.assert_allclose(got[:, 10:], lat[:, 10:], rtol=0, atol=1e-12)  # past step 30 too: the last weight
    assert not np.allclose(kin[:, 10:, :2], lat[:, 10:, :2])  # the two views differ there, so the test can fail
    np.testing.assert_allclose(got[:, 0, :3], states[:, 0, :3], rtol=0, atol=1e-12)  # modes read-out: exact at step 0
    m.save(tmp_path / "again")
    again = load(tmp_path / "again")
    np.testing.assert_array_equal(again.pose_weights, w)
    np.testing.assert_array_equal(again.predict(states, controls), got)


def test_an_old_model_file_without_weights_loads_as_its_single_choice(tmp_path: Path) -> None:
    """A file from before per-step poses (no pose_readout key): pose kinematic as written, no weights."""
    import json

    from ddk.model import load
    from tests.helpers.models import tiny_koopman

    d = tiny_koopman(tmp_path / "old", seed=1)
    assert "pose_readout" not in json.loads((d / "config.json").read_text())
    m = load(d)
    assert m.pose == "kinematic" and m.pose_weights is None and m.step_pose == "kinematic"


def test_weights_need_pose_auto() -> None:
    from ddk.model import KoopmanNet, KoopmanPredictor, ModelConfig
    from ddk.normalise import Normalisation
    from pipeline.channels import STATE

    norm = Normalisation(tuple(STATE), ("steer", "pedal"), np.zeros(6), np.ones(6), np.zeros(2), np.ones(2))
    net = KoopmanNet(ModelConfig(K=8, encoder_hidden=(8,), decoder_hidden=(8,), pose="kinematic"))
    with pytest.raises(ValueError, match="need pose auto"):
        KoopmanPredictor(net, norm, None, np.ones(5))
    net = KoopmanNet(ModelConfig(K=8, encoder_hidden=(8,), decoder_hidden=(8,), pose="auto"))
    with pytest.raises(ValueError, match=r"in \[0, 1\]"):
        KoopmanPredictor(net, norm, None, np.array([1.0, 1.5]))


@pytest.mark.parametrize(("level", "flag"), [(0.8, 1), (0.2, 0)])
def test_the_fmu_carries_the_read_out_the_weights_lean_to(tmp_path: Path, level: float, flag: int) -> None:
    """The FMU's C step is a one-step map like the ONNX graph: it integrates the pose (DDK_POSE_KINEMATIC 1) for
    weights that lean kinematic and reads it from z for weights that lean latent."""
    from ddk.export.fmu import model_header

    m = _view(tmp_path / "m", np.r_[1.0, np.full(50, level)])
    assert f"#define DDK_POSE_KINEMATIC {flag}\n" in model_header(m, "guid")
