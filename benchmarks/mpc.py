"""DDK-MPC QP time against the floor, and first-move accuracy, at N_p = N_c = N (one run, one QP).

Closed loop on a DDK-shaped LTI model (or a trained one with --model), plant = the model, tracking
a reference that at times asks for more than the actuator limits. Each step the same QP (same
vectors q, l, u) goes to:

  floor     the unconstrained minimiser of the same condensed QP, -P^-1 q by a cached Cholesky
            factor (what any solver of this QP costs at least: the vectors plus one solve)
  osqp      ddk.mpc.MpcSolver(solver=osqp): factored once, vectors updated, warm-started
  daqp      ddk.mpc.MpcSolver(solver=daqp): dense dual active set, warm from the last active set
  daqp cold a fresh DAQP workspace every step (no active set carried over)
  tight     OSQP at eps 1e-10 with polishing: the reference for the first-move error

With 6 outputs (the DESIGN.md states) a second block times DDK-MPC with pose kinematic (the
default controller, track.pose), whose QP has a new Hessian every step (`run_kinematic`).

Times include building the step's vectors (q from the state and reference, l and u from u_prev)
for every line, the floor included, so the ratios compare like with like. Goal (issue 11):
median <= 5x the floor and p99 <= 10x, first-move error <= 1e-6. With --model the QP is the
trained DDK model's (its A, B; with --episodes the least-squares read-out C_ls, fitted as the
track stage does), weights and bounds from params.yaml's `track:` section. Run:

    python benchmarks/mpc.py                 # synthetic model, N = 30 and 40
    python benchmarks/mpc.py --model models/ddk --episodes data/episodes --horizon 30 --horizon 40

With --model and --episodes it also times DDK-MPC's whole control step as the track stage runs it (the
track section's controller: encoding, frame change, the read-out linearised along the nominal plan, the
kinematic pose, the new Hessian, QP) and prints its median as a ratio to the QP update + solve of the
same steps (issue 21 item 4; docs/2026-12-24-step-time.md has the figures before and after).
"""

from __future__ import annotations

import argparse
import importlib.metadata
import time
from typing import cast

import numpy as np
import osqp
import scipy.linalg

from ddk.channels import STATE
from ddk.mpc import LatentModel, MpcConfig, MpcProblem, MpcSolver, block_diagonal_powers
from ddk.normalise import Normalisation

# the synthetic model's outputs read as the DESIGN.md states (for the pose-kinematic block)
SYNTHETIC_NORM = Normalisation(
    STATE,
    ("steer", "pedal"),
    np.array([0, 0, 0, 10.0, 0, 0]),
    np.array([20.0, 10.0, 0.5, 5.0, 0.5, 0.3]),
    np.zeros(2),
    np.ones(2),
)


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


def trained_model(model_dir: str, episodes: str | None, params: str, horizon: int) -> tuple[LatentModel, dict, str, Normalisation]:
    """The trained model's LTI latent model (with C_ls when episodes are given), the track section's settings,
    and the model's normalisation."""
    from pathlib import Path

    import yaml

    from ddk.config import build
    from ddk.input_lag import augment
    from ddk.model import KoopmanPredictor
    from ddk.readout import fit_latent_readout
    from ddk.registry import load_model
    from pipeline.track import Setup, TrackConfig, load_training_segments
    from pipeline.track.car import suv_car

    net = cast(KoopmanPredictor, load_model(model_dir))  # --model is a trained DDK directory
    track = (yaml.safe_load(Path(params).read_text()) or {}).get("track", {}) if Path(params).is_file() else {}
    cfg = build(TrackConfig, track, f"{params}: track")
    mpc = Setup(cfg, suv_car(cfg.dt_sim), net.normalisation, net).mpc(horizon)
    settings = {k: getattr(mpc, k) for k in ("q", "r", "rho", "u_min", "u_max", "du_min", "du_max", "eps_max")}
    C = d = None
    what = f"trained {model_dir}, output paper"
    if episodes and cfg.output == "least_squares":
        C, d, _ = fit_latent_readout(
            net, net.normalisation, load_training_segments(episodes), cfg.readout_horizon or horizon, cfg.readout_windows, cfg.seed, cfg.readout_ridge
        )
        what = f"trained {model_dir}, output least_squares"
    A, B = net.A, net.B
    if net.input_lag is not None:  # the QP the stage solves: the lag's states in the latent (DdkTracker, ddk.input_lag)
        A, B, lagged = augment(A, B, net.input_lag)
        C = None if C is None else np.hstack([C, np.zeros((C.shape[0], len(lagged)))])
        what += f", actuator lag in the latent ({len(lagged)} state(s))"
    return LatentModel(A=A, B=B, m=net.normalisation.m, C=C, d=d), settings, what, net.normalisation


