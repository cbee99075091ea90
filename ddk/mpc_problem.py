"""The MPC's problem: the latent model, the configuration and the condensed QP (paper Sec. IV, eqs. (17)-(20)).

    LatentModel + MpcConfig -> MpcProblem -> QP   (ddk.mpc_solver solves it; ddk.mpc tracks with it)

The model is LTI, so the condensed QP's Hessian and constraint matrix never
change: they are built once, and each step only the linear term q and the
bounds l, u are updated (`QP.vectors`).

Incremental form (eq. (17)): the augmented state is Phi = [z; u_prev] and the
decision vector is x = [dU; eps] with dU = (du_0 .. du_{Nc-1}) and one slack
eps. Beyond N_c the control is held (du = 0). Outputs y = C Phi are the first
m latent entries, which for DDK are the (normalised) physical state itself.

Condensing: Y = Sx Phi + Su dU, cost (eq. (18)-(20))

    J = sum_i |y_i - r_i|_Q^2 + sum_j |du_j|_R^2 + rho eps^2
      = 1/2 x' P x + q' x + const,  P = 2 blkdiag(Su' Q Su + R, rho),
      q = [2 Su' Q (Sx Phi - Y_ref); 0].

Constraints (rows of one constant matrix):
    u_min - u_prev <= T dU <= u_max - u_prev      (T: block lower-triangular ones; U = u_prev + cumsum dU)
    dU - eps 1 <= du_max,   dU + eps 1 >= du_min
    0 <= eps <= eps_max
Only the first block's bounds depend on the step (through u_prev).
"""

from __future__ import annotations

import dataclasses
import functools
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Literal, get_args

import numpy as np
import scipy.sparse as sp

from ddk.config import Bool, FiniteFloat, NonNegativeFloat, PositiveFloat, PositiveInt, config
from ddk.errors import ConfigError


class MpcConfigError(ConfigError):
    """A model, weight, bound or horizon given to the MPC is inconsistent (checked once, at construction)."""


# ----------------------------------------------------------------------------- model


@dataclass(frozen=True)
class LatentModel:
    """z' = A z + B u, y = C z + d; `encode` maps a normalised state (m,) to z (K,).

    C defaults to the paper's output matrix [I_m 0] (y = z[:m]) and d to 0. A
    constant read-out (C, d) fitted by `fit_readout` keeps the QP LTI and
    constant: y then combines every latent mode, not only the first m entries.

    `powers`, when given, is A^0 .. A^N (at least N_p + 1 of them) computed by
    the caller, e.g. in closed form from the eigenvalues (`block_diagonal_powers`).
    """

    A: np.ndarray  # (K, K)
    B: np.ndarray  # (K, n)
    m: int
    encode: Callable[[np.ndarray], np.ndarray] | None = None
    powers: Sequence[np.ndarray] | None = None
    C: np.ndarray | None = None  # (m, K) output matrix; None = [I_m 0]
    d: np.ndarray | None = None  # (m,) output offset; None = 0
    # The model's own (nonlinear) read-out and its Jacobian: latents (N, K) and the state rows to read
    # (a slice of the m) -> states (N, r) and d state / d z (N, r, K), normalised; what
    # ddk.mpc_linearised's trackers linearise along their predicted latent trajectory each step.
    linearise: Callable[[np.ndarray, slice], tuple[np.ndarray, np.ndarray]] | None = None

    def __post_init__(self) -> None:
        A = np.asarray(self.A, dtype=np.float64)
        B = np.asarray(self.B, dtype=np.float64)
        if A.ndim != 2 or A.shape[0] != A.shape[1]:
            raise MpcConfigError(f"A must be square (K, K), got shape {A.shape}")
        if B.ndim != 2 or B.shape[0] != A.shape[0]:
            raise MpcConfigError(f"B must be (K, n) with K = {A.shape[0]}, got shape {B.shape}")
        if not (np.all(np.isfinite(A)) and np.all(np.isfinite(B))):
            raise MpcConfigError("A and B must be finite")
        if not 1 <= int(self.m) <= A.shape[0]:
            raise MpcConfigError(f"m = {self.m} outputs must lie in 1..K = {A.shape[0]}")
        m = int(self.m)
        C = np.eye(m, A.shape[0]) if self.C is None else np.asarray(self.C, dtype=np.float64)
        d = np.zeros(m) if self.d is None else np.asarray(self.d, dtype=np.float64).ravel()
        if C.shape != (m, A.shape[0]) or d.shape != (m,):
            raise MpcConfigError(f"C must be ({m}, {A.shape[0]}) and d ({m},); got {C.shape}, {d.shape}")
        if not (np.all(np.isfinite(C)) and np.all(np.isfinite(d))):
            raise MpcConfigError("C and d must be finite")
        object.__setattr__(self, "A", A)
        object.__setattr__(self, "B", B)
        object.__setattr__(self, "m", m)
        object.__setattr__(self, "C", C)
        object.__setattr__(self, "d", d)

    @property
    def K(self) -> int:
        return self.A.shape[0]

    @property
    def output(self) -> tuple[np.ndarray, np.ndarray]:
        """(C, d) of y = C z + d as built: __post_init__ fills in [I_m 0] and 0, so neither is None here."""
        assert self.C is not None and self.d is not None
        return self.C, self.d

    @property
    def n(self) -> int:
        return self.B.shape[1]


