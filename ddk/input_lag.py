"""The actuators' lag between the command a log records and what the car does: a first-order lag per control.

A car's log holds the commands (steering wheel, pedal); the rack and the powertrain follow them with a lag
(the synthetic SUV: 60 ms steering, pipeline/synth/vehicle.py `tau_steer`). A model whose input is the
command itself answers faster than the car, and an MPC on it corrects at high frequency what the car has
not yet done (docs/2026-12-24-actuator-lag.md). With `model.input_lag_s` the Koopman model's input is the
lagged command instead, w, one first-order lag per control (time constant tau, a = exp(-dt / tau); tau 0:
w = u):

    w_k = a w_{k-1} + (1 - a) u_k,   z_{k+1} = A z_k + B w_k,

started at w_{-1} = u_0 where the past is not known (a window of recorded data: the lag settled at its
first command). DDK-MPC knows the commands it applied, so it carries w exactly: `augment` makes the lag
part of the latent state, [z; w_L] for the lagged controls L, and the problem stays linear.

Every coefficient is per control; the filter is linear with unit gain at rest, so it gives the same
(to rounding) on physical and on normalised controls.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import torch
from scipy.signal import lfilter

from ddk.channels import DT

__all__ = ["LagState", "augment", "coefficients", "lag", "lag_torch"]


def coefficients(taus: Sequence[float], dt: float = DT) -> np.ndarray:
    """a_i = exp(-dt / tau_i) per control, 0 where tau_i is 0 (no lag)."""
    t = np.asarray(taus, dtype=np.float64)
    if t.ndim != 1 or not np.all(np.isfinite(t)) or np.any(t < 0):
        raise ValueError(f"lag time constants must be finite and >= 0, got {list(taus)}")
    if not dt > 0:
        raise ValueError(f"dt must be positive, got {dt}")
    return np.where(t > 0, np.exp(-dt / np.where(t > 0, t, 1.0)), 0.0)


def lag(u: np.ndarray, a: np.ndarray) -> np.ndarray:
    """w (..., H, n) of controls u (..., H, n): w_k = a w_{k-1} + (1 - a) u_k along axis -2, w_{-1} = u_0."""
    u = np.asarray(u)
    a = np.asarray(a, dtype=np.float64)
    if u.ndim < 2 or u.shape[-1] != len(a):
        raise ValueError(f"controls must be (..., H, {len(a)}), got {u.shape}")
    w = u.copy()
    if u.shape[-2] == 0:
        return w
    for i in np.flatnonzero(a > 0):
        col = u[..., i].astype(np.float64)
        zi = a[i] * col[..., :1]  # the filter's state before u_0: w_{-1} = u_0
        w[..., i], _ = lfilter([1.0 - a[i]], [1.0, -a[i]], col, axis=-1, zi=zi)
    return w


def lag_torch(u: torch.Tensor, a: np.ndarray) -> torch.Tensor:
    """`lag` of a tensor (..., H, n), on its device and in its dtype. Controls are data: the lag carries no
    gradient (scipy's filter; a loop over H steps in torch would cost a tenth of a training step)."""
    if u.requires_grad:
        raise ValueError("lag_torch: the controls must not require a gradient")
    return torch.from_numpy(lag(u.detach().cpu().numpy(), a)).to(device=u.device, dtype=u.dtype)


def augment(A: np.ndarray, B: np.ndarray, a: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The latent model z' = A z + B w with the lag's states w_L of the lagged controls L (a > 0) as
    states of its own: x = [z; w_L], x' = A2 x + B2 u with

        A2 = [[A, B_L diag(a_L)], [0, diag(a_L)]],   B2 = [[B diag(1 - a)], [E_L diag(1 - a_L)]],

    E_L the rows of the identity for L. Returns (A2, B2, L)."""
    A, B, a = np.asarray(A, dtype=np.float64), np.asarray(B, dtype=np.float64), np.asarray(a, dtype=np.float64)
    K, n = B.shape
    if A.shape != (K, K) or a.shape != (n,):
        raise ValueError(f"augment needs A ({K}, {K}) and a ({n},); got {A.shape}, {a.shape}")
    L = np.flatnonzero(a > 0)
    A2 = np.zeros((K + len(L), K + len(L)))
    A2[:K, :K] = A
    A2[:K, K:] = B[:, L] * a[L]
    A2[K:, K:] = np.diag(a[L])
    B2 = np.zeros((K + len(L), n))
    B2[:K] = B * (1.0 - a)
    B2[K + np.arange(len(L)), L] = 1.0 - a[L]
    return A2, B2, L


class LagState:
    """The lag's state w_L after the commands applied so far (normalised), for a tracker: `apply` each
    command as it is sent; the first one applied is taken as settled (w = u)."""

    def __init__(self, a: np.ndarray) -> None:
        self.a = np.asarray(a, dtype=np.float64)
        self.lagged = np.flatnonzero(self.a > 0)
        self.w: np.ndarray | None = None

    def apply(self, u: np.ndarray) -> None:
        u = np.asarray(u, dtype=np.float64)[self.lagged]
        aL = self.a[self.lagged]
        self.w = u.copy() if self.w is None else aL * self.w + (1.0 - aL) * u