def control_step(model_dir: str, episodes: str, params: str, N: int, steps: int) -> dict:
    """DDK-MPC's whole control step (frame change, encoding, read-out linearisation, QP) against its QP
    update + solve alone, as the track stage runs it: the track section's controller on the synthetic SUV,
    the first `steps` steps of the first test reference (issue 21 item 4: the step must stay cheap)."""
    from pathlib import Path

    from ddk.model import KoopmanPredictor
    from pipeline.artifacts.models import load_models
    from pipeline.config import build_section
    from pipeline.track import TrackConfig, load_test_references, load_training_segments
    from pipeline.track.car import suv_car
    from pipeline.track.controllers import Setup, ddk_controller
    from pipeline.track.loop import one_thread, run_closed_loop
    from pipeline.track.references import Reference

    cfg = build_section(TrackConfig, Path(params), "track")
    net = cast(KoopmanPredictor, load_models([Path(model_dir)], "track")[Path(model_dir).name])  # --model is a trained DDK directory
    refs, norm = load_test_references(episodes, cfg)
    full = np.vstack([refs[0].states, refs[0].preview])
    ref = Reference(refs[0].name, full[:steps], full[steps : steps + N])
    car = suv_car(cfg.dt_sim)
    ctl, fallbacks = ddk_controller(Setup(cfg, car, norm, net, load_training_segments(episodes)), N, ref)
    with one_thread():  # as the track stage runs every closed loop
        tr = run_closed_loop(car.make_plant(), ctl, ref, N, fallbacks)
    step, solve = float(np.median(tr.step_time_s)), float(np.nanmedian(np.asarray(tr.solve_time_s)))
    return {"N": N, "reference": ref.name, "steps": len(tr.step_time_s), "step_ms": step * 1e3, "solve_ms": solve * 1e3}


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


def stats_ms(a: list[float]) -> tuple[float, float, float]:
    ms = np.asarray(a) * 1e3
    return float(np.median(ms)), float(np.percentile(ms, 99)), float(ms.max())


def osqp_workspace(qp, **settings) -> osqp.OSQP:
    s = osqp.OSQP()
    s.setup(qp.P, np.zeros(qp.n_var), qp.A, qp.l0, qp.u0, verbose=False, **settings)
    return s