def fit_readout(Z: np.ndarray, Y: np.ndarray, ridge: float = 1e-8) -> tuple[np.ndarray, np.ndarray]:
    """Least-squares linear read-out Y ~= Z C' + d (Koopman modes, as EDMD fits them).

    Z: (N, K) latents, Y: (N, m) targets. A small ridge (relative to the mean
    diagonal of the centred Gram matrix) keeps it defined when some latent
    directions are never excited. Returns C (m, K), d (m,).
    """
    Z = np.asarray(Z, dtype=np.float64)
    Y = np.asarray(Y, dtype=np.float64)
    if Z.ndim != 2 or Y.ndim != 2 or len(Z) != len(Y) or len(Z) <= Z.shape[1]:
        raise MpcConfigError(f"fit_readout needs (N, K) latents and (N, m) targets with N > K; got {Z.shape}, {Y.shape}")
    if not (np.all(np.isfinite(Z)) and np.all(np.isfinite(Y))):
        raise MpcConfigError("fit_readout: latents and targets must be finite")
    zm, ym = Z.mean(0), Y.mean(0)
    Zc, Yc = Z - zm, Y - ym
    G = Zc.T @ Zc
    G += ridge * max(np.trace(G) / len(G), 1e-12) * np.eye(len(G))
    # lstsq: the minimum-norm answer when a latent never varies (ridge 0, e.g. a constant mode)
    C = np.linalg.lstsq(G, Zc.T @ Yc, rcond=None)[0].T
    return C, ym - C @ zm


def matrix_powers(A: np.ndarray, count: int) -> list[np.ndarray]:
    """A^0 .. A^(count-1) by repeated multiplication in float64 (well conditioned for |mu| <= 1)."""
    A = np.asarray(A, dtype=np.float64)
    out = [np.eye(A.shape[0])]
    for _ in range(count - 1):
        out.append(out[-1] @ A)
    return out


def block_diagonal_powers(conj_real: np.ndarray, conj_imag: np.ndarray, real: np.ndarray, count: int) -> list[np.ndarray]:
    """Closed-form powers of the paper's eq. (A): diag(B_1 .. B_j, R_1 .. R_k).

    Each 2x2 block [[C, P], [-P, C]] = r [[cos t, sin t], [-sin t, cos t]] has
    k-th power r^k [[cos kt, sin kt], [-sin kt, cos kt]]; no error accumulates
    with k, unlike repeated multiplication.
    """
    C = np.asarray(conj_real, dtype=np.float64).ravel()
    P = np.asarray(conj_imag, dtype=np.float64).ravel()
    R = np.asarray(real, dtype=np.float64).ravel()
    if C.shape != P.shape:
        raise MpcConfigError(f"conj_real {C.shape} and conj_imag {P.shape} differ in length")
    j = C.size
    K = 2 * j + R.size
    r = np.hypot(C, P)
    t = np.arctan2(P, C)
    out = []
    idx = np.arange(j)
    for k in range(count):
        M = np.zeros((K, K))
        rk = r**k
        c, s = rk * np.cos(k * t), rk * np.sin(k * t)
        M[2 * idx, 2 * idx] = c
        M[2 * idx, 2 * idx + 1] = s
        M[2 * idx + 1, 2 * idx] = -s
        M[2 * idx + 1, 2 * idx + 1] = c
        M[2 * j + np.arange(R.size), 2 * j + np.arange(R.size)] = R**k
        out.append(M)
    return out


