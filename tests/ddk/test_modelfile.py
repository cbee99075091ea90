"""The model-file checksum covers config.json's content (normalisation included) and the weights, for every kind.

Oracle: real model folders of each built-in kind, saved by their own `save`; an edit of
the normalisation in config.json (issue 10: vx 2 s RMSE 3.08 -> 11.02 went unnoticed) or
one flipped bit in the weights is refused by `ddk.registry.load_model` in one line.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from ddk.baselines.constant import ConstantVelocity
from ddk.baselines.edmdc import EdmdcConfig
from ddk.baselines.edmdc import fit as fit_edmdc
from ddk.channels import STATE
from ddk.errors import ModelFileError
from ddk.model import ModelConfig
from ddk.modelfile import content_checksum, read_config
from ddk.normalise import Normalisation
from ddk.registry import load_model

NORM = Normalisation(
    state_names=STATE,
    control_names=("steer", "pedal"),
    state_center=np.array([0, 0, 0, 12.0, 0, 0]),
    state_scale=np.array([16.0, 4.0, 0.6, 8.0, 0.5, 0.4]),
    control_center=np.zeros(2),
    control_scale=np.array([8.0, 1.0]),
)


def _koopman(directory: Path) -> None:
    import torch

    from ddk.model import KoopmanNet, KoopmanPredictor

    torch.manual_seed(0)
    net = KoopmanNet(ModelConfig(m=6, n=2, K=8, encoder_hidden=(8,), decoder_hidden=(8,)), "ddk")
    KoopmanPredictor(net, NORM, {}).save(directory)


def _edmdc(directory: Path) -> None:
    rng = np.random.default_rng(0)
    states = np.cumsum(rng.normal(scale=0.1, size=(40, 11, 6)), axis=1)
    controls = rng.normal(size=(40, 10, 2))
    fit_edmdc(states, controls, NORM, EdmdcConfig()).save(directory)


def _constant(directory: Path) -> None:
    ConstantVelocity(0.02).save(directory)


SAVERS = {"ddk": _koopman, "edmdc": _edmdc, "constant_velocity": _constant}


@pytest.mark.parametrize("kind", sorted(SAVERS))
def test_a_saved_model_is_sealed_and_loads(tmp_path: Path, kind: str) -> None:
    SAVERS[kind](tmp_path / "m")
    desc = json.loads((tmp_path / "m" / "config.json").read_text())
    assert desc["checksum"] == content_checksum(desc)
    assert set(desc["files"]) == {p.name for p in (tmp_path / "m").iterdir() if p.name != "config.json"}
    assert load_model(tmp_path / "m").kind == kind


@pytest.mark.parametrize("kind", ["ddk", "edmdc"])
def test_an_edited_normalisation_is_refused(tmp_path: Path, kind: str) -> None:
    SAVERS[kind](tmp_path / "m")
    path = tmp_path / "m" / "config.json"
    desc = json.loads(path.read_text())
    desc["normalisation"]["state"]["vx"]["scale"] *= 2.0
    path.write_text(json.dumps(desc, indent=2))
    with pytest.raises(ModelFileError, match=r"config.json: content differs from its checksum"):
        load_model(tmp_path / "m")


def test_an_edited_constant_velocity_config_is_refused(tmp_path: Path) -> None:
    _constant(tmp_path / "m")
    path = tmp_path / "m" / "config.json"
    desc = json.loads(path.read_text())
    desc["config"]["dt"] = 0.01
    path.write_text(json.dumps(desc))
    with pytest.raises(ModelFileError, match="content differs from its checksum"):
        load_model(tmp_path / "m")


@pytest.mark.parametrize("kind", ["ddk", "edmdc"])
def test_a_flipped_bit_in_the_weights_is_refused(tmp_path: Path, kind: str) -> None:
    SAVERS[kind](tmp_path / "m")
    w = tmp_path / "m" / "weights.safetensors"
    data = bytearray(w.read_bytes())
    data[len(data) - 5] ^= 0x01  # inside the last tensor's values
    w.write_bytes(bytes(data))
    with pytest.raises(ModelFileError, match=r"weights.safetensors: checksum differs from config.json"):
        load_model(tmp_path / "m")


def test_a_config_without_checksum_is_refused(tmp_path: Path) -> None:
    (tmp_path / "config.json").write_text(json.dumps({"kind": "constant_velocity", "format_version": 1, "config": {"dt": 0.02}}))
    with pytest.raises(ModelFileError, match="no checksum"):
        read_config(tmp_path)
