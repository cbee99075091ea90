"""The MPC's solver: the condensed QP (ddk.mpc_problem) set up once and solved each step -> Plan.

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
from dataclasses import dataclass, field

import numpy as np
import osqp

from ddk.mpc_problem import QP, LatentModel, MpcConfig, MpcConfigError, MpcProblem, build_qp, qp_cost_dense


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
        self.w.update(Px=qp.upper_data())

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
        self.H = np.ascontiguousarray(qp.H)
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


_BACKENDS: dict[str, type[_Osqp] | type[_Daqp]] = {"osqp": _Osqp, "daqp": _Daqp}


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
        self.backend: _Osqp | _Daqp = _BACKENDS[self.problem.config.solver](self.qp, self.problem.config, self.warm_start)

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

    def set_condensed(self, Sx: np.ndarray, Su: np.ndarray, offset: np.ndarray) -> None:
        """New condensed outputs (`MpcProblem.set_condensed`), same dynamics and constraints: a new
        Hessian and q maps, as `set_readout`."""
        self.problem.set_condensed(Sx, Su, offset)
        self._recost()

    def _recost(self) -> None:
        H, q_phi, q_ref = qp_cost_dense(self.problem)  # the constraints do not depend on the model: kept
        self.qp = dataclasses.replace(self.qp, H=H, q_phi=q_phi, q_ref=q_ref)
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
