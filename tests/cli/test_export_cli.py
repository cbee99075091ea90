"""`ddk export onnx|fmu` as a user types them: a sealed model folder in, a file that its own runtime runs out; a
folder that is no Koopman model, or not sealed, is a one-line error naming it and writes nothing."""

from __future__ import annotations

import json
import zipfile
from pathlib import Path

import numpy as np
import onnxruntime as ort
import pytest

from tests.helpers.cli import clean_error, ddk
from tests.helpers.models import tiny_koopman


@pytest.fixture(scope="module")
def model(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return tiny_koopman(tmp_path_factory.mktemp("m") / "ddk", input_lag_s=())  # the exports carry no actuator lag


def test_a_model_with_an_actuator_lag_exports_to_onnx_and_fmu_and_the_c_mpc_refuses_it_in_one_line(tmp_path: Path) -> None:
    lagged = tiny_koopman(tmp_path / "lagged", input_lag_s=(0.06, 0.1))
    res = ddk("export", "mpc", "--model", lagged, "--episodes", tmp_path / "no_episodes", "--out", tmp_path / "ddk_mpc.bin")
    clean_error(
        res,
        lagged,
        "export mpc",
        "lagged commands (model.input_lag_s [0.06, 0.1]), which the ONNX graph and the FMU carry and the C DDK-MPC does not yet",
    )
    assert not (tmp_path / "ddk_mpc.bin").exists()
    res = ddk("export", "fmu", "--model", lagged, "--out", tmp_path / "ddk.fmu")
    assert res.code == 0, res.describe()
    res = ddk("export", "onnx", "--model", lagged, "--out", tmp_path / "ddk.onnx")
    assert res.code == 0, res.describe()
    sess = ort.InferenceSession(str(tmp_path / "ddk.onnx"), providers=["CPUExecutionProvider"])
    assert {i.name: i.shape[1] for i in sess.get_inputs()}["latent"] == 8 + 2  # K and the lag's state per control


def test_a_model_in_curvature_coordinates_is_refused_by_every_export_in_one_line(tmp_path: Path) -> None:
    """The exports apply center and scale alone; a model whose normalisation divides by the speed first
    (model.coordinates curvature) would export wrong numbers: one line naming the folder, nothing written."""
    import torch

    from ddk.model import KoopmanNet, ModelConfig, save
    from ddk.normalise import Normalisation, in_curvature
    from pipeline.artifacts.models import writer
    from pipeline.channels import STATE

    torch.manual_seed(0)
    cfg = ModelConfig(K=8, encoder_hidden=(8,), decoder_hidden=(8,), input_lag_s=(), coordinates="curvature")
    norm = in_curvature(Normalisation(tuple(STATE), ("steer", "pedal"), np.zeros(6), np.ones(6), np.zeros(2), np.ones(2)), 25.0, 3.0)
    folder = tmp_path / "curved"
    with writer(folder, "train") as w:
        save(KoopmanNet(cfg), norm, w.path)
    for fmt, out in (("onnx", "ddk.onnx"), ("fmu", "ddk.fmu"), ("mpc", "ddk_mpc.bin")):
        extra: list[str | Path] = ["--episodes", tmp_path / "no_episodes"] if fmt == "mpc" else []
        res = ddk("export", fmt, "--model", folder, *extra, "--out", tmp_path / out)
        clean_error(res, folder, f"export {fmt}", "curvature coordinates (model.coordinates)")
        assert not (tmp_path / out).exists()


def test_a_mean_of_trainings_is_refused_by_every_export_in_one_line(tmp_path: Path) -> None:
    """The exports carry one network; exporting the first member of a mean (train.members) would export another
    model than the one the report scored: one line naming the folder, nothing written."""
    from ddk.seed_mean import SeedMean
    from pipeline.artifacts.models import load_model
    from tests.helpers.models import tiny_mean

    folder = tiny_mean(tmp_path / "ddk", input_lag_s=())
    assert isinstance(load_model(folder), SeedMean)
    for fmt, out in (("onnx", "ddk.onnx"), ("fmu", "ddk.fmu"), ("mpc", "ddk_mpc.bin")):
        extra: list[str | Path] = ["--episodes", tmp_path / "no_episodes"] if fmt == "mpc" else []
        res = ddk("export", fmt, "--model", folder, *extra, "--out", tmp_path / out)
        clean_error(res, folder, f"export {fmt}", "the mean of 2 trainings (train.members)")
        assert not (tmp_path / out).exists()


def test_export_onnx_writes_a_graph_onnxruntime_runs(model: Path, tmp_path: Path) -> None:
    out = tmp_path / "ddk.onnx"
    res = ddk("export", "onnx", "--model", model, "--out", out)
    assert res.code == 0, res.describe()
    assert "wrote" in " ".join(res.lines) and out.is_file()
    sess = ort.InferenceSession(str(out), providers=["CPUExecutionProvider"])
    names = {i.name for i in sess.get_inputs()}
    assert {"history", "state", "control"} <= names
    # oracle: the untrained model's normalisation is the identity and step 0 of DDK is the state itself
    s0 = np.array([[1.0, -2.0, 0.3, 12.0, 0.1, 0.02]])
    feeds = {i.name: np.zeros([d if isinstance(d, int) else 1 for d in i.shape]) for i in sess.get_inputs()}
    feeds["history"] = np.repeat(s0[:, None], feeds["history"].shape[1], axis=1)
    feeds["state"] = s0
    outs = dict(zip([o.name for o in sess.get_outputs()], sess.run(None, feeds), strict=True))
    np.testing.assert_allclose(outs["state_0"], s0, atol=1e-9)


def test_export_fmu_writes_an_fmu_with_its_sources(model: Path, tmp_path: Path) -> None:
    out = tmp_path / "ddk.fmu"
    res = ddk("export", "fmu", "--model", model, "--out", out)
    assert res.code == 0, res.describe()
    with zipfile.ZipFile(out) as z:
        names = set(z.namelist())
    assert "modelDescription.xml" in names and any(n.startswith("sources/") for n in names) and any(n.startswith("binaries/") for n in names)


@pytest.mark.parametrize("command", ["onnx", "fmu"])
def test_a_folder_that_is_not_a_sealed_koopman_model_is_one_line_naming_it(tmp_path: Path, command: str) -> None:
    folder = tmp_path / "physics"
    folder.mkdir()
    (folder / "config.json").write_text(json.dumps({"kind": "physics"}))
    out = tmp_path / f"m.{command}"
    res = ddk("export", command, "--model", folder, "--out", out)
    clean_error(res, folder)
    assert not out.exists()
