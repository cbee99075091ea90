"""DDK-MPC: a linear MPC on an LTI latent model (paper Sec. IV, eqs. (17)-(20), Alg. 2).

Nouns and one verb, as in qpmpc:

    LatentModel + MpcConfig -> MpcProblem -> QP -> MpcSolver.solve(...) -> Plan

The model is LTI, so the condensed QP's Hessian and constraint matrix never
change: they are built and factored once (OSQP), and each step only the linear
term q and the bounds l, u are updated, warm-started from the shifted previous
solution.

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

Solvers (MpcConfig.solver), both set up once on the constant P and A:
    osqp   operator splitting (sparse, factored once, warm-started from the shifted plan);
    daqp   a dual active-set method for small dense QPs (DAQP): exact at termination, and
           warm-started from the previous step's active set, which in closed loop changes by a
           few constraints per step. benchmarks/mpc.py times both against the floor, the
           unconstrained solve of the same QP with a cached Cholesky factor.

Fallback: every solve's status is checked. On anything but "solved" the plan is
the previous plan shifted by one step (its increments moved forward, the last
held at zero), re-based on the actual u_prev and clipped to the control
bounds; with no previous plan, u_prev is held (clipped to the
bounds). Each fallback is counted by status in `MpcSolver.fallbacks`.
"""

from __future__ import annotations

import dataclasses
import time
from collections import Counter
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Literal, get_args

import numpy as np
import osqp
import scipy.sparse as sp

from ddk.config import Bool, FiniteFloat, NonNegativeFloat, PositiveFloat, PositiveInt, config
from ddk.errors import ConfigError
from ddk.frames import to_vehicle_frame
from ddk.normalise import Normalisation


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
    # The model's own (nonlinear) read-out and its Jacobian: latents (N, K) -> states (N, m) and
    # d state / d z (N, m, K), normalised; what DdkTracker(linearised=True) linearises along its
    # predicted latent trajectory each step.
    linearise: Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]] | None = None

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


def _vec(value: float | Sequence[float], size: int, name: str) -> np.ndarray:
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
class MpcConfig:
    """Horizons, weights and bounds (defaults: paper Table III, in normalised units; the track stage's are params.yaml's).

    The vectors' lengths (q: m, the rest: n) depend on the model: `MpcProblem` checks them.
    eps_abs/eps_rel: OSQP tolerances. The default 1e-3 can move the first
    control by nearly the whole du bound on a QP of this size; benchmarks/mpc.py
    measures the first-move error against a tight solve for the chosen value.
    """

    n_p: PositiveInt = 30
    n_c: PositiveInt = 30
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
        self.q = _vec(config.q, m, "q")
        self.r = _vec(config.r, n, "r")
        if np.any(self.q < 0) or np.any(self.r <= 0):
            raise MpcConfigError("q must be >= 0 and r > 0 (R positive definite)")
        if not (np.isfinite(config.rho) and config.rho > 0):
            raise MpcConfigError(f"rho must be positive, got {config.rho}")
        self.u_min = _vec(config.u_min, n, "u_min")
        self.u_max = _vec(config.u_max, n, "u_max")
        self.du_min = _vec(config.du_min, n, "du_min")
        self.du_max = _vec(config.du_max, n, "du_max")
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
        self.set_readout(model.C, model.d)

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
        self.Sx, self.Su = _condense(self.powers, self.G, C, n_p, self.n_c)

    def predict(self, phi: np.ndarray, du: np.ndarray) -> np.ndarray:
        """Outputs y_1 .. y_Np (N_p, m) for augmented state phi = [z; u_prev] and increments du (N_c, n)."""
        return (self.Sx @ phi + self.Su @ np.asarray(du).ravel()).reshape(self.n_p, self.m) + self.offset


