"""The linear latent dynamics z' = A z + B u: operators and their rollouts.

Two operators, chosen by the model's variant table (ddk/model.py):

- `EigenOperator` (DDK, WDDK): A is block-diagonal, built from trainable
  eigenvalues: K // 2 conjugate pairs as 2x2 blocks [[C, P], [-P, C]] followed
  by K % 2 real ones (paper eq. (8)-(9)). Each pair acts on its two latent
  entries (a, b) like the complex number mu = C - iP on w = a + ib, so A^k is
  the elementwise power mu^k and a p-step rollout with inputs is a causal
  convolution of the input sequence with the powers mu^0 .. mu^(p-1). That is
  computed exactly, in closed form and vectorised over the horizon, by one
  (p x p) lower-triangular Toeplitz matrix per mode.
- `DenseOperator` (DeepEDMD, LRAN): A is a dense trainable K x K matrix; there is
  no closed form, so it rolls out step by step.

Training uses `rollout_strided` (both operators): the latent state at every s-th
step only, exactly, from the controls and B, in two levels (the forcing of each
block of s steps as one matrix product, then the H/s block steps), so that a
long training horizon whose losses are scored at every s-th step stays cheap.

Stable parameterisation (default): every eigenvalue is r e^{i theta} with
log r = log(max_radius) - exp(nu), so 0 < r < max_radius < 1 whatever nu is,
and Adam's steps on nu move log(1 - r) evenly, which keeps radii near 1 (slow,
almost integrating modes of a vehicle sampled at 20 ms) trainable. The paper's
free (C, P, R) form stays available (`stable=False`) for comparison: nothing
stops its modes from leaving the unit circle.
"""

from __future__ import annotations

import math

import numpy as np
import torch
from torch import nn

# Horizon chunk for closed-form rollouts: beyond it the horizon is processed in
# consecutive chunks (still exact), so memory stays O(B * H * K + chunk^2 * K).
CHUNK = 128


def n_pairs(K: int) -> int:
    return K // 2


def n_real(K: int) -> int:
    return K % 2


def to_modes(z: torch.Tensor, K: int) -> tuple[torch.Tensor, torch.Tensor]:
    """Split latent vectors (..., K) into complex pair coordinates (..., K//2) and real ones (..., K%2)."""
    P = n_pairs(K)
    w = torch.complex(z[..., 0 : 2 * P : 2], z[..., 1 : 2 * P : 2])
    return w, z[..., 2 * P :]


def from_modes(w: torch.Tensor, r: torch.Tensor) -> torch.Tensor:
    """Inverse of `to_modes`: interleave (re, im) of each pair, then the real modes."""
    pairs = torch.stack([w.real, w.imag], dim=-1).flatten(-2)  # (..., 2P)
    return torch.cat([pairs, r], dim=-1)


def block_matrix(C: torch.Tensor, P: torch.Tensor, R: torch.Tensor) -> torch.Tensor:
    """A = diag([[C_j, P_j], [-P_j, C_j]] ..., R_1, ...) (paper eq. (8)-(9))."""
    npair, nreal = C.shape[0], R.shape[0]
    K = 2 * npair + nreal
    A = torch.zeros(K, K, dtype=C.dtype, device=C.device)
    idx = torch.arange(npair, device=C.device) * 2
    A[idx, idx] = C
    A[idx + 1, idx + 1] = C
    A[idx, idx + 1] = P
    A[idx + 1, idx] = -P
    ridx = torch.arange(nreal, device=C.device) + 2 * npair
    A[ridx, ridx] = R
    return A


def _toeplitz(powers: torch.Tensor, H: int) -> torch.Tensor:
    """(H, H, M) with T[k, i] = powers[k - i] for i <= k, else 0.

    Row k is the output z_{k+1}; column i is the input u_i; powers[j] = mu^j.
    """
    k = torch.arange(H, device=powers.device)
    lag = k[:, None] - k[None, :]  # (H, H)
    T = powers[lag.clamp(min=0)]  # (H, H, M)
    return T * (lag >= 0)[..., None].to(T.dtype)