# ----------------------------------------------------------------------------- config / problem


def vector(value: float | Sequence[float], size: int, name: str) -> np.ndarray:
    """`value` (a scalar or `size` entries) as a finite float vector of `size` entries; MpcConfigError naming `name` otherwise."""
    v = np.asarray(value, dtype=np.float64).ravel()
    if v.size == 1:
        v = np.full(size, float(v[0]))
    if v.size != size:
        raise MpcConfigError(f"{name} needs {size} entries, got {v.size}")
    if not np.all(np.isfinite(v)):
        raise MpcConfigError(f"{name} must be finite")
    return v


QpSolver = Literal["osqp", "daqp"]
SOLVERS: tuple[str, ...] = get_args(QpSolver)


@config(section="mpc", error=MpcConfigError)
class MpcSettings:
    """Weights, bounds and QP solver: an MPC's configuration but its horizons (defaults: paper Table III, in normalised units).

    What params.yaml's `track.mpc` holds (the track stage's own defaults); the horizons are the
    run's (`track.horizons`), added by `with_horizon`. The vectors' lengths (q: m, the rest: n)
    depend on the model: `MpcProblem` checks them.
    eps_abs/eps_rel: OSQP tolerances. The default 1e-3 can move the first
    control by nearly the whole du bound on a QP of this size; benchmarks/mpc.py
    measures the first-move error against a tight solve for the chosen value.
    """

    q: tuple[NonNegativeFloat, ...] = (10.0, 10.0, 10.0, 1.0, 1.0, 1.0)
    r: tuple[PositiveFloat, ...] = (1.0, 1.0)
    rho: PositiveFloat = 10.0
    u_min: tuple[FiniteFloat, ...] = (-1.0, -1.0)
    u_max: tuple[FiniteFloat, ...] = (1.0, 1.0)
    du_min: tuple[FiniteFloat, ...] = (-0.5, -0.5)
    du_max: tuple[FiniteFloat, ...] = (0.5, 0.5)
    eps_max: NonNegativeFloat = 100.0
    eps_abs: PositiveFloat = 1e-5
    eps_rel: PositiveFloat = 1e-5
    max_iter: PositiveInt = 4000
    polish: Bool = False
    # daqp: exact and, warm, within ~2x the unconstrained floor (benchmarks/mpc.py); osqp: eps_* apply
    solver: QpSolver = "daqp"

    def with_horizon(self, n_p: int, n_c: int | None = None) -> MpcConfig:
        """These settings over a prediction horizon of n_p steps and a control horizon of n_c (default: n_p)."""
        own = {f.name: getattr(self, f.name) for f in dataclasses.fields(MpcSettings)}
        return MpcConfig(**own, n_p=n_p, n_c=n_p if n_c is None else n_c)


@config(section="mpc", error=MpcConfigError)
class MpcConfig(MpcSettings):
    """An MPC's settings with its horizons: N_p prediction steps, the control free for the first N_c (paper Table III: 30, 30)."""

    n_p: PositiveInt = 30
    n_c: PositiveInt = 30

    def __post_init__(self) -> None:
        if self.n_c > self.n_p:
            raise MpcConfigError(f"mpc.n_c: horizons need N_c <= N_p, got N_p = {self.n_p}, N_c = {self.n_c}")