def _condense(powers: np.ndarray, G: np.ndarray, C: np.ndarray, n_p: int, n_c: int) -> tuple[np.ndarray, np.ndarray]:
    """Sx (N_p m, K+n), Su (N_p m, N_c n) of eq. (19) (without the offsets d_i).

    With G_k = sum_{l<=k} A^l B (the step response), A_aug^i = [[A^i, G_{i-1}], [0, I]] and
    C_i the output matrix of step i (C (N_p, m, K); constant for an LTI read-out):
    y_i = C_i A^i z + C_i G_{i-1} u_prev + sum_{j<i, j<N_c} C_i G_{i-1-j} du_j.
    """
    K, n = G.shape[1:]
    m = C.shape[1]
    CA = np.einsum("imk,ikl->iml", C, powers[1 : n_p + 1])  # C_i A^i
    CG = np.einsum("imk,lkn->ilmn", C, G)  # CG[i-1, l] = C_i G_l
    steps = np.arange(n_p)
    Sx = np.concatenate([CA, CG[steps, steps]], axis=2).reshape(n_p * m, K + n)
    lag = steps[:, None] - np.arange(n_c)[None, :]  # (i-1) - j
    Su = CG[steps[:, None], lag.clip(min=0)] * (lag >= 0)[..., None, None]  # (N_p, N_c, m, n)
    return Sx, Su.transpose(0, 2, 1, 3).reshape(n_p * m, n_c * n)


# ----------------------------------------------------------------------------- QP


@dataclass(frozen=True)
class QP:
    """min 1/2 x'Px + q'x  s.t.  l <= A x <= u, x = [dU; eps]; P and A constant."""

    P: sp.csc_matrix  # upper triangle, (N_c n + 1)^2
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

    def dense(self) -> tuple[np.ndarray, np.ndarray]:
        """Full symmetric P and dense A (for reference solvers)."""
        P = self.P.toarray()
        return P + np.triu(P, 1).T, self.A.toarray()


def _upper_csc(P: np.ndarray) -> sp.csc_matrix:
    """Upper triangle as CSC with every entry structural (zeros kept), so that a new model with
    the same shapes has the same sparsity pattern and OSQP can take it by `update(Px=...)`."""
    r, c = np.triu_indices(P.shape[0])
    order = np.lexsort((r, c))  # column-major, as CSC stores it
    r, c = r[order], c[order]
    indptr = np.concatenate([[0], np.cumsum(np.bincount(c, minlength=P.shape[1]))])
    return sp.csc_matrix((P[r, c], r, indptr), shape=P.shape)


def _cost(problem: MpcProblem) -> tuple[sp.csc_matrix, np.ndarray, np.ndarray]:
    """The model-dependent part of the QP: P (upper CSC), q_phi, q_ref."""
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
    return _upper_csc(P), 2.0 * SuQ @ problem.Sx, 2.0 * SuQ


def build_qp(problem: MpcProblem) -> QP:
    n_c, n = problem.n_c, problem.n
    nu = n_c * n
    P_csc, q_phi, q_ref = _cost(problem)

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
        P=P_csc,
        A=sp.csc_matrix(A),
        q_phi=q_phi,
        q_ref=q_ref,
        l0=l0,
        u0=u0,
        n_c=n_c,
        n=n,
    )


# ----------------------------------------------------------------------------- plan / solver


@dataclass(frozen=True)
class Plan:
    du: np.ndarray  # (N_c, n) increments
    u: np.ndarray  # (N_c, n) controls u_prev + cumsum(du); u[0] is applied
    eps: float  # slack on the increment bounds
    y: np.ndarray  # (N_p, m) predicted outputs
    status: str  # solver status ("solved", "primal infeasible", ...)
    fallback: bool  # True when the plan is the fallback, not the solver's answer
    iterations: int
    solve_time_s: float  # wall time of update + solve

    @property
    def first(self) -> np.ndarray:
        return self.u[0]


