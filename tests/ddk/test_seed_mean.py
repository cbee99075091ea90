"""DDK as the mean of several trainings (ddk.seed_mean): the stacked linear model DDK-MPC plans over is the mean."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch

from ddk.model import KoopmanNet, KoopmanPredictor, ModelConfig
from ddk.normalise import Normalisation
from ddk.predictor import LatentLinearModel, LinearisableReadout, PoseViews, Spectral, subsystem_of
from ddk.seed_mean import SeedMean, member_seeds
from tests.ddk.test_model import NORM  # the model tests' normalisation

CFG = ModelConfig(K=10, encoder_hidden=(16,), decoder_hidden=(16,), pose="latent", input_lag_s=(), coordinates="velocities")


def _member(seed: int, cfg: ModelConfig = CFG, norm: Normalisation = NORM) -> KoopmanPredictor:
    torch.manual_seed(seed)
    return KoopmanPredictor(KoopmanNet(cfg, "ddk"), norm, {"seed": seed})


def _inputs(B: int = 3, H: int = 30) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(1)
    return NORM.denormalise_state(rng.uniform(-1, 1, (B, 1, 6))), NORM.denormalise_control(rng.uniform(-1, 1, (B, H, 2)))


def test_the_stacked_linear_model_rolls_out_the_mean_of_the_members_predictions() -> None:
    """Oracle: each member's own `predict`. z_0 = encode (the members' latents stacked), z' = A z + B u with A
    block-diagonal and B stacked, read by read_linearised: the mean of the members' predictions, step by step; the
    Jacobian is the central difference of the read-out; the eigenvalues are the members' together."""
    members = [_member(0), _member(1), _member(2)]
    mean = SeedMean(members)
    assert isinstance(mean, (LatentLinearModel, LinearisableReadout, PoseViews, Spectral)) and subsystem_of(mean) is mean
    states, controls = _inputs()
    want = np.mean([p.predict(states, controls) for p in members], axis=0)
    np.testing.assert_allclose(mean.predict(states, controls), want, rtol=1e-12, atol=1e-12)
    z = mean.encode(NORM.normalise_state(states))
    assert z.shape == (3, 30) and mean.A.shape == (30, 30) and mean.B.shape == (30, 2)
    un = NORM.normalise_control(controls)
    read = []
    for k in range(controls.shape[1] + 1):
        read.append(mean.read_linearised(z)[0])
        if k < controls.shape[1]:
            z = z @ mean.A.T + un[:, k] @ mean.B.T
    np.testing.assert_allclose(NORM.denormalise_state(np.stack(read, axis=1)), want, rtol=1e-9, atol=1e-9)
    z0 = mean.encode(NORM.normalise_state(states))
    s, J = mean.read_linearised(z0, slice(3, 6))
    h = 1e-6
    fd = np.stack(
        [(mean.read_linearised(z0 + h * e)[0][:, 3:6] - mean.read_linearised(z0 - h * e)[0][:, 3:6]) / (2 * h) for e in np.eye(30)], axis=-1
    )
    np.testing.assert_allclose(J, fd, rtol=1e-6, atol=1e-8)
    np.testing.assert_allclose(np.sort_complex(mean.eigenvalues), np.sort_complex(np.linalg.eigvals(mean.A)), atol=1e-6)
    np.testing.assert_allclose(
        mean.predict_subsystem(states, controls), np.mean([p.predict_subsystem(states, controls) for p in members], axis=0), rtol=1e-12
    )


def test_the_kinematic_view_and_the_pose_scale_are_the_members() -> None:
    """with_pose: the mean of the members' views; the pose scale DDK-MPC integrates with: the members' mean (a
    member without one counts as 1)."""
    cfg = dataclasses.replace(CFG, pose="kinematic")
    a, b = _member(0, cfg), _member(1, cfg)
    b._pose_scale = np.array([1.02, 0.98])
    mean = SeedMean([a, b])
    states, controls = _inputs()
    scale = mean.pose_scale
    assert scale is not None
    np.testing.assert_allclose(scale, np.array([1.01, 0.99]))
    latent = mean.with_pose("latent")
    assert latent.pose == "latent" and mean.pose == "kinematic"
    np.testing.assert_allclose(
        latent.predict(states, controls), (a.with_pose("latent").predict(states, controls) + b.with_pose("latent").predict(states, controls)) / 2
    )
    assert SeedMean([_member(0), _member(1)]).pose_scale is None


def test_members_that_are_not_of_one_model_are_refused() -> None:
    other = dataclasses.replace(NORM, state_scale=NORM.state_scale * 2)
    with pytest.raises(ValueError, match="member 1's normalisation differs"):
        SeedMean([_member(0), _member(1, norm=other)])
    with pytest.raises(ValueError, match="member 1's model settings differ"):
        SeedMean([_member(0), _member(1, dataclasses.replace(CFG, pose="kinematic"))])
    with pytest.raises(ValueError, match="member 1's input lag differs"):
        SeedMean([_member(0), _member(1, dataclasses.replace(CFG, input_lag_s=(0.06, 0.1)))])
    with pytest.raises(ValueError, match="at least two members"):
        SeedMean([_member(0)])
    with pytest.raises(TypeError, match="member by member"):
        SeedMean([_member(0), _member(1)]).save(None)  # type: ignore[arg-type]


def test_member_seeds_start_at_the_seed_and_keep_the_seeds_means_apart() -> None:
    assert member_seeds(0, 4) == (0, 1000, 2000, 3000) and member_seeds(7, 2) == (7, 1007)
    assert not set(member_seeds(0, 4)) & set(member_seeds(1, 4))


@pytest.mark.parametrize(
    ("edit", "message"),
    [
        ({"seeds": [0, 1000, 2000]}, "lists 3 seeds but 2 members"),  # a member dropped from the list by hand
        ({"folders": ["../elsewhere"]}, "must lie inside the model's"),
        ({"folders": ["."]}, "must lie inside the model's"),  # the first member counted twice
        ({"folders": []}, "must list the other members' folders"),
    ],
)
def test_a_hand_edited_member_list_is_one_line_naming_the_file_not_a_smaller_or_other_mean(tmp_path, edit, message) -> None:
    """The damage each edit does (a mean of fewer trainings than recorded, a member from outside the folder) is refused
    with a ModelFileError naming config.json; the untouched folder loads as the mean of its two members."""
    import json

    from ddk.errors import ModelFileError
    from ddk.modelfile import write_config
    from ddk.registry import load_model
    from tests.helpers.models import tiny_mean

    folder = tiny_mean(tmp_path / "ddk")
    assert isinstance(load_model(folder), SeedMean)
    cfg = json.loads((folder / "config.json").read_text())
    cfg["training"]["members"] |= edit
    write_config(folder, cfg)
    with pytest.raises(ModelFileError, match=message) as err:
        load_model(folder)
    assert "config.json" in str(err.value)
