"""The paper's training loss, eq. (14)-(15), on the tensors `KoopmanNet.forward` returns.

L   = alpha_1 L_r + alpha_2 L_l + alpha_3 L_mr + alpha_4 l_2
L_r  = mean_i ||s_i - dec(z_i)||^2               (reconstruction; i = 0..p, the paper's i = 1..p plus s_0,
                                                  which is what a prediction starts from)
L_l  = 1/p sum_{i=1..p} ||z_i - K^i z_0||^2      (linearity of the latent dynamics)
L_mr = sum_{i=1..p} ||s_i - dec(K^i z_0)||^2     (multi-step reconstruction: a sum, as in the paper;
                                                  optionally weighted by horizon, LossWeights.horizon_gamma)
l_2  = squared norm of every trainable tensor    (encoder, decoder, eigenvalue parameters or A, B)

Squared norms are over the channel axis; every term is averaged over the batch.
With a loss stride s (train.loss_stride; a deviation from the paper, which scores
every step) the terms are evaluated at steps 0, s, 2s, .., p only: L_r and L_l
are then means over those steps and L_mr is s times their sum, an unbiased
estimate of the paper's sum that keeps its scale. A head h (train.loss_head < s)
scores steps 1 .. h as well, each once in L_mr (the short horizons an MPC plans
over, which the stride alone never scores) and in the means of L_r and L_l.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import cast

import torch
from torch import nn


@dataclass(frozen=True)
class LossWeights:
    alpha_r: float = 1.0
    alpha_l: float = 1.0
    alpha_mr: float = 1.0
    alpha_l2: float = 1e-6
    # L_mr horizon weighting (0 = the paper's plain sum): the scored step i of n gets weight
    # proportional to i^-gamma, normalised to mean 1, so that near steps count as much as far ones
    # relative to the error each horizon can reach (errors grow with the horizon)
    horizon_gamma: float = 0.0


TERMS = ("loss_r", "loss_l", "loss_mr", "l2")


def koopman_loss(out: dict[str, torch.Tensor], net: nn.Module, w: LossWeights) -> tuple[torch.Tensor, dict[str, float]]:
    """Weighted total and each term (as floats, for the training curve)."""
    s, s_rec, s_pred = out["s_true"], out["s_rec"], out["s_pred"]  # (B, p+1, m)
    z_enc, z_roll = out["z_enc"], out["z_roll"]  # (B, p+1, K)
    loss_r = (s - s_rec).pow(2).sum(-1).mean()
    loss_l = (z_enc[:, 1:] - z_roll[:, 1:]).pow(2).sum(-1).mean()
    # Scored at every stride-th step only: the sum over p steps is estimated as stride x the sum over those.
    # The head's steps (1 .. head, scored one by one before the first stride-th) each stand for themselves,
    # at the weight of the first stride-th step.
    head = int(out.get("head", 0))
    per_step = (s[:, 1 + head :] - s_pred[:, 1 + head :]).pow(2).sum(-1)  # (B, n)
    first_weight: torch.Tensor | float = 1.0
    if w.horizon_gamma:
        i = torch.arange(1, per_step.shape[1] + 1, dtype=per_step.dtype, device=per_step.device)
        hw = i.pow(-w.horizon_gamma)
        hw = hw / hw.mean()
        per_step = per_step * hw
        first_weight = hw[0]
    loss_mr = out.get("stride", 1) * per_step.sum(-1).mean()
    if head:
        per_head = (s[:, 1 : 1 + head] - s_pred[:, 1 : 1 + head]).pow(2).sum(-1)  # (B, head)
        loss_mr = loss_mr + first_weight * per_head.sum(-1).mean()
    l2 = cast(torch.Tensor, sum(p.pow(2).sum() for p in net.parameters() if p.requires_grad))  # a net has trainable parameters
    total = w.alpha_r * loss_r + w.alpha_l * loss_l + w.alpha_mr * loss_mr + w.alpha_l2 * l2
    terms = {"loss_r": loss_r, "loss_l": loss_l, "loss_mr": loss_mr, "l2": l2}
    return total, {k: float(v.detach()) for k, v in terms.items()}