class _Osqp:
    """OSQP on the sparse upper-triangular P and the constraint matrix; vectors updated each step."""

    def __init__(self, qp: QP, cfg: MpcConfig, warm_start: bool) -> None:
        self.warm = warm_start
        self.w = osqp.OSQP()
        self.w.setup(
            qp.P,
            np.zeros(qp.n_var),
            qp.A,
            qp.l0,
            qp.u0,
            eps_abs=cfg.eps_abs,
            eps_rel=cfg.eps_rel,
            max_iter=cfg.max_iter,
            polishing=cfg.polish,
            warm_starting=warm_start,
            verbose=False,
        )

    def update_P(self, qp: QP) -> None:
        self.w.update(Px=qp.P.data)

    def solve(self, q: np.ndarray, l: np.ndarray, u: np.ndarray, x0: np.ndarray | None) -> tuple[np.ndarray | None, str, int]:
        self.w.update(q=q, l=l, u=u)
        if self.warm and x0 is not None:
            self.w.warm_start(x=x0)
        res = self.w.solve(raise_error=False)
        ok = res.info.status_val == osqp.SolverStatus.OSQP_SOLVED and np.all(np.isfinite(res.x))
        return (res.x if ok else None), res.info.status, int(res.info.iter)


# DAQP exit flags (daqp.h): 1 optimal, 2 soft optimal, -1 infeasible, -2 cycling, -3 unbounded,
# -4 iteration limit, -5 non-convex, -6 initial working set overdetermined, -7 time limit
_DAQP_STATUS = {1: "solved", 2: "solved", -1: "primal infeasible", -2: "cycling", -3: "unbounded", -4: "maximum iterations reached"}


