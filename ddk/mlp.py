"""The networks' multilayer perceptrons (torch) and their outputs and Jacobians in numpy (forward mode)."""

from __future__ import annotations

from collections.abc import Callable
from functools import partial

import numpy as np
import torch
from torch import nn

ACTIVATIONS: dict[str, Callable[[], nn.Module]] = {
    "relu": nn.ReLU,
    # In place after its Linear (whose output nothing else reads): autograd then keeps ELU's output
    # and takes the slope from it (out + 1 for x <= 0) instead of recomputing expm1 of the input,
    # ~3x cheaper backward; the forward is the same kernel, bit for bit.
    "elu": partial(nn.ELU, inplace=True),
    "tanh": nn.Tanh,
    "gelu": nn.GELU,
    "silu": nn.SiLU,
}


def mlp(sizes: list[int], activation: str) -> nn.Sequential:
    layers: list[nn.Module] = []
    for i, (a, b) in enumerate(zip(sizes[:-1], sizes[1:])):
        layers.append(nn.Linear(a, b))
        if i < len(sizes) - 2:
            layers.append(ACTIVATIONS[activation]())
    return nn.Sequential(*layers)


def mlp_layers(seq: nn.Sequential) -> list[tuple[np.ndarray, np.ndarray, nn.Module | None]]:
    """(W, b, activation after it or None) per Linear layer of an `mlp`, as float64 arrays of their
    own (copies: a float64 network's `.numpy()` would share, and follow, its weights' memory)."""
    mods = list(seq)
    out = []
    for i, mod in enumerate(mods):
        if isinstance(mod, nn.Linear):
            act = mods[i + 1] if i + 1 < len(mods) and not isinstance(mods[i + 1], nn.Linear) else None
            out.append((mod.weight.detach().double().numpy().copy(), mod.bias.detach().double().numpy().copy(), act))
    return out


def _activation_and_slope(act: nn.Module, a: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """sigma(a) and sigma'(a) for the activations of ACTIVATIONS."""
    if isinstance(act, nn.ELU):
        # torch's expm1 (vectorised) is ~4x numpy's on these sizes; e is 0 where a > 0, so the
        # value is max(a, 0) + e and, for alpha 1, the slope e + 1, bit for bit the piecewise forms
        neg = np.minimum(a, 0.0)
        e = np.expm1(neg, out=neg) if neg.size < 2048 else torch.from_numpy(neg).expm1_().numpy()  # torch's call costs ~6 us
        if act.alpha != 1.0:
            e *= act.alpha
        return np.maximum(a, 0.0) + e, e + 1.0 if act.alpha == 1.0 else np.where(a > 0, 1.0, e + act.alpha)
    if isinstance(act, nn.ReLU):
        return np.maximum(a, 0.0), (a > 0).astype(a.dtype)
    if isinstance(act, nn.Tanh):
        t = np.tanh(a)
        return t, 1.0 - t * t
    if isinstance(act, nn.SiLU):
        sg = 0.5 * (1.0 + np.tanh(0.5 * a))  # the logistic function, overflow-free
        return a * sg, sg * (1.0 + a * (1.0 - sg))
    if isinstance(act, nn.GELU) and act.approximate == "none":
        from scipy.special import erf

        cdf = 0.5 * (1.0 + erf(a / np.sqrt(2.0)))
        return a * cdf, cdf + a * np.exp(-0.5 * a * a) / np.sqrt(2.0 * np.pi)
    raise ValueError(f"no Jacobian for activation {act!r}")


Layers = list[tuple[np.ndarray, np.ndarray, nn.Module | None]]  # `mlp_layers`: (W, b, activation or None) per layer


def mlp_forward(layers: Layers, x: np.ndarray) -> np.ndarray:
    """An MLP's outputs (N, d_out) at inputs x (N, d_in), in numpy (the `mlp` itself, without torch's per-call cost):
    `mlp_slopes`' forward pass (the activations give their slopes at no extra pass)."""
    return mlp_slopes(layers, x)[0]


def mlp_jacobian(layers: Layers, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """An MLP's outputs (N, d_out) and Jacobians (N, d_out, d_in) at inputs x (N, d_in): forward mode,
    or reverse mode where the MLP has fewer outputs than inputs (a decoder: 6 states from 16 latents),
    which carries d_out instead of d_in tangents through the wide hidden layers."""
    h = np.asarray(x, dtype=np.float64)
    N, d_in = h.shape
    if layers and layers[-1][0].shape[0] < d_in:
        return _reverse(layers, h)
    # Tangents kept as (width, N d_in), so each layer is one BLAS product.
    T = np.broadcast_to(np.eye(d_in)[:, None, :], (d_in, N, d_in)).reshape(d_in, N * d_in)
    for W, b, act in layers:
        h = h @ W.T + b
        T = W @ T
        if act is not None:
            h, slope = _activation_and_slope(act, h)
            T = (T.reshape(-1, N, d_in) * slope.T[:, :, None]).reshape(-1, N * d_in)
    return h, T.reshape(-1, N, d_in).transpose(1, 0, 2)


def mlp_slopes(layers: Layers, x: np.ndarray) -> tuple[np.ndarray, list[np.ndarray | None]]:
    """An MLP's outputs (N, d_out) at inputs x (N, d_in) and each layer's activation slope (N, width)
    (None without an activation): the forward pass a reverse-mode product (`mlp_vjp`) runs back along."""
    h = np.asarray(x, dtype=np.float64)
    slopes: list[np.ndarray | None] = []
    for W, b, act in layers:
        h = h @ W.T + b
        slope = None
        if act is not None:
            h, slope = _activation_and_slope(act, h)
        slopes.append(slope)
    return h, slopes


def mlp_vjp(layers: Layers, slopes: list[np.ndarray | None], G: np.ndarray) -> np.ndarray:
    """Adjoints G (N, r, d_out) of the outputs at the N points of `mlp_slopes` -> G J (N, r, d_in):
    r rows of the Jacobian's left products, one BLAS product per layer."""
    N, r = G.shape[:2]
    G = G.reshape(N * r, -1)
    for (W, _, _), slope in zip(reversed(layers), reversed(slopes), strict=True):
        if slope is not None:
            G = (G.reshape(N, r, -1) * slope[:, None, :]).reshape(N * r, -1)
        G = G @ W
    return G.reshape(N, r, -1)


def _reverse(layers: Layers, h: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """`mlp_jacobian` by reverse mode: the forward pass keeps each activation's slope, then the
    output rows' adjoints run back through the layers (`mlp_vjp`)."""
    h, slopes = mlp_slopes(layers, h)
    # the last layer's adjoint is its own W at every point (d out / d out = I): no product needed
    (W_last, _, _), slope_last = layers[-1], slopes[-1]
    G = np.broadcast_to(W_last, (len(h), *W_last.shape))  # (N, d_out, width)
    if slope_last is not None:
        G = W_last * slope_last[:, :, None]
    return h, mlp_vjp(layers[:-1], slopes[:-1], G)