class MpcProblem:
    """The condensed prediction of one LTI model over N_p, controls over N_c (checked here, once)."""

    def __init__(self, model: LatentModel, config: MpcConfig) -> None:
        K, n, m = model.K, model.n, model.m
        n_p, n_c = int(config.n_p), int(config.n_c)
        if n_p < 1 or not 1 <= n_c <= n_p:
            raise MpcConfigError(f"horizons need 1 <= N_c <= N_p, got N_p = {n_p}, N_c = {n_c}")
        self.model, self.config = model, config
        self.n_p, self.n_c, self.K, self.n, self.m = n_p, n_c, K, n, m
        self.q = vector(config.q, m, "q")
        self.r = vector(config.r, n, "r")
        if np.any(self.q < 0) or np.any(self.r <= 0):
            raise MpcConfigError("q must be >= 0 and r > 0 (R positive definite)")
        if not (np.isfinite(config.rho) and config.rho > 0):
            raise MpcConfigError(f"rho must be positive, got {config.rho}")
        self.u_min = vector(config.u_min, n, "u_min")
        self.u_max = vector(config.u_max, n, "u_max")
        self.du_min = vector(config.du_min, n, "du_min")
        self.du_max = vector(config.du_max, n, "du_max")
        if np.any(self.u_min > self.u_max) or np.any(self.du_min > self.du_max):
            raise MpcConfigError("each lower bound must not exceed its upper bound")
        if not (config.eps_max >= 0):
            raise MpcConfigError(f"eps_max must be >= 0, got {config.eps_max}")

        powers = model.powers
        if powers is None:
            powers = matrix_powers(model.A, n_p + 1)
        elif len(powers) < n_p + 1 or any(np.shape(P) != (K, K) for P in powers[: n_p + 1]):
            raise MpcConfigError(f"powers must hold A^0 .. A^{n_p}, each ({K}, {K})")
        self.powers = np.array([np.asarray(P, dtype=np.float64) for P in powers[: n_p + 1]])  # (N_p + 1, K, K)
        self.G = np.cumsum(self.powers[:n_p] @ model.B, axis=0)  # (N_p, K, n): G_k = sum_{l<=k} A^l B
        self._impulse: np.ndarray | None = None  # `rollout`'s map, built on first use
        self._condenser = _condenser(self.powers, self.G, n_p, n_c)
        self.set_readout(*model.output)

    def set_readout(self, C: np.ndarray, d: np.ndarray) -> None:
        """The outputs y_i = C_i z_i + d_i: C (m, K) and d (m,) for every step (LTI), or one per
        prediction step, C (N_p, m, K) and d (N_p, m) (a read-out linearised along a trajectory).
        The dynamics (A, B, their powers) stay; only the condensed output maps are rebuilt."""
        n_p, m, K = self.n_p, self.m, self.K
        C = np.asarray(C, dtype=np.float64)
        d = np.asarray(d, dtype=np.float64)
        if C.shape == (m, K) and d.shape == (m,):
            C, d = np.broadcast_to(C, (n_p, m, K)), np.broadcast_to(d, (n_p, m))
        if C.shape != (n_p, m, K) or d.shape != (n_p, m):
            raise MpcConfigError(f"read-out needs C ({m}, {K}) and d ({m},), or C ({n_p}, {m}, {K}) and d ({n_p}, {m}); got {C.shape}, {d.shape}")
        if not (np.all(np.isfinite(C)) and np.all(np.isfinite(d))):
            raise MpcConfigError("read-out C and d must be finite")
        self.C, self.offset = C, d
        self.Sx, self.Su = self.condense(C)

    def rollout(self, z0: np.ndarray, controls: np.ndarray) -> np.ndarray:
        """z_0 .. z_Np (N_p + 1, K) of z' = A z + B u from z0 (K,) under controls (N_p, n), from the
        powers the condensing uses: z_i = A^i z0 + sum_j A^(i-1-j) B u_j as one product (the trackers
        linearised along a nominal plan roll it out every control step; a step-by-step loop cost 10x)."""
        if self._impulse is None:  # (N_p K, N_p n): block (i-1, j) = A^(i-1-j) B for j < i, else 0
            n_p, K, n = self.n_p, self.K, self.n
            AB = self.powers[:n_p] @ self.model.B  # (N_p, K, n)
            lag = np.arange(n_p)[:, None] - np.arange(n_p)[None, :]
            blocks = AB[lag.clip(min=0)] * (lag >= 0)[..., None, None]  # (N_p, N_p, K, n)
            self._impulse = blocks.transpose(0, 2, 1, 3).reshape(n_p * K, n_p * n)
        z0 = np.asarray(z0, dtype=np.float64)
        Z = self.powers[1:] @ z0 + (self._impulse @ np.asarray(controls, dtype=np.float64).ravel()).reshape(self.n_p, self.K)
        return np.vstack([z0, Z])

    def condense(self, C: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Sx (N_p r, K + n), Su (N_p r, N_c n) of outputs y_i = C_i z_i for C (N_p, r, K), any r rows
        (eq. (19) without the offsets), set nowhere: what `set_readout` stores, or a tracker's own rows."""
        return _condense(self._condenser, np.asarray(C, dtype=np.float64), self.n)

    def set_condensed(self, Sx: np.ndarray, Su: np.ndarray, offset: np.ndarray) -> None:
        """The condensed outputs themselves, Y = Sx phi + Su dU + offset: Sx (N_p m, K + n), Su (N_p m,
        N_c n), offset (N_p, m). For outputs that are no function of one step's latent alone (a pose
        integrated from the predicted velocities, linearised: ddk.mpc_linearised.KinematicTracker)."""
        n_p, m, K, n = self.n_p, self.m, self.K, self.n
        Sx, Su, offset = (np.asarray(a, dtype=np.float64) for a in (Sx, Su, offset))
        if Sx.shape != (n_p * m, K + n) or Su.shape != (n_p * m, self.n_c * n) or offset.shape != (n_p, m):
            raise MpcConfigError(
                f"condensed outputs need Sx ({n_p * m}, {K + n}), Su ({n_p * m}, {self.n_c * n}), offset ({n_p}, {m}); got {Sx.shape}, {Su.shape}, {offset.shape}"
            )
        if not (np.all(np.isfinite(Sx)) and np.all(np.isfinite(Su)) and np.all(np.isfinite(offset))):
            raise MpcConfigError("condensed outputs must be finite")
        self.Sx, self.Su, self.offset = Sx, Su, offset

    def predict(self, phi: np.ndarray, du: np.ndarray) -> np.ndarray:
        """Outputs y_1 .. y_Np (N_p, m) for augmented state phi = [z; u_prev] and increments du (N_c, n)."""
        return (self.Sx @ phi + self.Su @ np.asarray(du).ravel()).reshape(self.n_p, self.m) + self.offset


def _condenser(powers: np.ndarray, G: np.ndarray, n_p: int, n_c: int) -> np.ndarray:
    """M (N_p, K, K + N_c n) with C_i M_i = [C_i A^i, Su's row block i]: eq. (19) as one product.

    With G_k = sum_{l<=k} A^l B (the step response), A_aug^i = [[A^i, G_{i-1}], [0, I]] and
    C_i the output matrix of step i:
    y_i = C_i A^i z + C_i G_{i-1} u_prev + sum_{j<i, j<N_c} C_i G_{i-1-j} du_j,
    so M_i = [A^i, G_{i-1}, G_{i-2}, .., G_0, 0 ..] (the G blocks those of du_0 .. du_{N_c-1}), and
    Sx's u_prev block C_i G_{i-1} is Su's first.
    """
    K, n = G.shape[1:]
    lag = np.arange(n_p)[:, None] - np.arange(n_c)[None, :]  # (i-1) - j
    Gs = G[lag.clip(min=0)] * (lag >= 0)[..., None, None]  # (N_p, N_c, K, n)
    return np.concatenate([powers[1 : n_p + 1], Gs.transpose(0, 2, 1, 3).reshape(n_p, K, n_c * n)], axis=2)


def _condense(M: np.ndarray, C: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray]:
    """Sx (N_p m, K+n), Su (N_p m, N_c n) of eq. (19) (without the offsets d_i), for outputs C (N_p, m, K)
    (constant for an LTI read-out), from `_condenser`'s M: one batched product, as the read-outs
    linearised each step (ddk.mpc_linearised) condense every control step."""
    n_p, m, K = C.shape
    CM = C @ M  # (N_p, m, K + N_c n)
    Sx = CM[:, :, : K + n].reshape(n_p * m, K + n)
    return Sx, CM[:, :, K:].reshape(n_p * m, -1)


# ----------------------------------------------------------------------------- QP


@dataclass(frozen=True)
class QP:
    """min 1/2 x'Px + q'x  s.t.  l <= A x <= u, x = [dU; eps]; P and A constant.

    P is held dense and whole (`H`): DAQP takes it so, and a tracker whose Hessian changes every
    step (ddk.mpc_linearised) then skips a round trip through the sparse upper triangle OSQP takes
    (`P`, built on first use; `upper_data` its entries alone)."""

    H: np.ndarray  # P whole, dense, symmetric, (N_c n + 1)^2
    A: sp.csc_matrix  # (3 N_c n + 1, N_c n + 1)
    q_phi: np.ndarray  # (N_c n, K+n): q[:N_c n] = q_phi phi - q_ref Y_ref
    q_ref: np.ndarray  # (N_c n, N_p m)
    l0: np.ndarray
    u0: np.ndarray
    n_c: int
    n: int

    @property
    def n_var(self) -> int:
        return self.n_c * self.n + 1

    def vectors(self, phi: np.ndarray, u_prev: np.ndarray, y_ref: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The step's q, l, u for augmented state phi, previous control u_prev, reference (N_p, m)."""
        q = np.zeros(self.n_var)
        q[:-1] = self.q_phi @ phi - self.q_ref @ np.asarray(y_ref).ravel()
        l, u = self.l0.copy(), self.u0.copy()
        k = self.n_c * self.n
        tiled = np.tile(u_prev, self.n_c)
        l[:k] -= tiled
        u[:k] -= tiled
        return q, l, u

    @functools.cached_property
    def P(self) -> sp.csc_matrix:
        """P's upper triangle, (N_c n + 1)^2 CSC, every entry structural (what OSQP takes)."""
        return _upper_csc(self.H)

    def upper_data(self) -> np.ndarray:
        """The entries of `P` (its `.data`) without building it: OSQP's `update(Px=...)`."""
        r, c, _ = _upper_pattern(len(self.H))
        return self.H[r, c]

    def dense(self) -> tuple[np.ndarray, np.ndarray]:
        """Full symmetric P and dense A (for reference solvers): P a copy, so that a caller changing it cannot change
        the QP's own H (which `P` and DAQP's update read)."""
        return self.H.copy(), self.A.toarray()


@functools.lru_cache(maxsize=16)
def _upper_pattern(size: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Rows, columns (column-major, as CSC stores them) and indptr of a size x size upper triangle."""
    r, c = np.triu_indices(size)
    order = np.lexsort((r, c))
    r, c = r[order], c[order]
    return r, c, np.concatenate([[0], np.cumsum(np.bincount(c, minlength=size))])


def _upper_csc(P: np.ndarray) -> sp.csc_matrix:
    """Upper triangle as CSC with every entry structural (zeros kept), so that a new model with
    the same shapes has the same sparsity pattern and OSQP can take it by `update(Px=...)`."""
    r, c, indptr = _upper_pattern(P.shape[0])
    return sp.csc_matrix((P[r, c], r, indptr), shape=P.shape)


def qp_cost(problem: MpcProblem) -> tuple[sp.csc_matrix, np.ndarray, np.ndarray]:
    """The model-dependent part of the QP: P (upper CSC), q_phi, q_ref."""
    H, q_phi, q_ref = qp_cost_dense(problem)
    return _upper_csc(H), q_phi, q_ref


def qp_cost_dense(problem: MpcProblem) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """`qp_cost` with P dense and whole."""
    n_c, n, n_p = problem.n_c, problem.n, problem.n_p
    nu = n_c * n
    Qd = np.tile(problem.q, n_p)  # diag of the stacked Q
    Rd = np.tile(problem.r, n_c)
    SuQ = problem.Su.T * Qd  # Su' Q
    H = 2.0 * (SuQ @ problem.Su) + 2.0 * np.diag(Rd)
    H = 0.5 * (H + H.T)
    P = np.zeros((nu + 1, nu + 1))
    P[:nu, :nu] = H
    P[nu, nu] = 2.0 * problem.config.rho
    return P, 2.0 * SuQ @ problem.Sx, 2.0 * SuQ


def build_qp(problem: MpcProblem) -> QP:
    n_c, n = problem.n_c, problem.n
    nu = n_c * n
    H, q_phi, q_ref = qp_cost_dense(problem)

    T = np.kron(np.tril(np.ones((n_c, n_c))), np.eye(n))
    I = np.eye(nu)
    ones = np.ones((nu, 1))
    A = np.block(
        [
            [T, np.zeros((nu, 1))],
            [I, -ones],
            [I, ones],
            [np.zeros((1, nu)), np.ones((1, 1))],
        ]
    )
    inf = np.full(nu, np.inf)
    l0 = np.concatenate([np.tile(problem.u_min, n_c), -inf, np.tile(problem.du_min, n_c), [0.0]])
    u0 = np.concatenate([np.tile(problem.u_max, n_c), np.tile(problem.du_max, n_c), inf, [problem.config.eps_max]])
    return QP(
        H=H,
        A=sp.csc_matrix(A),
        q_phi=q_phi,
        q_ref=q_ref,
        l0=l0,
        u0=u0,
        n_c=n_c,
        n=n,
    )


# ----------------------------------------------------------------------------- plan / solver