def scored_steps(p: int, stride: int, head: int = 0) -> np.ndarray:
    """The steps the losses score: 0, then 1 .. head one by one, then stride, 2 stride, .. p."""
    if stride < 1 or p % stride:
        raise ValueError(f"stride {stride} must be >= 1 and divide p={p}")
    if not 0 <= head < stride:
        raise ValueError(f"head {head} must be >= 0 and below the stride {stride}")
    return np.concatenate([np.arange(head + 1), stride * np.arange(1, p // stride + 1)])


class EigenOperator(nn.Module):
    """Block-diagonal A from trainable eigenvalues, with a closed-form rollout."""

    def __init__(
        self,
        K: int,
        stable: bool = True,
        max_radius: float = 0.99999,
        init_radius: tuple[float, float] = (0.9, 0.999),
        init_angle_max: float = 0.2,
        generator: torch.Generator | None = None,
    ) -> None:
        super().__init__()
        if not 0.0 < max_radius < 1.0:
            raise ValueError(f"max_radius must lie in (0, 1), not {max_radius}")
        lo, hi = init_radius
        if not 0.0 < lo <= hi < 1.0 or (stable and hi >= max_radius):
            raise ValueError(f"init_radius {init_radius} must satisfy 0 < lo <= hi < max_radius")
        self.K, self.stable, self.max_radius = K, stable, max_radius
        npair, nreal = n_pairs(K), n_real(K)
        # Ring initialisation (radii uniform in [lo, hi], slow angles): modes that
        # neither vanish nor explode over the training horizon.
        r0 = lo + (hi - lo) * torch.rand(npair + nreal, generator=generator, dtype=torch.float64)
        th0 = init_angle_max * torch.rand(npair, generator=generator, dtype=torch.float64)
        if stable:
            # log r = log(max_radius) - exp(nu)  =>  nu = log(log(max_radius) - log r)
            nu = torch.log(math.log(max_radius) - torch.log(r0))
            self.nu = nn.Parameter(nu.float())
            self.theta = nn.Parameter(th0.float())
        else:
            mu = torch.polar(r0[:npair], th0)  # mu = C - iP
            self.C = nn.Parameter(mu.real.float())
            self.P = nn.Parameter((-mu.imag).float())
            self.R = nn.Parameter(r0[npair:].float())

    # -- eigenvalues -------------------------------------------------------
    def pair_polar(self) -> tuple[torch.Tensor, torch.Tensor]:
        """Radius and angle of each pair's multiplier mu = C - iP."""
        npair = n_pairs(self.K)
        if self.stable:
            r = torch.exp(math.log(self.max_radius) - torch.exp(self.nu[:npair]))
            return r, self.theta
        return torch.hypot(self.C, self.P), torch.atan2(-self.P, self.C)

    def real_values(self) -> torch.Tensor:
        npair = n_pairs(self.K)
        if self.stable:
            # Positive real modes only: a negative real eigenvalue flips sign every
            # 20 ms step, which no sampled vehicle signal does.
            return torch.exp(math.log(self.max_radius) - torch.exp(self.nu[npair:]))
        return self.R

    def blocks(self) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """(C, P, R) of eq. (9)."""
        r, th = self.pair_polar()
        return r * torch.cos(th), -r * torch.sin(th), self.real_values()

    def matrix(self) -> torch.Tensor:
        return block_matrix(*self.blocks())

    def eigenvalues(self) -> torch.Tensor:
        """Complex eigenvalues of A: C_j + iP_j, C_j - iP_j for each pair, then the real ones."""
        C, P, R = self.blocks()
        pairs = torch.stack([torch.complex(C, P), torch.complex(C, -P)], dim=-1).flatten()
        return torch.cat([pairs, torch.complex(R, torch.zeros_like(R))])

    # -- closed-form powers and rollout ------------------------------------
    def powers(self, H: int) -> tuple[torch.Tensor, torch.Tensor]:
        """mu^j for j = 0..H: complex (H+1, K//2) for pairs and real (H+1, K%2)."""
        r, th = self.pair_polar()
        j = torch.arange(H + 1, device=r.device, dtype=r.dtype)[:, None]
        pw = torch.polar(r[None] ** j, th[None] * j)
        R = self.real_values()
        # |R|^j with the sign of R^j: stable reals are positive; free ones may not be.
        pr = R.abs()[None] ** j * torch.where((R[None] < 0) & (j % 2 == 1), -1.0, 1.0)
        return pw, pr

    def rollout(self, z0: torch.Tensor, v: torch.Tensor, chunk: int = CHUNK) -> torch.Tensor:
        """z_0 .. z_H from z0 (B, K) and the forcing v_k = B u_k (B, H, K), in closed form.

        z_k = A^k z_0 + sum_{i<k} A^(k-1-i) v_i, per mode: w_k = mu^k w_0 + (T g)_k.
        Returns (B, H + 1, K).
        """
        H = v.shape[1]
        L = min(H, chunk)
        pw, pr = self.powers(L)
        Tw, Tr = _toeplitz(pw[:L], L), _toeplitz(pr[:L], L)  # (L, L, M)
        w, r = to_modes(z0, self.K)  # (B, P), (B, R)
        gw, gr = to_modes(v, self.K)  # (B, H, P), (B, H, R)
        outs_w, outs_r = [w[:, None]], [r[:, None]]
        for s in range(0, H, L):
            n = min(L, H - s)
            # Free response mu^(k+1) w_s plus the forced convolution within the chunk.
            ow = pw[None, 1 : n + 1] * w[:, None] + torch.einsum("kim,bim->bkm", Tw[:n, :n], gw[:, s : s + n])
            orr = pr[None, 1 : n + 1] * r[:, None] + torch.einsum("kim,bim->bkm", Tr[:n, :n], gr[:, s : s + n])
            outs_w.append(ow)
            outs_r.append(orr)
            w, r = ow[:, -1], orr[:, -1]
        return from_modes(torch.cat(outs_w, dim=1), torch.cat(outs_r, dim=1))

    def rollout_strided(self, z0: torch.Tensor, controls: torch.Tensor, Bmat: torch.Tensor, stride: int) -> torch.Tensor:
        """z_0, z_s, z_2s, .. z_H of z' = A z + Bmat u (s = stride; H = controls.shape[1], a multiple of s), exactly.

        z0 (B, K), controls (B, H, n), Bmat (K, n) -> (B, H / s + 1, K). Two
        levels of closed form: within each block of s steps the forcing
        G_b = sum_j mu^(s-1-j) (Bmat u_(bs+j)) is one matrix product of the
        controls, reshaped (B H/s, s n), with an (s n, 2M) weight; then the block
        recursion w_(b+1) = mu^s w_b + G_b is one (H/s x H/s) lower-triangular
        Toeplitz product per mode with the powers of mu^s. Cost O(B H n M +
        B (H/s)^2 M) instead of O(B H^2 M), so a long training horizon costs
        little when only every s-th step is scored. Real arithmetic throughout (a
        pair (a, b) times mu = c + i d is (ac - bd, ad + bc)): complex batched
        products are several times slower on CPU, and slicing (B, H, K) forcing
        tensors costs more than the arithmetic.
        """
        Bn, H, n = controls.shape
        if stride < 1 or H % stride:
            raise ValueError(f"horizon {H} is not a multiple of stride {stride}")
        nb, npair, nreal = H // stride, n_pairs(self.K), n_real(self.K)
        r, th = self.pair_polar()
        # The real modes act as pairs with angle 0 and no imaginary part.
        rad = torch.cat([r, self.real_values()])  # (M,)
        ang = torch.cat([th, th.new_zeros(nreal)])
        Ba = torch.cat([Bmat[0 : 2 * npair : 2], Bmat[2 * npair :]])  # (M, n): forcing of the real parts
        Bb = torch.cat([Bmat[1 : 2 * npair : 2], Bmat.new_zeros(nreal, n)])  # imaginary parts
        a0 = torch.cat([z0[:, 0 : 2 * npair : 2], z0[:, 2 * npair :]], dim=-1)  # (B, M)
        b0 = torch.cat([z0[:, 1 : 2 * npair : 2], z0.new_zeros(Bn, nreal)], dim=-1)
        # Within-block weights mu^(s-1-j), j = 0..s-1, folded into B.
        j = torch.arange(stride - 1, -1, -1, device=rad.device, dtype=rad.dtype)[:, None]
        wr, wi = rad**j * torch.cos(ang * j), rad**j * torch.sin(ang * j)  # (s, M)
        Wa = wr[:, None, :] * Ba.T[None] - wi[:, None, :] * Bb.T[None]  # (s, n, M)
        Wb = wi[:, None, :] * Ba.T[None] + wr[:, None, :] * Bb.T[None]
        W = torch.cat([Wa, Wb], dim=-1).reshape(stride * n, -1)  # (s n, 2M)
        G = (controls.reshape(Bn * nb, stride * n) @ W).reshape(Bn, nb, 2, -1)  # (B, nb, [a|b], M)
        # Powers of mu^s: q^k, k = 0..nb.
        k = stride * torch.arange(nb + 1, device=rad.device, dtype=rad.dtype)[:, None]
        qr, qi = rad**k * torch.cos(ang * k), rad**k * torch.sin(ang * k)  # (nb + 1, M)
        idx = torch.arange(nb, device=rad.device)
        lag = idx[:, None] - idx[None, :]
        mask = (lag >= 0).to(rad.dtype)[..., None]
        Tr, Ti = qr[lag.clamp(min=0)] * mask, qi[lag.clamp(min=0)] * mask  # (nb, nb, M)
        # One real batched product per mode: [[Tr, -Ti], [Ti, Tr]] @ [Ga; Gb].
        T = torch.cat([torch.cat([Tr, -Ti], 1), torch.cat([Ti, Tr], 1)], 0).permute(2, 0, 1)  # (M, 2nb, 2nb)
        F = (T @ G.permute(3, 2, 1, 0).reshape(-1, 2 * nb, Bn)).permute(2, 1, 0)  # (B, 2nb, M)
        oa = qr[None, 1:] * a0[:, None] - qi[None, 1:] * b0[:, None] + F[:, :nb]
        ob = qi[None, 1:] * a0[:, None] + qr[None, 1:] * b0[:, None] + F[:, nb:]
        oa = torch.cat([a0[:, None], oa], 1)  # (B, nb + 1, M)
        ob = torch.cat([b0[:, None], ob], 1)
        pairs = torch.stack([oa[..., :npair], ob[..., :npair]], dim=-1).flatten(-2)
        return torch.cat([pairs, oa[..., npair:]], dim=-1)

    def rollout_stepwise(self, z0: torch.Tensor, v: torch.Tensor) -> torch.Tensor:
        """The same rollout one matrix step at a time (the baseline the closed form is checked against)."""
        return rollout_stepwise(self.matrix(), z0, v)


class DenseOperator(nn.Module):
    """A dense trainable K x K matrix (DeepEDMD, LRAN): no closed form, rolls out step by step."""

    stable = False

    def __init__(self, K: int, init: torch.Tensor) -> None:
        super().__init__()
        self.K = K
        self.A = nn.Parameter(init.clone().float())

    def matrix(self) -> torch.Tensor:
        return self.A

    def eigenvalues(self) -> torch.Tensor:
        return torch.linalg.eigvals(self.A.detach().double())

    def rollout(self, z0: torch.Tensor, v: torch.Tensor, chunk: int = CHUNK) -> torch.Tensor:
        return rollout_stepwise(self.A, z0, v)

    def rollout_stepwise(self, z0: torch.Tensor, v: torch.Tensor) -> torch.Tensor:
        return rollout_stepwise(self.A, z0, v)

    def rollout_strided(self, z0: torch.Tensor, controls: torch.Tensor, Bmat: torch.Tensor, stride: int) -> torch.Tensor:
        """z_0, z_s, .. z_H of z' = A z + Bmat u: (B, K), (B, H, n), (K, n) -> (B, H / s + 1, K).

        No closed form for a dense A, but two levels still help: the forcing of
        each block of s steps, sum_j A^(s-1-j) Bmat u_(bs+j), is one matrix product
        with the stacked (s n, K) weights [A^(s-1) Bmat; ..; Bmat], and only the
        H / s block steps z <- A^s z + G_b run sequentially.
        """
        Bn, H, n = controls.shape
        if stride < 1 or H % stride:
            raise ValueError(f"horizon {H} is not a multiple of stride {stride}")
        nb = H // stride
        A = self.A.to(z0.dtype)
        pw = [Bmat.to(z0.dtype)]  # A^j Bmat, j = 0..s-1
        for _ in range(stride - 1):
            pw.append(A @ pw[-1])
        W = torch.stack(pw[::-1]).transpose(1, 2).reshape(stride * n, self.K)  # row block j: (A^(s-1-j) Bmat)^T
        G = (controls.reshape(Bn * nb, stride * n) @ W).reshape(Bn, nb, self.K)
        As = torch.linalg.matrix_power(A, stride)
        return rollout_stepwise(As, z0, G)


def rollout_strided_dense(A: torch.Tensor, z0: torch.Tensor, controls: torch.Tensor, Bmat: torch.Tensor, stride: int) -> torch.Tensor:
    """z_0, z_s, .. z_H of z' = A z + Bmat u for any square A: (B, K), (B, H, n), (K, n) -> (B, H / s + 1, K).

    The forcing of each block of s steps, sum_j A^(s-1-j) Bmat u_(bs+j), is one matrix product with
    the stacked (s n, K) weights [A^(s-1) Bmat; ..; Bmat]; only the H / s block steps
    z <- A^s z + G_b run sequentially.
    """
    Bn, H, n = controls.shape
    if stride < 1 or H % stride:
        raise ValueError(f"horizon {H} is not a multiple of stride {stride}")
    nb, K = H // stride, A.shape[0]
    A = A.to(z0.dtype)
    pw = [Bmat.to(z0.dtype)]  # A^j Bmat, j = 0..s-1
    for _ in range(stride - 1):
        pw.append(A @ pw[-1])
    W = torch.stack(pw[::-1]).transpose(1, 2).reshape(stride * n, K)  # row block j: (A^(s-1-j) Bmat)^T
    G = (controls.reshape(Bn * nb, stride * n) @ W).reshape(Bn, nb, K)
    return rollout_stepwise(torch.linalg.matrix_power(A, stride), z0, G)


class CoupledOperator(nn.Module):
    """A for z = [s; g]: the features g (the encoder's K - m outputs) evolve by the paper's
    block-diagonal eigenvalue operator, and the physical state s by a learned m x m block plus a
    coupling from the features:

        s' = (I + a D) s + a E g + B_s u,    g' = Lambda g + B_g u,

    a = `rate` (a fixed scale: a per-step increment is small against the state, and Adam's step is
    in parameter units). The state is then a linear observable of the eigenfunctions and of itself
    (Koopman modes), so position can integrate a velocity-like feature; with the paper's
    block-diagonal A the state entries are eigen-coordinates themselves, paired in rotations
    ((x, y), (yaw, vx), (vy, yaw rate)), and position never integrates velocity (docs/tuning.md).
    Block upper-triangular: the eigenvalues are Lambda's and those of I + a D. No closed form:
    it rolls out like the dense operator (block-strided).
    """

    stable = False

    def __init__(self, K: int, m: int, features: EigenOperator, rate: float = 0.01) -> None:
        super().__init__()
        if not 1 <= m < K or features.K != K - m:
            raise ValueError(f"a coupled operator needs 1 <= m < K and K - m feature modes (K={K}, m={m}, features {features.K})")
        self.K, self.m, self.rate = K, m, float(rate)
        self.features = features
        self.D = nn.Parameter(torch.zeros(m, m))
        self.E = nn.Parameter(torch.zeros(m, K - m))

    def matrix(self) -> torch.Tensor:
        m = self.m
        top = torch.cat([torch.eye(m, dtype=self.D.dtype, device=self.D.device) + self.rate * self.D, self.rate * self.E], dim=1)
        low = torch.cat([torch.zeros(self.K - m, m, dtype=self.D.dtype, device=self.D.device), self.features.matrix().to(self.D.dtype)], dim=1)
        return torch.cat([top, low], dim=0)

    def eigenvalues(self) -> torch.Tensor:
        return torch.linalg.eigvals(self.matrix().detach().double())

    def rollout(self, z0: torch.Tensor, v: torch.Tensor, chunk: int = CHUNK) -> torch.Tensor:
        return rollout_stepwise(self.matrix(), z0, v)

    def rollout_stepwise(self, z0: torch.Tensor, v: torch.Tensor) -> torch.Tensor:
        return rollout_stepwise(self.matrix(), z0, v)

    def rollout_strided(self, z0: torch.Tensor, controls: torch.Tensor, Bmat: torch.Tensor, stride: int) -> torch.Tensor:
        return rollout_strided_dense(self.matrix(), z0, controls, Bmat, stride)


def rollout_stepwise(A: torch.Tensor, z0: torch.Tensor, v: torch.Tensor) -> torch.Tensor:
    """z_{k+1} = A z_k + v_k for k = 0..H-1; z0 (B, K), v (B, H, K) -> (B, H + 1, K)."""
    zs = [z0]
    z = z0
    At = A.T.to(z0.dtype)
    for k in range(v.shape[1]):
        z = z @ At + v[:, k]
        zs.append(z)
    return torch.stack(zs, dim=1)
