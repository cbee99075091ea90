"""The ONNX one-step map, run by onnxruntime, against the Python predictor it was exported from (the oracle).

"Every test window" here: 8 seeded windows per model (start states of a driving car, 500 steps of
smooth steer/pedal sequences), on two tiny seeded models that between them take every branch of
the graph: the DDK of tests/helpers (c = 1, read-out modes, coupled dynamics, pose kinematic) and
a paper-read-out DDK with c = 2, canonical_frame and the pose read from the latent.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

ort = pytest.importorskip("onnxruntime")

from ddk.export.onnx import INPUTS, OUTPUTS, export_onnx  # noqa: E402
from ddk.model import KoopmanNet, KoopmanPredictor, ModelConfig, load  # noqa: E402
from ddk.normalise import Normalisation  # noqa: E402
from tests.helpers.models import tiny_koopman  # noqa: E402

STEPS, WINDOWS = 500, 8


def _windows(c: int, seed: int = 3) -> tuple[np.ndarray, np.ndarray]:
    """(W, c, 6) start histories and (W, 500, 2) controls of a car driving at 5..25 m/s."""
    rng = np.random.default_rng(seed)
    start = np.column_stack(
        [rng.uniform(-50, 50, WINDOWS), rng.uniform(-50, 50, WINDOWS), rng.uniform(-np.pi, np.pi, WINDOWS), rng.uniform(5, 25, WINDOWS)]
        + [rng.normal(0, 0.3, WINDOWS), rng.normal(0, 0.2, WINDOWS)]
    )
    hist = np.repeat(start[:, None], c, axis=1)
    hist[:, :-1, 0] -= 0.02 * start[:, None, 3] * np.arange(c - 1, 0, -1)  # earlier frames behind the current one
    t = np.arange(STEPS) * 0.02
    f = rng.uniform(0.05, 0.5, (WINDOWS, 1, 2))
    controls = np.sin(2 * np.pi * f * t[None, :, None] + rng.uniform(0, 6, (WINDOWS, 1, 2))) * np.array([1.5, 0.6])
    return hist, controls


def _canonical_paper(directory: Path) -> KoopmanPredictor:
    import torch

    from ddk.model import save

    torch.manual_seed(5)
    cfg = ModelConfig(K=9, c=2, encoder_hidden=(8,), decoder_hidden=(8,), readout="paper", canonical_frame=True, pose="latent")
    norm = Normalisation(
        ("x", "y", "yaw", "vx", "vy", "yaw_rate"),
        ("steer", "pedal"),
        np.zeros(6),
        np.array([20, 20, 1, 10, 1, 0.5]),
        np.zeros(2),
        np.array([2.0, 1.0]),
    )
    save(KoopmanNet(cfg, kind="ddk_paper"), norm, directory)
    return load(directory)


def _onnx_rollout(path: Path, hist: np.ndarray, controls: np.ndarray, K: int) -> np.ndarray:
    """A rollout as the module docstring says: the first call with the first command (a lagged model's actuators
    settle at it; the others ignore it there), then one call per step."""
    sess = ort.InferenceSession(str(path))
    W = len(hist)
    z, s = sess.run(["latent_0", "state_0"], {"history": hist, "latent": np.zeros((W, K)), "state": np.zeros((W, 6)), "control": controls[:, 0]})
    out = [s]
    for k in range(controls.shape[1]):
        z, s = sess.run(["latent_next", "state_next"], {"history": hist, "latent": z, "state": s, "control": controls[:, k]})
        out.append(s)
    return np.stack(out, axis=1)


@pytest.mark.parametrize("which", ["ddk_kinematic", "ddk_actuator_lag", "ddk_pose_scale", "paper_canonical_latent_pose"])
def test_500_step_rollout_equals_the_python_predictor(tmp_path: Path, which: str) -> None:
    if which == "paper_canonical_latent_pose":
        model = _canonical_paper(tmp_path / "m")
    else:
        lag, scale = ((0.06, 0.1) if which == "ddk_actuator_lag" else ()), ((0.99, 1.25) if which == "ddk_pose_scale" else None)
        model = load(tiny_koopman(tmp_path / "m", input_lag_s=lag, pose_scale=scale))
        assert (model.pose_scale is None) == (scale is None)
    path = export_onnx(model, tmp_path / "ddk.onnx")
    hist, controls = _windows(model.history)
    want = model.predict(hist, controls)  # (W, 501, 6)
    # a lagged model's latent carries the lag's state, one entry per control
    got = _onnx_rollout(path, hist, controls, model.config.K + (model.config.n if which == "ddk_actuator_lag" else 0))
    assert got.shape == want.shape
    # 1e-6 relative to each window's and channel's range of values (a relative error per entry is
    # undefined where the value crosses zero)
    scale = np.abs(want).max(axis=1, keepdims=True)
    assert np.all(np.abs(got - want) <= 1e-6 * scale), float((np.abs(got - want) / scale).max())


def test_the_graph_names_its_inputs_outputs_and_channels(tmp_path: Path) -> None:
    import onnx

    model = load(tiny_koopman(tmp_path / "m", input_lag_s=()))
    proto = onnx.load(str(export_onnx(model, tmp_path / "ddk.onnx")))
    assert [i.name for i in proto.graph.input] == list(INPUTS)
    assert [o.name for o in proto.graph.output] == list(OUTPUTS)
    meta = {p.key: p.value for p in proto.metadata_props}
    assert meta["ddk.states"] == '["x", "y", "yaw", "vx", "vy", "yaw_rate"]' and meta["ddk.pose"] == "kinematic"
    # float64 end to end, as KoopmanPredictor computes
    assert {i.type.tensor_type.elem_type for i in proto.graph.input} == {onnx.TensorProto.DOUBLE}


@pytest.mark.parametrize("lean", ["kinematic", "latent"])
def test_a_per_step_pose_model_exports_the_read_out_its_weights_lean_to(tmp_path: Path, lean: str) -> None:
    """A step map cannot carry a per-step blend: it carries one read-out, named in its metadata, and rolls out as the
    model's fixed view with that read-out (the oracle: `with_pose`), not as the per-step model."""
    import onnx

    w = np.r_[1.0, np.full(500, 0.8 if lean == "kinematic" else 0.2)]
    model = load(tiny_koopman(tmp_path / "m", pose_weights=w, input_lag_s=()))
    path = export_onnx(model, tmp_path / "ddk.onnx")
    assert {p.key: p.value for p in onnx.load(str(path)).metadata_props}["ddk.pose"] == lean
    hist, controls = _windows(model.history)
    want = model.with_pose(lean).predict(hist, controls[:, :50])  # type: ignore[arg-type]
    got = _onnx_rollout(path, hist, controls[:, :50], model.config.K)
    scale = np.abs(want).max(axis=1, keepdims=True)
    assert np.all(np.abs(got - want) <= 1e-6 * scale)
