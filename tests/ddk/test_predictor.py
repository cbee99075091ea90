"""What each real model can do beyond predicting (ddk.predictor's capability Protocols).

The truth is what each model is (the paper's variants, the baselines' mathematics), written down
as a table, and each claimed capability is then used; an unclaimed one fails on the model itself.
"""

from __future__ import annotations

import numpy as np
import pytest
import torch

from ddk.baselines.constant import ConstantVelocity
from ddk.baselines.edmdc import Dictionary, Edmdc, EdmdcConfig
from ddk.baselines.physics import BicycleCoefficients, BicycleModel, PhysicsConfig
from ddk.model import KoopmanNet, KoopmanPredictor, ModelConfig
from ddk.normalise import Normalisation
from ddk.predictor import LatentLinearModel, LinearisableReadout, PoseViews, Predictor, Spectral, Summarised, subsystem_of

NORM = Normalisation(
    ("x", "y", "yaw", "vx", "vy", "yaw_rate"), ("steer", "pedal"), np.array([0, 0, 0, 10.0, 0, 0]), np.ones(6), np.zeros(2), np.ones(2)
)
CFG = ModelConfig(K=10, c=1, encoder_hidden=(8,), decoder_hidden=(8,), readout="paper", state_dynamics="diagonal", pose="latent")

# kind -> (subsystem, eigenvalues, latent linear model, linearisable read-out, pose views, fit summary).
# DDK, its paper form and DeepEDMD hold the state in the latent (z = [s; g(s)]), so the leading block
# of A is a model of the state; WDDK and LRAN lift the state away and have none (paper, Table 1).
# EDMDc has A and B but a fixed dictionary, no encoder for DDK-MPC; the physics model's eigenvalues
# are those of its linearisation; constant velocity only predicts.
CAPABILITIES = {
    "ddk": (True, True, True, True, True, False),
    "ddk_paper": (True, True, True, True, True, False),
    "deepedmd": (True, True, True, True, True, False),
    "wddk": (False, True, True, True, True, False),
    "lran": (False, True, True, True, True, False),
    "edmdc": (False, True, False, False, False, True),
    "physics": (False, True, False, False, False, True),
    "constant_velocity": (False, False, False, False, False, False),
}


def _model(kind: str) -> Predictor:
    if kind == "edmdc":
        rng = np.random.default_rng(0)
        dictionary = Dictionary("state", 6, np.zeros((0, 6)), np.zeros((0, 6)), "gaussian", 1.0, False)
        return Edmdc(0.9 * np.eye(6) + 0.01 * rng.normal(size=(6, 6)), rng.normal(size=(6, 2)), dictionary, NORM, EdmdcConfig(lift="state"))
    if kind == "physics":
        coef = BicycleCoefficients(50.0, -90.0, 5.0, 30.0, 4.0, -40.0, 3.0, 8.0, 4e-4, 0.15)
        return BicycleModel(coef, PhysicsConfig(steering_ratio=16.0), vx_ref=10.0)
    if kind == "constant_velocity":
        return ConstantVelocity()
    torch.manual_seed(0)
    return KoopmanPredictor(KoopmanNet(CFG, kind), NORM)


@pytest.mark.parametrize("kind", sorted(CAPABILITIES))
def test_each_model_has_the_capabilities_it_is_made_with(kind: str) -> None:
    model = _model(kind)
    assert isinstance(model, Predictor) and model.kind == kind
    got = (
        subsystem_of(model) is not None,
        isinstance(model, Spectral),
        isinstance(model, LatentLinearModel),
        isinstance(model, LinearisableReadout),
        isinstance(model, PoseViews),
        isinstance(model, Summarised),
    )
    assert got == CAPABILITIES[kind]

    states = NORM.denormalise_state(np.random.default_rng(1).uniform(-1, 1, (2, model.history, 6)))
    controls = np.zeros((2, 5, 2))
    sub = subsystem_of(model)
    if sub is not None:  # the claimed subsystem rolls out
        assert sub.predict_subsystem(states, controls).shape == (2, 6, 6)
    elif isinstance(model, KoopmanPredictor):  # a variant without the state in z refuses it itself
        with pytest.raises(ValueError, match="no interpretable subsystem"):
            model.predict_subsystem(states, controls)
    if isinstance(model, Spectral):
        assert np.asarray(model.eigenvalues).ndim == 1 and len(model.eigenvalues) > 0
    else:
        with pytest.raises(AttributeError):
            model.eigenvalues  # type: ignore[attr-defined]  # noqa: B018
    if isinstance(model, LatentLinearModel):
        z = model.encode(NORM.normalise_state(states))
        assert z.shape == (2, model.A.shape[0]) and model.B.shape == (model.A.shape[0], 2)
    if isinstance(model, LinearisableReadout):
        s, J = model.read_linearised(np.zeros((3, CFG.K)))
        assert s.shape == (3, 6) and J.shape == (3, 6, CFG.K)