def run(model: LatentModel, settings: dict, N: int, steps: int, seed: int, eps: float) -> dict:
    """One closed loop at horizon N; every solver on every step's QP. Returns times [s] and errors."""
    cfgs = {name: MpcConfig(n_p=N, n_c=N, eps_abs=eps, eps_rel=eps, solver=name, **settings) for name in ("osqp", "daqp")}
    solvers = {name: MpcSolver(MpcProblem(model, cfg)) for name, cfg in cfgs.items()}
    cold = MpcSolver(MpcProblem(model, cfgs["daqp"]), warm_start=False)
    problem = solvers["daqp"].problem
    qp = solvers["daqp"].qp
    tight = osqp_workspace(qp, eps_abs=1e-10, eps_rel=1e-10, max_iter=200000, polishing=True)
    P_full, _ = qp.dense()
    nu = qp.n_var - 1
    # the floor's cached factor (the slack is 0 at the unconstrained minimum); LAPACK's potrs directly,
    # so that the floor carries no Python-side checking the solvers do not pay either
    L, info = scipy.linalg.lapack.dpotrf(P_full[:nu, :nu], lower=True)
    assert info == 0, "P is not positive definite"
    potrs = scipy.linalg.lapack.dpotrs

    ref = reference(model, steps + N + 1, seed)
    z = np.zeros(model.K)
    u_prev = np.zeros(model.n)
    times: dict[str, list[float]] = {k: [] for k in ("floor", "osqp", "daqp", "daqp cold")}
    err: dict[str, list[float]] = {k: [] for k in ("osqp", "daqp", "daqp cold")}
    active = 0
    for k in range(steps):
        y_ref = ref[k : k + N]
        phi = np.concatenate([z, u_prev])
        t0 = time.perf_counter()
        q, l, u = qp.vectors(phi, u_prev, y_ref - problem.offset)
        x_free, _ = potrs(L, -q[:nu], lower=True)
        times["floor"].append(time.perf_counter() - t0)
        plans = {}
        for name, solver in (("osqp", solvers["osqp"]), ("daqp", solvers["daqp"]), ("daqp cold", cold)):
            plan = solver.solve(z, u_prev, y_ref)
            times[name].append(plan.solve_time_s)
            plans[name] = plan
        tight.update(q=q, l=l, u=u)
        rt = tight.solve(raise_error=False)
        u0_ref = u_prev + rt.x[: model.n]
        for name, plan in plans.items():
            err[name].append(float(np.abs(plan.first - u0_ref).max()))
        active += bool(np.abs(x_free[: model.n] - rt.x[: model.n]).max() > 1e-9)
        u_first = plans["daqp"].first
        z = model.A @ z + model.B @ u_first
        u_prev = u_first
    return {
        "N": N,
        "n_var": qp.n_var,
        "rows": qp.A.shape[0],
        "times": times,
        "err": err,
        "constrained_steps": active,
        "fallbacks": {k: dict(s.fallbacks) for k, s in (*solvers.items(), ("daqp cold", cold))},
    }


def run_kinematic(model: LatentModel, norm: Normalisation, settings: dict, N: int, steps: int, seed: int, eps: float) -> dict:
    """As `run`, for DDK-MPC with pose kinematic (the default controller): every step has its own
    condensed outputs (the pose linearised along the nominal plan), so a new Hessian. Each line's
    time then includes forming this step's QP (condensing and the cost, the same work for all):
    the floor factors the new Hessian and solves the unconstrained minimiser, the solvers take the
    new Hessian (`MpcSolver.set_condensed`) and solve; osqp and daqp warm-started as in `run`."""
    from ddk.mpc import qp_cost
    from ddk.mpc_linearised import KinematicTracker

    cfgs = {name: MpcConfig(n_p=N, n_c=N, eps_abs=eps, eps_rel=eps, solver=name, **settings) for name in ("osqp", "daqp")}
    trackers = {
        name: KinematicTracker(LatentModel(A=model.A, B=model.B, m=model.m, C=model.C, d=model.d, encode=lambda s: s), norm, cfg)
        for name, cfg in cfgs.items()
    }
    problem = trackers["daqp"].solver.problem
    nu = N * model.n
    potrf, potrs = scipy.linalg.lapack.dpotrf, scipy.linalg.lapack.dpotrs
    ref = reference(model, steps + N + 1, seed)
    z, u_prev = np.zeros(model.K), np.zeros(model.n)
    C, d = model.output
    times: dict[str, list[float]] = {k: [] for k in ("floor", "osqp", "daqp")}
    err: dict[str, list[float]] = {k: [] for k in ("osqp", "daqp")}
    for k in range(steps):
        y_ref = ref[k : k + N]
        phi = np.concatenate([z, u_prev])
        v0 = norm.denormalise_state(C @ z + d)[3:]
        cond = trackers["daqp"].kinematic_outputs(z, v0, u_prev, np.tile(u_prev, (N, 1)))
        t0 = time.perf_counter()
        problem.set_condensed(*cond)
        P, q_phi, q_ref = qp_cost(problem)
        q = q_phi @ phi - q_ref @ (y_ref - problem.offset).ravel()
        Pd = P.toarray()
        L, info = potrf(Pd[:nu, :nu], lower=True)
        x_free, _ = potrs(L, -q, lower=True)
        times["floor"].append(time.perf_counter() - t0)
        assert info == 0, "P is not positive definite"
        plans = {}
        for name, tr in trackers.items():
            t0 = time.perf_counter()
            tr.solver.set_condensed(*cond)
            plans[name] = tr.solver.solve(z, u_prev, y_ref)
            times[name].append(time.perf_counter() - t0)
        qp = trackers["daqp"].solver.qp
        qv, lv, uv = qp.vectors(phi, u_prev, y_ref - problem.offset)
        tight = osqp_workspace(qp, eps_abs=1e-10, eps_rel=1e-10, max_iter=200000, polishing=True)
        tight.update(q=qv, l=lv, u=uv)
        rt = tight.solve(raise_error=False)
        for name, plan in plans.items():
            err[name].append(float(np.abs(plan.first - (u_prev + rt.x[: model.n])).max()))
        u_first = plans["daqp"].first
        z = model.A @ z + model.B @ u_first
        u_prev = u_first
    return {"N": N, "n_var": nu + 1, "times": times, "err": err, "fallbacks": {k: dict(t.solver.fallbacks) for k, t in trackers.items()}}


