"""DDK-MPC solve time and accuracy at N_p = N_c = 30 (target: median < 0.5 ms, p99 < 2 ms).

Closed loop on a DDK-shaped LTI model (K = 22 as in the paper, block-diagonal
eigenvalues, m = 6 outputs, n = 2 controls), plant = the model, tracking a
reference that at times asks for more than the actuator limits. Each step the
same QP vectors go to:

  warm      ddk.mpc.MpcSolver: factored once, vectors updated, warm-started (the controller)
  cold      the same factored OSQP workspace with warm starting off
  qpsolvers a fresh `qpsolvers.solve_qp(..., solver="osqp")` call (setup + factor + solve)
  tight     OSQP at eps 1e-10: the reference for the first-move error

and a warm solver at OSQP's default tolerance 1e-3 (first-move error only), to
show why that default is not used. With --model the QP is the trained DDK
model's (its A, B; with --episodes also the least-squares read-out C_ls of
track.output, fitted as the track stage does) and the weights and bounds are
params.yaml's `track:` section; without it a synthetic DDK-shaped model. Run:

    python benchmarks/mpc.py            # synthetic model, 1500 steps
    python benchmarks/mpc.py --model models/ddk --episodes data/episodes --horizon 30
    python benchmarks/mpc.py --model models/ddk --episodes data/episodes --horizon 40 --steps 800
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


def trained_model(model_dir: str, episodes: str | None, params: str, horizon: int) -> tuple[LatentModel, dict, str]:
    """The trained model's LTI latent model (with C_ls when episodes are given) and the track section's settings."""
    from pathlib import Path

    import yaml

    from ddk.registry import load_model
    from pipeline.synth.vehicle import VehicleParams
    from pipeline.track import Setup, TrackConfig, fit_latent_readout, load_training_segments

    net = load_model(model_dir)
    track = (yaml.safe_load(Path(params).read_text()) or {}).get("track", {}) if Path(params).is_file() else {}
    cfg = TrackConfig(**{k: v for k, v in track.items() if k in TrackConfig.__dataclass_fields__})
    mpc = Setup(cfg, VehicleParams(), net.normalisation, net).mpc(horizon)
    settings = {k: getattr(mpc, k) for k in ("q", "r", "rho", "u_min", "u_max", "du_min", "du_max", "eps_max")}
    C = d = None
    what = f"trained {model_dir}, output paper"
    if episodes and cfg.output == "least_squares":
        C, d, _ = fit_latent_readout(
            net, net.normalisation, load_training_segments(episodes), cfg.readout_horizon or horizon, cfg.readout_windows, cfg.seed, cfg.readout_ridge
        )
        what = f"trained {model_dir}, output least_squares"
    return LatentModel(A=net.A, B=net.B, m=net.normalisation.m, C=C, d=d), settings, what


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
        ys.append(model.C @ z + model.d)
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
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--model", help="a trained DDK model directory (else a synthetic DDK-shaped model)")
    ap.add_argument("--episodes", help="episodes folder: fit the least-squares read-out as the track stage does")
    ap.add_argument("--params", default="params.yaml", help="its track: section gives weights and bounds with --model")
    args = ap.parse_args()

    N = args.horizon
    settings: dict = {}
    if args.model:
        model, settings, what = trained_model(args.model, args.episodes, args.params, N)
    else:
        model, what = ddk_like_model(22, 6, 2, N, args.seed), "synthetic DDK-shaped model K=22"
    cfg = MpcConfig(n_p=N, n_c=N, eps_abs=args.eps, eps_rel=args.eps, **settings)
    problem = MpcProblem(model, cfg)
    warm = MpcSolver(problem)
    qp = warm.qp
    cold = osqp_workspace(qp, eps_abs=args.eps, eps_rel=args.eps, warm_starting=False)
    tight = osqp_workspace(qp, eps_abs=1e-10, eps_rel=1e-10, max_iter=200000)
    loose = MpcSolver(MpcProblem(model, MpcConfig(n_p=N, n_c=N, eps_abs=1e-3, eps_rel=1e-3, **settings)))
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
        q, l, u = qp.vectors(phi, u_prev, y_ref - problem.offset)  # as MpcSolver.solve: y = C z + d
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
    print(
        f"DDK-MPC QP ({what}): K={model.K} m={model.m} n={model.n}, N_p=N_c={N}: {qp.n_var} variables, {qp.A.shape[0]} constraints, "
        f"P nnz {qp.P.nnz}, A nnz {qp.A.nnz}; OSQP {osqp.__version__}, eps {args.eps:g}, {args.steps} steps"
    )
    print(f"  warm (controller)    {percentile_ms(t_warm)}   iters median {med(it_warm):.0f}")
    print(f"  cold (no warm start) {percentile_ms(t_cold)}   iters median {med(it_cold):.0f}")
    print(f"  fresh qpsolvers call {percentile_ms(t_qps)}   ({len(t_qps)} calls)")
    print(f"  ratios (median): cold/warm {med(t_cold) / med(t_warm):.2f}x, qpsolvers/warm {med(t_qps) / med(t_warm):.1f}x")
    print(f"  first-move error vs tight solve (eps 1e-10), normalised units (du bound {problem.du_max.max():g}):")
    print(f"    warm eps {args.eps:g}: median {np.median(err):.2e}  max {np.max(err):.2e}")
    print(f"    cold eps {args.eps:g}: median {np.median(err_cold):.2e}  max {np.max(err_cold):.2e}")
    print(f"    warm eps 1e-3 (OSQP default): median {np.median(err_loose):.2e}  max {np.max(err_loose):.2e}")
    print(f"  steps with positive slack: {slack_steps}; fallbacks: {dict(warm.fallbacks) or 0}")
    ok = np.median(t_warm) < 0.5e-3 and np.percentile(t_warm, 99) < 2e-3
    print(f"  target median < 0.5 ms and p99 < 2 ms: {'met' if ok else 'NOT met'}")


if __name__ == "__main__":
    main()