class _Daqp:
    """DAQP (dual active set) on the dense P and A. The last variable (the slack) has simple bounds
    [0, eps_max]; the rows with a finite bound are the general constraints. DAQP's workspace keeps
    the last active set, so each step starts from the previous step's."""

    def __init__(self, qp: QP, cfg: MpcConfig, warm_start: bool) -> None:
        import daqp

        self.warm = warm_start
        P, A = qp.dense()
        self.nv = qp.n_var
        # simple bounds on every variable (DAQP's first entries), then the general rows; the
        # eps row of A is a simple bound
        self.rows = np.arange(A.shape[0] - 1)
        self.A = np.ascontiguousarray(A[self.rows])
        lo, hi = self._bounds(qp.l0, qp.u0)
        self.H = np.ascontiguousarray(P)
        self.m = daqp.Model()
        self.m.setup(self.H, np.zeros(self.nv), self.A, hi, lo)
        self.m.settings = {"iter_limit": cfg.max_iter}
        self._daqp = daqp

    def _bounds(self, l: np.ndarray, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        lo = np.concatenate([np.full(self.nv - 1, -np.inf), [l[-1]], l[self.rows]])
        hi = np.concatenate([np.full(self.nv - 1, np.inf), [u[-1]], u[self.rows]])
        return lo, hi

    def update_P(self, qp: QP) -> None:
        P, _ = qp.dense()
        self.H = np.ascontiguousarray(P)
        self.m.update(H=self.H)

    def solve(self, q: np.ndarray, l: np.ndarray, u: np.ndarray, x0: np.ndarray | None) -> tuple[np.ndarray | None, str, int]:
        lo, hi = self._bounds(l, u)
        if not self.warm:  # a fresh workspace each solve: no active set carried over
            self.m = self._daqp.Model()
            self.m.setup(self.H, q, self.A, hi, lo)
        else:
            self.m.update(f=q, bupper=hi, blower=lo)
        x, _, flag, info = self.m.solve()
        status = _DAQP_STATUS.get(int(flag), f"daqp exit {int(flag)}")
        ok = int(flag) > 0 and x is not None and np.all(np.isfinite(x))
        return (np.asarray(x) if ok else None), status, int(info.get("iterations", 0))


_BACKENDS = {"osqp": _Osqp, "daqp": _Daqp}


@dataclass
class MpcSolver:
    """Holds the set-up solver workspace and the previous plan; `solve` is the one verb."""

    problem: MpcProblem
    warm_start: bool = True
    qp: QP = field(init=False)
    fallbacks: Counter = field(init=False, default_factory=Counter)
    solves: int = field(init=False, default=0)
    _prev: Plan | None = field(init=False, default=None)

    def __post_init__(self) -> None:
        self.qp = build_qp(self.problem)
        self.backend = _BACKENDS[self.problem.config.solver](self.qp, self.problem.config, self.warm_start)

    @property
    def _osqp(self) -> osqp.OSQP:
        """The OSQP workspace (solver osqp), for tests that change its settings."""
        if not isinstance(self.backend, _Osqp):
            raise AttributeError("this MpcSolver does not use OSQP")
        return self.backend.w

    def reset(self) -> None:
        self._prev = None

    def update_model(self, model: LatentModel) -> None:
        """Replace the model (same K, n, m; for LTV-MPC): new P and q maps, same constraint matrix.

        The solver then refactors on the next solve, which is what a time-varying model costs.
        """
        old = self.problem
        if (model.K, model.n, model.m) != (old.K, old.n, old.m):
            raise MpcConfigError(f"update_model needs K, n, m = {old.K}, {old.n}, {old.m}; got {model.K}, {model.n}, {model.m}")
        self.problem = MpcProblem(model, old.config)
        self._recost()

    def set_readout(self, C: np.ndarray, d: np.ndarray) -> None:
        """New outputs y_i = C_i z_i + d_i (`MpcProblem.set_readout`), same dynamics and constraints:
        new Hessian and q maps, which the solver refactors on the next solve (a 61-variable dense
        Cholesky for N_c = 30: microseconds)."""
        self.problem.set_readout(C, d)
        self._recost()

    def _recost(self) -> None:
        P, q_phi, q_ref = _cost(self.problem)  # the constraints do not depend on the model: kept
        self.qp = dataclasses.replace(self.qp, P=P, q_phi=q_phi, q_ref=q_ref)
        self.backend.update_P(self.qp)

    def solve(self, z0: np.ndarray, u_prev: np.ndarray, y_ref: np.ndarray) -> Plan:
        """Plan from latent state z0 (K,), previous control u_prev (n,), reference y_1..y_Np (N_p, m)."""
        pb = self.problem
        z0 = np.asarray(z0, dtype=np.float64).ravel()
        u_prev = np.asarray(u_prev, dtype=np.float64).ravel()
        y_ref = np.asarray(y_ref, dtype=np.float64)
        if z0.shape != (pb.K,) or u_prev.shape != (pb.n,) or y_ref.shape != (pb.n_p, pb.m):
            raise MpcConfigError(
                f"solve needs z0 ({pb.K},), u_prev ({pb.n},), y_ref ({pb.n_p}, {pb.m}); got {z0.shape}, {u_prev.shape}, {y_ref.shape}"
            )
        phi = np.concatenate([z0, u_prev])
        t0 = time.perf_counter()
        q, l, u = self.qp.vectors(phi, u_prev, y_ref - pb.offset)  # y = C z + d: track r - d with C z
        x0 = _shifted(self._prev.du, self._prev.eps) if self._prev is not None else None
        x, status, iters = self.backend.solve(q, l, u, x0)
        elapsed = time.perf_counter() - t0
        self.solves += 1
        if x is not None:
            du = x[:-1].reshape(pb.n_c, pb.n)
            plan = Plan(
                du=du,
                u=u_prev + np.cumsum(du, axis=0),
                eps=float(x[-1]),
                y=pb.predict(phi, du),
                status=status,
                fallback=False,
                iterations=iters,
                solve_time_s=elapsed,
            )
        else:
            self.fallbacks[status] += 1
            plan = self._fallback(phi, u_prev, status, iters, elapsed)
        self._prev = plan
        return plan

    def _fallback(self, phi: np.ndarray, u_prev: np.ndarray, status: str, iters: int, elapsed: float) -> Plan:
        pb = self.problem
        if self._prev is None:
            du = np.zeros((pb.n_c, pb.n))
        else:
            du = np.vstack([self._prev.du[1:], np.zeros((1, pb.n))])
        # Re-base on the actual u_prev and keep the controls inside their bounds (the control
        # bounds win over the increment bounds when u_prev itself lies outside them).
        u = np.clip(u_prev + np.cumsum(du, axis=0), pb.u_min, pb.u_max)
        du = np.diff(np.vstack([u_prev, u]), axis=0)
        return Plan(
            du=du,
            u=u,
            eps=0.0,
            y=pb.predict(phi, du),
            status=status,
            fallback=True,
            iterations=iters,
            solve_time_s=elapsed,
        )


def _shifted(du: np.ndarray, eps: float) -> np.ndarray:
    """The previous solution moved one step forward, last increment zero (warm start)."""
    x = np.zeros(du.size + 1)
    x[: du.size - du.shape[1]] = du[1:].ravel()
    x[-1] = eps
    return x


# ----------------------------------------------------------------------------- physical tracking (Alg. 2)


def relative_yaw(yaw: np.ndarray, origin_yaw: float) -> np.ndarray:
    """yaw - origin_yaw with the first entry wrapped to (-pi, pi] and the rest kept continuous with it."""
    d = np.unwrap(np.asarray(yaw, dtype=np.float64) - origin_yaw)
    return d - 2 * np.pi * np.round(d[0] / (2 * np.pi))


def in_current_frame(state: np.ndarray, reference: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Alg. 2, step 3: the state (6,) and the reference horizon (N_p, 6) in the vehicle frame at the current pose.

    The state's pose becomes (0, 0, 0); the reference yaw is made relative and continuous (relative_yaw).
    """
    state = np.asarray(state, dtype=np.float64)
    reference = np.asarray(reference, dtype=np.float64)
    origin = state[:3]
    s_v = to_vehicle_frame(state[None], origin)[0]
    s_v[2] = 0.0
    r_v = to_vehicle_frame(reference, origin)
    r_v[:, 2] = relative_yaw(reference[:, 2], state[2])
    return s_v, r_v


def pedal_to_throttle_brake(pedal: np.ndarray, throttle_full: float = 100.0, brake_full: float = 100.0) -> tuple[np.ndarray, np.ndarray]:
    """Inverse of the ingest transform pedal = throttle/throttle_full - brake/brake_full (signed, [-1, 1])."""
    p = np.clip(np.asarray(pedal, dtype=np.float64), -1.0, 1.0)
    return np.maximum(p, 0.0) * throttle_full, np.maximum(-p, 0.0) * brake_full


class DdkTracker:
    """DDK-MPC in physical units: one call per 20 ms control step (Alg. 2).

    Current state and the reference horizon are moved into the vehicle frame at
    the current pose (so the current x = y = yaw = 0), normalised, the state is
    encoded; the QP runs in normalised units; the first control is denormalised
    back to actuator units (steering wheel [rad], signed pedal) and clipped to
    the physical actuator range `u_phys_min .. u_phys_max`.

    linearised: the outputs are the model's own read-out (`LatentModel.linearise`), linearised
    each step along the latent trajectory the model predicts under the previous plan (shifted
    by one step, its last control held; at the first step u_prev held):
        y_i = J_i z_i + (read(zbar_i) - J_i zbar_i),  J_i = d read / d z at zbar_i,
    one output matrix per prediction step. The dynamics stay the model's LTI A, B, so the
    problem stays a QP, with a new Hessian each step. `iterations` > 1 re-linearises along the
    trajectory of the plan just found and solves again (a real-time iteration scheme's loop).
    Without it the read-out is one constant (C, d) for the whole horizon.

    anchor: offset-free tracking with a constant output disturbance (the
    standard output-disturbance model of offset-free MPC). Each step the read-out
    of the encoded current state, C z_0 + d, is compared with the measured state;
    the difference b = s_0 - (C z_0 + d) is added to every predicted output of
    the horizon (equivalently: the QP tracks r_i - b). With the paper's C = [I 0]
    and an encoder that keeps the state b is 0; with a fitted read-out it removes
    the read-out's bias at the operating point, which otherwise shows as a steady
    lag behind the reference. `Plan.y` stays the model's own prediction (without b).
    """

    def __init__(
        self,
        model: LatentModel,
        normalisation: Normalisation,
        config: MpcConfig,
        u_phys_min: Sequence[float] | None = None,
        u_phys_max: Sequence[float] | None = None,
        warm_start: bool = True,
        anchor: bool = False,
        linearised: bool = False,
        iterations: int = 1,
        nominal: str = "hold",
        error_profile: float = 0.0,
    ) -> None:
        if model.encode is None:
            raise MpcConfigError("DdkTracker needs a model with an encoder")
        if linearised and model.linearise is None:
            raise MpcConfigError("DdkTracker(linearised=True) needs a model with a read-out to linearise (LatentModel.linearise)")
        if int(iterations) < 1:
            raise MpcConfigError(f"iterations must be >= 1, got {iterations}")
        if nominal not in NOMINALS:
            raise MpcConfigError(f"nominal must be one of {NOMINALS}, got {nominal!r}")
        if not 0.0 <= error_profile <= 1.0:
            raise MpcConfigError(f"error_profile must lie in [0, 1], got {error_profile}")
        self.linearised, self.iterations, self.nominal = bool(linearised), int(iterations), nominal
        self.error_profile = float(error_profile)
        self._plan_u: np.ndarray | None = None  # the last plan's controls (normalised), for the nominal trajectory
        self._past: list[tuple[np.ndarray, np.ndarray]] = []  # (state, control applied after it), physical, oldest first
        self._profile: np.ndarray | None = None  # smoothed error profile (N_p, m), normalised scale
        if normalisation.m != model.m or normalisation.n != model.n:
            raise MpcConfigError(f"normalisation has m = {normalisation.m}, n = {normalisation.n}; model has m = {model.m}, n = {model.n}")
        self.model, self.norm, self.anchor = model, normalisation, bool(anchor)
        self.solver = MpcSolver(MpcProblem(model, config), warm_start=warm_start)
        n = model.n
        self.u_phys_min = np.full(n, -np.inf) if u_phys_min is None else _vec(u_phys_min, n, "u_phys_min")
        self.u_phys_max = np.full(n, np.inf) if u_phys_max is None else _vec(u_phys_max, n, "u_phys_max")

    @property
    def horizon(self) -> int:
        return self.solver.problem.n_p

    def step(self, state: np.ndarray, reference: np.ndarray, u_prev: np.ndarray) -> tuple[np.ndarray, Plan]:
        """state (6,) and reference s_{k+1}..s_{k+Np} (N_p, 6) physical in one fixed frame; u_prev (n,) physical."""
        s_v, r_v = in_current_frame(state, reference)
        s_n = self.norm.normalise_state(s_v)
        z0 = np.asarray(self.model.encode(s_n), dtype=np.float64)
        r_n = self.norm.normalise_state(r_v)
        u_prev_n = self.norm.normalise_control(np.asarray(u_prev, dtype=np.float64))
        if self.error_profile > 0:
            r_n = r_n - self._error_profile(np.asarray(state, dtype=np.float64), np.asarray(u_prev, dtype=np.float64))
        if self.linearised:
            plan = self._solve_linearised(z0, s_n, u_prev_n, r_n)
        else:
            if self.anchor:  # output disturbance b = s_0 - y_0, held over the horizon
                r_n = r_n - (s_n - (self.model.C @ z0 + self.model.d))
            plan = self.solver.solve(z0, u_prev_n, r_n)
        self._plan_u = plan.u
        u = np.clip(self.norm.denormalise_control(plan.first), self.u_phys_min, self.u_phys_max)
        return u, plan

    def nominal_controls(self, u_prev_n: np.ndarray) -> np.ndarray:
        """(N_p, n) normalised controls to linearise along: the last plan shifted by one step, its
        last control held; u_prev held when there is no plan yet."""
        n_p = self.horizon
        if self._plan_u is None or self.nominal == "hold":
            return np.tile(u_prev_n, (n_p, 1))
        return _held(self._plan_u[1:], n_p, self._plan_u[-1])

    def _error_profile(self, state: np.ndarray, u_prev: np.ndarray) -> np.ndarray:
        """The model's own recent open-loop error at each horizon, (N_p, m) normalised (0 until N_p steps are known).

        The model is rolled out from the state N_p steps ago under the controls actually applied
        since, in that state's vehicle frame; E_i = s_i - s_hat_i is what an i-step prediction
        missed, in the frame of its start, which is the frame the new prediction is made in. The
        profile (smoothed over steps, weight `error_profile` for the newest) is added to this
        step's prediction: an output-disturbance model whose disturbance grows with the horizon
        as the model's error does. It assumes the next N_p steps resemble the last N_p.
        """
        n_p = self.horizon
        if self._past:
            self._past[-1] = (self._past[-1][0], u_prev)
        self._past.append((state, np.zeros_like(u_prev)))
        del self._past[: -(n_p + 1)]
        if len(self._past) <= n_p:
            return np.zeros((n_p, self.model.m))
        S = np.array([p[0] for p in self._past])  # s_{k-N} .. s_k
        U = np.array([p[1] for p in self._past[:-1]])
        loc = to_vehicle_frame(S, S[0, :3])
        loc[:, 2] = relative_yaw(S[:, 2], S[0, 2])
        s_n = self.norm.normalise_state(loc)
        Z = latent_rollout(self.model.A, self.model.B, self.model.encode(s_n[0]), self.norm.normalise_control(U))
        read = self.model.linearise(Z[1:])[0] if self.model.linearise is not None else Z[1:] @ self.model.C.T + self.model.d
        E = s_n[1:] - read
        a = self.error_profile
        self._profile = E if self._profile is None else a * E + (1 - a) * self._profile
        return self._profile

    def linearise_along(self, z0: np.ndarray, controls: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The read-out linearised along the latent rollout from z0 under controls (N_p, n):
        (C (N_p, m, K), d (N_p, m)) for y_1 .. y_Np, and read(z_0) (m,)."""
        Z = latent_rollout(self.model.A, self.model.B, z0, controls)  # z_0 .. z_Np
        S, J = self.model.linearise(Z)
        S, J = np.asarray(S, dtype=np.float64), np.asarray(J, dtype=np.float64)
        return J[1:], S[1:] - np.einsum("imk,ik->im", J[1:], Z[1:]), S[0]

    def _solve_linearised(self, z0: np.ndarray, s_n: np.ndarray, u_prev_n: np.ndarray, r_n: np.ndarray) -> Plan:
        controls = self.nominal_controls(u_prev_n)
        for _ in range(self.iterations):
            C, d, s0 = self.linearise_along(z0, controls)
            self.solver.set_readout(C, d)
            # The model's read-out is exact at step 0 for DDK's residual read-outs (b = 0 to rounding);
            # for a pure decoder b is its reconstruction error at the current state.
            ref = r_n - (s_n - s0) if self.anchor else r_n
            plan = self.solver.solve(z0, u_prev_n, ref)
            controls = _held(plan.u, self.horizon, plan.u[-1])
        return plan


NOMINALS = ("hold", "plan")


def _held(u: np.ndarray, n: int, last: np.ndarray) -> np.ndarray:
    """The first n rows of u, padded with `last` held."""
    u = np.asarray(u, dtype=np.float64)[:n]
    return np.vstack([u, np.tile(last, (n - len(u), 1))]) if len(u) < n else u


def latent_rollout(A: np.ndarray, B: np.ndarray, z0: np.ndarray, controls: np.ndarray) -> np.ndarray:
    """z_0 .. z_H (H + 1, K) of z' = A z + B u from z0 (K,) under controls (H, n)."""
    Z = [np.asarray(z0, dtype=np.float64)]
    for u in np.asarray(controls, dtype=np.float64):
        Z.append(A @ Z[-1] + B @ u)
    return np.array(Z)
