"""DDK-MPC solve time and accuracy at N_p = N_c = 30 (target: median < 0.5 ms, p99 < 2 ms).

Closed loop on a DDK-shaped LTI model (K = 22 as in the paper, block-diagonal
eigenvalues, m = 6 outputs, n = 2 controls), plant = the model, tracking a
reference that at times asks for more than the actuator limits. Each step the
same QP vectors go to:

  warm      ddk.mpc.MpcSolver: factored once, vectors updated, warm-started (the controller)
  cold      the same factored OSQP workspace with warm starting off
  qpsolvers a fresh `qpsolvers.solve_qp(..., solver="osqp")` call (setup + factor + solve)
  tight     OSQP at eps 1e-10: the reference for the first-move error

and with `--loose` also a warm solver at OSQP's default tolerance 1e-3, to show
why that default is not used. Run:

    python benchmarks/mpc.py            # 1500 steps
    python benchmarks/mpc.py --steps 400 --horizon 40
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import osqp
import qpsolvers
import scipy.sparse as sp

from ddk.mpc import LatentModel, MpcConfig, MpcProblem, MpcSolver, block_diagonal_powers


def ddk_like_model(K: int, m: int, n: int, horizon: int, seed: int) -> LatentModel:
    rng = np.random.default_rng(seed)
    j, k = K // 2, K % 2
    r = rng.uniform(0.9, 1.0, j)
    r[: m // 2] = rng.uniform(0.995, 1.0, m // 2)  # slow modes for the physical part
    t = rng.uniform(0.0, 0.2, j)
    C, P = r * np.cos(t), r * np.sin(t)
    R = rng.uniform(0.9, 0.99, k)
    powers = block_diagonal_powers(C, P, R, horizon + 1)
    A = powers[1]
    B = rng.normal(0.0, 0.05, (K, n))
    return LatentModel(A=A, B=B, m=m, powers=powers)


def reference(model: LatentModel, steps: int, seed: int) -> np.ndarray:
    """Outputs of the model under smooth controls that sometimes exceed [-1, 1] (then infeasible to track)."""
    rng = np.random.default_rng(seed + 1)
    t = np.arange(steps)
    u = np.stack([1.3 * np.sin(2 * np.pi * t / 400 + rng.uniform(0, 6)) for _ in range(model.n)], axis=1)
    # square pulses of twice the actuator range: the controller must saturate and use its slack
    u += 2.0 * np.sign(np.sin(2 * np.pi * t / 250))[:, None] * ((t // 250) % 3 == 0)[:, None]
    z = np.zeros(model.K)
    ys = []
    for k in range(steps):
        z = model.A @ z + model.B @ u[k]
        ys.append(z[: model.m].copy())
    return np.array(ys)


def percentile_ms(a: list[float]) -> str:
    a = np.asarray(a) * 1e3
    return f"median {np.median(a):7.3f}  p99 {np.percentile(a, 99):7.3f}  max {a.max():7.3f} ms"


def osqp_workspace(qp, **settings) -> osqp.OSQP:
    s = osqp.OSQP()
    s.setup(qp.P, np.zeros(qp.n_var), qp.A, qp.l0, qp.u0, verbose=False, **settings)
    return s


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--steps", type=int, default=1500)
    ap.add_argument("--horizon", type=int, default=30)
    ap.add_argument("--eps", type=float, default=MpcConfig.eps_abs, help="OSQP eps_abs = eps_rel of the controller")
    ap.add_argument("--qpsolvers-every", type=int, default=5, help="time the fresh qpsolvers call every k-th step")
    ap.add_argument("--loose", action="store_true", help="also run a warm solver at OSQP's default 1e-3")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()

    N = args.horizon
    model = ddk_like_model(22, 6, 2, N, args.seed)
    cfg = MpcConfig(n_p=N, n_c=N, eps_abs=args.eps, eps_rel=args.eps)
    problem = MpcProblem(model, cfg)
    warm = MpcSolver(problem)
    qp = warm.qp
    cold = osqp_workspace(qp, eps_abs=args.eps, eps_rel=args.eps, warm_starting=False)
    tight = osqp_workspace(qp, eps_abs=1e-10, eps_rel=1e-10, max_iter=200000)
    loose = MpcSolver(MpcProblem(model, MpcConfig(n_p=N, n_c=N, eps_abs=1e-3, eps_rel=1e-3))) if args.loose else None
    P_full, A_dense = qp.dense()
    P_full = sp.csc_matrix(P_full)

    ref = reference(model, args.steps + N + 1, args.seed)
    z = np.zeros(model.K)
    u_prev = np.zeros(model.n)
    t_warm, t_cold, t_qps, err, err_loose, err_cold, slack_steps = [], [], [], [], [], [], 0
    it_warm, it_cold = [], []
    for k in range(args.steps):
        y_ref = ref[k : k + N]
        plan = warm.solve(z, u_prev, y_ref)
        t_warm.append(plan.solve_time_s)
        it_warm.append(plan.iterations)
        slack_steps += plan.eps > 1e-6

        phi = np.concatenate([z, u_prev])
        q, l, u = qp.vectors(phi, u_prev, y_ref)
        t0 = time.perf_counter()
        cold.update(q=q, l=l, u=u)
        rc = cold.solve(raise_error=False)
        t_cold.append(time.perf_counter() - t0)
        it_cold.append(rc.info.iter)

        tight.update(q=q, l=l, u=u)
        rt = tight.solve(raise_error=False)
        u0_ref = u_prev + rt.x[: model.n]
        err.append(np.abs(plan.first - u0_ref).max())
        err_cold.append(np.abs(u_prev + rc.x[: model.n] - u0_ref).max())
        if loose is not None:
            err_loose.append(np.abs(loose.solve(z, u_prev, y_ref).first - u0_ref).max())

        if k % args.qpsolvers_every == 0:
            finite_u, finite_l = np.isfinite(u), np.isfinite(l)
            G = sp.vstack([qp.A[finite_u], -qp.A[finite_l]], format="csc")
            h = np.concatenate([u[finite_u], -l[finite_l]])
            t0 = time.perf_counter()
            x = qpsolvers.solve_qp(P_full, q, G, h, solver="osqp", eps_abs=args.eps, eps_rel=args.eps, verbose=False)
            t_qps.append(time.perf_counter() - t0)
            assert x is not None

        z = model.A @ z + model.B @ plan.first
        u_prev = plan.first

    med = lambda a: float(np.median(a))  # noqa: E731
    print(f"DDK-MPC QP: K=22 m=6 n=2, N_p=N_c={N}: {qp.n_var} variables, {qp.A.shape[0]} constraints, "
          f"P nnz {qp.P.nnz}, A nnz {qp.A.nnz}; OSQP {osqp.__version__}, eps {args.eps:g}, {args.steps} steps")
    print(f"  warm (controller)    {percentile_ms(t_warm)}   iters median {med(it_warm):.0f}")
    print(f"  cold (no warm start) {percentile_ms(t_cold)}   iters median {med(it_cold):.0f}")
    print(f"  fresh qpsolvers call {percentile_ms(t_qps)}   ({len(t_qps)} calls)")
    print(f"  ratios (median): cold/warm {med(t_cold) / med(t_warm):.2f}x, qpsolvers/warm {med(t_qps) / med(t_warm):.1f}x")
    print(f"  first-move error vs tight solve (eps 1e-10), normalised units (du bound 0.5):")
    print(f"    warm eps {args.eps:g}: median {np.median(err):.2e}  max {np.max(err):.2e}")
    print(f"    cold eps {args.eps:g}: median {np.median(err_cold):.2e}  max {np.max(err_cold):.2e}")
    if err_loose:
        print(f"    warm eps 1e-3 (OSQP default): median {np.median(err_loose):.2e}  max {np.max(err_loose):.2e}")
    print(f"  steps with positive slack: {slack_steps}; fallbacks: {dict(warm.fallbacks) or 0}")
    ok = np.median(t_warm) < 0.5e-3 and np.percentile(t_warm, 99) < 2e-3
    print(f"  target median < 0.5 ms and p99 < 2 ms: {'met' if ok else 'NOT met'}")


if __name__ == "__main__":
    main()
