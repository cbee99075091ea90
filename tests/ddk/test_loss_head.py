"""`train.loss_head`: the steps 1 .. h scored one by one beside the stride's steps, against the step-by-step rollout."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from ddk.errors import ConfigError
from ddk.koopman import scored_steps
from ddk.losses import LossWeights, koopman_loss
from ddk.model import KoopmanNet
from ddk.model_config import ModelConfig
from ddk.train import TrainConfig

SMALL = ModelConfig(K=10, c=1, encoder_hidden=(16,), decoder_hidden=(16, 16))


def test_scored_steps_are_the_head_then_the_strides() -> None:
    np.testing.assert_array_equal(scored_steps(24, 6), [0, 6, 12, 18, 24])
    np.testing.assert_array_equal(scored_steps(24, 6, 3), [0, 1, 2, 3, 6, 12, 18, 24])
    np.testing.assert_array_equal(scored_steps(5, 1), np.arange(6))
    with pytest.raises(ValueError, match="below the stride"):
        scored_steps(24, 6, 6)
    with pytest.raises(ValueError, match="divide"):
        scored_steps(24, 7)


@pytest.mark.parametrize("kind", ["ddk", "deepedmd"])
def test_the_head_is_read_from_the_stepwise_rollout(kind: str) -> None:
    """The strided closed form plus the head's steps gives, at every scored step, what the plain step-by-step
    rollout gives there (a dense operator too)."""
    torch.manual_seed(2)
    net = KoopmanNet(SMALL, kind).double()
    states = torch.randn(3, 24 + SMALL.c, SMALL.m, dtype=torch.float64)
    controls = torch.randn(3, 24, SMALL.n, dtype=torch.float64)
    steps = scored_steps(24, 6, 4)
    full = net(states, controls, stepwise=True, stride=1)
    part = net(states, controls, stride=6, head=4)
    for key in ("z_roll", "s_pred", "s_true"):
        got, want = part[key], full[key]
        assert isinstance(got, torch.Tensor) and isinstance(want, torch.Tensor)
        np.testing.assert_allclose(got.detach().numpy(), want[:, steps].detach().numpy(), rtol=1e-9, atol=1e-12)


@pytest.mark.parametrize("gamma", [0.0, 1.5])
def test_each_head_step_counts_once_at_the_first_strides_weight(gamma: float) -> None:
    """L_mr with a head = stride x the weighted sum at the stride's steps + w_1 x the plain sum over steps 1 .. h,
    from the errors of the full stepwise rollout (w_k = k^-gamma over its mean; 1 without gamma)."""
    torch.manual_seed(3)
    net = KoopmanNet(SMALL, "ddk").double()
    states = torch.randn(4, 24 + SMALL.c, SMALL.m, dtype=torch.float64)
    controls = torch.randn(4, 24, SMALL.n, dtype=torch.float64)
    full = net(states, controls, stepwise=True, stride=1)
    err = (full["s_true"] - full["s_pred"]).pow(2).sum(-1).detach().numpy()  # (B, 25): steps 0 .. 24
    k = np.arange(1, 5)
    w = k**-gamma / np.mean(k**-gamma) if gamma else np.ones(4)
    want = np.mean(6 * (err[:, [6, 12, 18, 24]] * w).sum(-1) + w[0] * err[:, 1:4].sum(-1))
    _, terms = koopman_loss(net(states, controls, stride=6, head=3), net, LossWeights(horizon_gamma=gamma))
    assert terms["loss_mr"] == pytest.approx(want, rel=1e-10)


def test_the_head_is_every_step_before_the_first_stride() -> None:
    assert TrainConfig(loss_stride=20).head == 19
    assert TrainConfig(loss_stride=20, loss_head=False).head == 0
    assert TrainConfig(p=10, loss_stride=1).head == 0  # every step is scored already
    with pytest.raises(ConfigError, match="loss_head"):
        TrainConfig(loss_head=19)  # type: ignore[arg-type]