def print_solvers(r: dict) -> None:
    """Each line's times against the floor of the same run, the first-move errors, and the goal."""
    floor = stats_ms(r["times"]["floor"])
    for name, t in r["times"].items():
        med, p99, mx = stats_ms(t)
        e = r["err"].get(name)
        es = f"{np.median(e):.1e} / {np.max(e):.1e}" if e else "-"
        print(f"  {name:10s} {med:8.3f} {p99:8.3f} {mx:8.3f}      {med / floor[0]:9.2f}x / {p99 / floor[1]:6.2f}x          {es}")
    d = stats_ms(r["times"]["daqp"])
    ok = d[0] <= 5 * floor[0] and d[1] <= 10 * floor[1] and max(r["err"]["daqp"]) <= 1e-6
    print(f"  fallbacks: {r['fallbacks']}")
    print(f"  goal (daqp median <= 5x floor, p99 <= 10x floor, first-move error <= 1e-6): {'met' if ok else 'NOT met'}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--steps", type=int, default=1000)
    ap.add_argument("--horizon", type=int, action="append", help="N_p = N_c; repeat for several (default 30 and 40)")
    ap.add_argument("--eps", type=float, default=MpcConfig.eps_abs, help="OSQP eps_abs = eps_rel of the controller")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--model", help="a trained DDK model directory (else a synthetic DDK-shaped model)")
    ap.add_argument("--episodes", help="episodes folder: fit the least-squares read-out as the track stage does")
    ap.add_argument("--params", default="params.yaml", help="its track: section gives weights and bounds with --model")
    ap.add_argument("--control-steps", type=int, default=300, help="with --model and --episodes: closed-loop steps of the whole-control-step timing")
    args = ap.parse_args()

    print(f"OSQP {osqp.__version__} (eps {args.eps:g}), DAQP {importlib.metadata.version('daqp')}, {args.steps} closed-loop steps per horizon")
    for N in args.horizon or [30, 40]:
        settings: dict = {}
        norm = SYNTHETIC_NORM
        if args.model:
            model, settings, what, norm = trained_model(args.model, args.episodes, args.params, N)
        else:
            model, what = ddk_like_model(22, 6, 2, N, args.seed), "synthetic DDK-shaped model K=22"
        r = run(model, settings, N, args.steps, args.seed, args.eps)
        print(
            f"\nN_p = N_c = {N} ({what}): {r['n_var']} variables, {r['rows']} constraint rows; "
            f"{r['constrained_steps']} of {args.steps} steps had the unconstrained minimiser infeasible"
        )
        print(f"  {'solver':10s} {'median':>8s} {'p99':>8s} {'max':>8s} ms   {'x floor (median / p99)':>24s}   first-move error median / max")
        print_solvers(r)
        if model.m == 6:
            rk = run_kinematic(model, norm, settings, N, args.steps, args.seed, args.eps)
            print(f"  pose kinematic (a new Hessian each step; every line includes forming it): {rk['n_var']} variables")
            print_solvers(rk)
        if args.model and args.episodes:
            c = control_step(args.model, args.episodes, args.params, N, args.control_steps)
            print(
                f"  DDK-MPC control step as the track stage runs it ({c['reference']}, {c['steps']} steps): median "
                f"{c['step_ms']:.3f} ms = {c['step_ms'] / c['solve_ms']:.1f}x its QP update + solve ({c['solve_ms']:.3f} ms)"
            )


if __name__ == "__main__":
    main()
